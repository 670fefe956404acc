"""What a task file provides on top of the shared chopstick scene (`tasks.chopsticks.scene`).

A task is one file with one `Task` subclass (plus its scripted expert) and one line in
`tasks.chopsticks.TASKS`; a `Task` instance is the task's `tasks.family.TaskSpec`.
It states, in one place: its name and version, its object bodies (an MJCF fragment), its placement
distribution and 16 fixed initial conditions, its noise magnitudes, its time limit and its success
predicate. The environment (`tasks.chopsticks.env.ChopstickEnv`) does everything else: observation and action
vectors, noise, servo targets, stepping, rendering.

A placement is a small float vector the task defines (for the grasp tasks: x, y, heading of the object);
`place` puts the objects there, with jitter drawn from the trial's generator.
"""

from __future__ import annotations

from typing import Any, ClassVar

import mujoco
import numpy as np

from tasks.chopsticks import scene
from tasks.family import ScoreKind, TrialSpec
from tasks.noise import NoiseModel
from tasks.placement import PlacedTask
from tasks.policy import Policy
from tasks.seeding import trial_seed

_MODELS: dict[str, mujoco.MjModel] = {}
NUM_ICS = 16  # the protocol's fixed initial conditions ...
TRIALS_PER_IC = 3  # ... and trials at each


class Task(PlacedTask):
    """Base class of a task. Subclasses set the class attributes (also `initial_conditions` and `extra_obs`:
    tasks.placement.PlacedTask) and implement the methods marked 'task-specific'."""

    family: ClassVar[str] = "chopsticks"
    score_kind: ClassVar[ScoreKind] = "success"
    name: ClassVar[str]
    version: ClassVar[int]  # bump whenever the task's behaviour changes (scene, noise, ICs, predicate)
    max_steps: ClassVar[int]  # time limit in control steps (20 Hz)
    default_num_demos: ClassVar[int]
    noise: ClassVar[NoiseModel] = NoiseModel()
    object_body: ClassVar[str] = "object"  # the body whose pose is `object_pos`, `object_quat`
    control_hz: ClassVar[int] = scene.CONTROL_HZ

    # ---- task-specific ------------------------------------------------------------------------
    def worldbody_xml(self) -> str:
        """MJCF of the task's bodies (inside <worldbody>); the object body is `object_body`."""
        raise NotImplementedError

    def sample_placement(self, rng: np.random.Generator) -> np.ndarray:
        """A nominal placement drawn from the task's workspace distribution (for demonstrations)."""
        raise NotImplementedError

    def place(self, model: mujoco.MjModel, data: mujoco.MjData, placement: np.ndarray,
              rng: np.random.Generator) -> None:
        """Put the objects at `placement` (jittered by `noise.placement_*` drawn from rng) in data.qpos."""
        raise NotImplementedError

    def is_success(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        """The success predicate on the true simulator state (checked after every control step)."""
        raise NotImplementedError

    def make_expert(self) -> Policy:
        raise NotImplementedError

    # ---- optional ---------------------------------------------------------------------------------
    def assets_xml(self) -> str:
        return ""

    def contact_xml(self) -> str:
        return ""

    def start_setpoint(self, placement: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, float]:
        """Where the end effector starts, at rest: (TCP position, intrinsic x-y-z Euler angles, opening).
        Default: home, sticks vertical, jittered by `noise.start_pos`."""
        start = scene.HOME_POS + self.noise.start_pos * rng.uniform(-1, 1, 3)
        return start, np.zeros(3), scene.HOME_OPENING

    def extra_observation(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        """True values of `extra_obs` (noise is added by kind: positions and quaternions get sensor noise)."""
        return np.zeros(0)

    def observed_object_quat(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        """True value of `object_quat` (w, x, y, z): the object body's orientation. A task whose object is
        symmetric overrides it to drop the rotation that is not observable (sensor noise comes on top)."""
        return data.xquat[self.body_id(self.object_body)]

    # ---- the TaskSpec interface (tasks.family) ------------------------------------------------------
    def eval_plan(self, eval_seed: int) -> tuple[TrialSpec, ...]:
        """16 initial conditions x 3 trials, in env-id order (`3 * ic + trial`); each trial's seed comes from
        (task, ic, trial, eval_seed): placement jitter, sensor and actuation noise."""
        return tuple(TrialSpec(ic, t, trial_seed(self.name, ic, t, eval_seed), {"initial_condition": ic})
                     for ic in range(NUM_ICS) for t in range(TRIALS_PER_IC))

    def make_env(self, **kwargs: Any) -> Any:
        """A `ChopstickEnv` (kwargs: render_mode, width, height, camera)."""
        from tasks.chopsticks.env import ChopstickEnv  # the env imports this module

        return ChopstickEnv(self, **kwargs)

    def env_args(self) -> dict[str, Any]:
        return {"gym_id": self.gym_id, "control_hz": self.control_hz, "max_steps": self.max_steps,
                "noise": self.noise.to_dict()}

    # ---- derived (also gym_id, layouts, demo placements: tasks.placement.PlacedTask) ---------------
    def mjcf(self) -> str:
        return scene.scene_xml(self.name, self.worldbody_xml(), self.assets_xml(), self.contact_xml())

    def model(self) -> mujoco.MjModel:
        """The compiled model, shared (read-only) by every environment of this task in the process."""
        key = f"{self.name}-v{self.version}"
        if key not in _MODELS:
            _MODELS[key] = mujoco.MjModel.from_xml_string(self.mjcf())
        return _MODELS[key]

    def body_id(self, name: str) -> int:
        """Id of a body of the task's model (cached: MuJoCo's named lookup costs as much as a step)."""
        ids = self.__dict__.setdefault("_body_ids", {})
        if name not in ids:
            ids[name] = self.model().body(name).id
        return ids[name]


# ---- helpers task files share ---------------------------------------------------------------------
def contact_bodies(model: mujoco.MjModel, data: mujoco.MjData, body_id: int) -> set[int]:
    """Ids of the bodies with an active contact with body `body_id` (one vectorised pass)."""
    if data.ncon == 0:
        return set()
    pairs = model.geom_bodyid[data.contact.geom[:data.ncon]]
    mine = pairs == body_id
    return set(pairs[mine[:, ::-1]].tolist())


def place_free_body(model: mujoco.MjModel, data: mujoco.MjData, body: str, x: float, y: float, z: float,
                    yaw: float) -> None:
    """Set a free-jointed body's pose (heading `yaw` about z) in data.qpos."""
    joint = model.body(body).jntadr[0]
    adr = model.jnt_qposadr[joint]
    data.qpos[adr:adr + 3] = (x, y, z)
    data.qpos[adr + 3:adr + 7] = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
