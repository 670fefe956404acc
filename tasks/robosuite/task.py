"""What a robosuite task file provides on top of robosuite's own env, robot and controller.

A robosuite task is one file with one `RobosuiteTask` subclass (plus its scripted expert) and one line in
the task registry. It names the robosuite environment (`env_name`) and robot, states its version, time
limit, noise magnitudes, placement distribution and 16 fixed initial conditions of its object, and gives
its expert. Everything else is robosuite's: the scene, the Panda, the BASIC composite controller with the
arm's OSC_POSE (absolute targets, world frame), the success predicate (`_check_success`). The wrapper
(`tasks.robosuite.env.RobosuiteEnv`) turns it into this project's observation, action and noise.

A placement is (x, y, heading) of the task's object on the table, relative to the table's centre and to the
task's `object_yaw`; the
task's `object_poses` turns it into robosuite poses for every object of the scene (robosuite's random
placement sampler is replaced by these poses).
"""

from __future__ import annotations

from functools import cached_property
from typing import Any, ClassVar

import numpy as np

from tasks.family import ScoreKind, TrialSpec
from tasks.noise import NoiseModel
from tasks.placement import PlacedTask
from tasks.policy import Policy
from tasks.robosuite import suite
from tasks.seeding import trial_seed

# Orientations of the end effector (observed `ee_quat`, commanded `target_quat`) are relative to the
# gripper pointing straight down, fingers closing along the world y axis (Panda's home, untilted):
# identity = tool vertical, as for the chopstick tasks, and a heading `yaw` is quat.from_yaw(yaw).
# World orientation = relative rotation @ HOME_ROT (the relative rotation is in the world frame).
TRIALS_PER_IC = 3
HOME_ROT = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


class RobosuiteTask(PlacedTask):
    """Base class of a robosuite task; subclasses set the class attributes and `make_expert`."""

    family: ClassVar[str] = "robosuite"
    score_kind: ClassVar[ScoreKind] = "success"
    name: ClassVar[str]
    version: ClassVar[int]  # bump whenever the task's behaviour changes
    env_name: ClassVar[str]  # robosuite's environment name
    robot: ClassVar[str] = "Panda"
    object_name: ClassVar[str]  # robosuite name of the object whose pose is `object_pos`, `object_quat`
    max_steps: ClassVar[int]  # time limit in control steps (20 Hz)
    default_num_demos: ClassVar[int]
    noise: ClassVar[NoiseModel]
    # robosuite's robot initialization noise (rad, gaussian on every arm joint), drawn from the trial's seed;
    # `noise.start_pos` is not used by this family.
    start_joint_noise: ClassVar[float] = 0.02
    # Placement (x, y, heading) relative to the table centre: workspace box and 16 fixed conditions.
    place_low: ClassVar[np.ndarray]
    place_high: ClassVar[np.ndarray]
    initial_conditions: ClassVar[np.ndarray]  # (and ic_exclusion_radius: tasks.placement.PlacedTask)
    z_offset: ClassVar[float] = 0.01  # m, dropped from this height above the table (robosuite's own value)
    # World heading of the object at placement heading 0, which is also the heading its observed
    # orientation is measured from (`object_quat` = world orientation * conj(from_yaw(object_yaw))):
    # pick it so that the workspace's headings stay far from +-pi, where a quaternion's sign would flip.
    object_yaw: ClassVar[float] = 0.0
    arm_config: ClassVar[dict[str, Any]] = {}  # overrides of the arm's OSC_POSE config (gains)
    env_options: ClassVar[dict[str, Any]] = {}  # other robosuite.make arguments of the task
    control_hz: ClassVar[int] = suite.CONTROL_HZ
    # A robosuite env costs about a second and tens of MB to build and steps in Python: trials run 4 at a
    # time per process, and an evaluation uses up to 2 processes (within the cores granted to it).
    env_batch: ClassVar[int] = 4
    eval_processes: ClassVar[int] = 2

    # ---- task-specific ------------------------------------------------------------------------
    def make_expert(self) -> Policy:
        raise NotImplementedError

    def extra_observation(self, env: Any) -> np.ndarray:
        """True values of `extra_obs` from the robosuite env (sensor noise is added by kind)."""
        return np.zeros(0)

    def object_poses(self, env: Any, placement: np.ndarray, rng: np.random.Generator
                     ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """robosuite poses (position, quaternion w-x-y-z) of every placed object for `placement`, jittered by
        the noise model: the task's object there, resting on the table; override to place others."""
        x, y, yaw = np.asarray(placement, dtype=np.float64) + rng.standard_normal(3) * np.array(
            [self.noise.placement_pos, self.noise.placement_pos, self.noise.placement_yaw])
        return {self.object_name: self.resting_pose(env, self.object_name, x, y, self.object_yaw + yaw)}

    # ---- derived (also gym_id, layouts, demo placements: tasks.placement.PlacedTask) ---------------
    @cached_property
    def controller(self) -> dict[str, Any]:
        config = suite.pose_controller(self.robot, self.arm_config)
        suite.check_pose_controller(config, f"task {self.name}")
        return config

    def env_kwargs(self) -> dict[str, Any]:
        """`robosuite.make(env_name, **env_kwargs())` builds the task's scene (JSON-able; robomimic's
        `env_kwargs`). The fixed placements and the trial's generator are the wrapper's, set per reset."""
        suite.check_env(self.env_name, self.robot, f"task {self.name}")
        return suite.env_kwargs(self.robot, self.controller, horizon=self.max_steps, seed=0,
                                initialization_noise={"magnitude": self.start_joint_noise, "type": "gaussian"},
                                **self.env_options)

    def env_args(self) -> dict[str, Any]:
        """robomimic's `env_args` of a dataset: env_name, type 1 (robosuite), env_kwargs; plus this project's
        gym id, time limit and noise model."""
        return {"env_name": self.env_name, "type": 1, "env_kwargs": self.env_kwargs(),
                "env_version": suite.ROBOSUITE_VERSION, "gym_id": self.gym_id, "control_hz": self.control_hz,
                "max_steps": self.max_steps, "noise": self.noise.to_dict()}

    def eval_plan(self, eval_seed: int) -> tuple[TrialSpec, ...]:
        """16 initial conditions x 3 trials, in env-id order (`3 * ic + trial`), seeds from
        (task, ic, trial, eval_seed), as the chopstick tasks'."""
        return tuple(TrialSpec(ic, t, trial_seed(self.name, ic, t, eval_seed), {"initial_condition": ic})
                     for ic in range(len(self.initial_conditions)) for t in range(TRIALS_PER_IC))

    def make_env(self, **kwargs: Any) -> Any:
        """A `RobosuiteEnv` (kwargs: render_mode, width, height, camera)."""
        from tasks.robosuite.env import RobosuiteEnv  # the env imports this module

        return RobosuiteEnv(self, **kwargs)

    def sample_placement(self, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(self.place_low, self.place_high)

    def resting_pose(self, env: Any, object_name: str, x: float, y: float, yaw: float
                     ) -> tuple[np.ndarray, np.ndarray]:
        """Pose of a robosuite object at (x, y) from the table centre, heading yaw, its bottom `z_offset`
        above the table top (as robosuite's own samplers place it)."""
        obj = next(o for o in env.model.mujoco_objects if o.name == object_name)
        top = np.asarray(env.table_offset, dtype=np.float64)
        pos = np.array([top[0] + x, top[1] + y, top[2] + self.z_offset - obj.bottom_offset[2]])
        return pos, np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
