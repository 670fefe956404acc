"""The gymnasium environment of a robosuite task: robosuite's own env, with this project's interface.

Each step is one call of robosuite's own `env.step` (the Panda under the BASIC composite controller, the
arm's OSC_POSE tracking an absolute world-frame pose at 20 Hz). Around it the wrapper adds:

- action (float32, `task.act_layout`): target position, target orientation (w-x-y-z, relative to the
  gripper pointing down: `tasks.robosuite.task.HOME_ROT`) and target opening (m, between the fingers),
  after actuation noise (the task's AR(1) error, as the chopstick tasks). The opening becomes robosuite's
  gripper command: close or open one of robosuite's gripper increments (0.2 of its range, 8 mm of
  opening) while the commanded opening is more than half an increment from the target, else hold.
- observation (float32, `task.obs_layout`): grip-site position and orientation, finger opening, the
  object's pose, the task's extras, each with sensor noise (positions and the opening additive,
  orientations a random rotation).
- placement: robosuite's random placement sampler is replaced by the task's poses for the trial
  (an initial condition, a given placement, or a demo placement away from every initial condition),
  jittered by the placement noise; robosuite's robot initialization noise is drawn from the trial's
  generator too. Everything random comes from the reset seed, so a trial is exactly repeatable.
- success: robosuite's own `_check_success()` after every step (terminated; reward 1 on that step);
  truncated at the task's time limit.

Reset options: `{"initial_condition": k}`, `{"placement": array}`, or none (a demo placement).
`state()` is robosuite's flattened sim state (time, qpos, qvel), restorable with
`sim.set_state_from_flattened` (the `states` of robomimic's datasets).
"""

from __future__ import annotations

import gymnasium
import mujoco
import numpy as np

from tasks import quat
from tasks.env_base import EnvBase
from tasks.noise import SensorNoise
from tasks.robosuite import suite
from tasks.robosuite.task import HOME_ROT, RobosuiteTask

GRIPPER_SPEED = 0.2  # robosuite's PandaGripper: change of its normalised command per step
MAX_OPENING = 0.08  # m between the Panda's fingers, fully open
_HOME_QUAT = np.empty(4)
mujoco.mju_mat2Quat(_HOME_QUAT, HOME_ROT.reshape(-1))


class _FixedPlacements:
    """Stands in for robosuite's placement sampler: the poses the wrapper set for the coming reset."""

    def __init__(self):
        self.objects: list = []
        self.poses: dict[str, tuple[np.ndarray, np.ndarray]] = {}

    def reset(self) -> None:
        self.objects = []

    def add_objects(self, objects) -> None:
        self.objects.extend(objects if isinstance(objects, list | tuple) else [objects])

    def sample(self, fixtures=None, reference=None, on_top=True) -> dict:
        return {o.name: (*self.poses[o.name], o) for o in self.objects if o.name in self.poses}


class RobosuiteEnv(EnvBase):
    metadata = {"render_modes": ["rgb_array"], "render_fps": suite.CONTROL_HZ}

    def __init__(self, task: str | RobosuiteTask, render_mode: str | None = None, width: int = 320,
                 height: int = 240, camera: str = "agentview"):
        super().__init__(task, render_mode)
        task = self.task
        robosuite = suite.load()
        self._placements = _FixedPlacements()
        kwargs = task.env_kwargs()
        if render_mode is not None:
            kwargs["has_offscreen_renderer"] = True
        self.env = robosuite.make(task.env_name, placement_initializer=self._placements, **kwargs)
        if render_mode is not None and camera not in self.env.sim.model.camera_names:
            raise ValueError(f"camera {camera!r}: the scene's cameras are {list(self.env.sim.model.camera_names)}")
        self._width, self._height, self._camera = width, height, camera
        robot = self.env.robots[0]
        self._gripper = robot.gripper["right"]
        self._site = robot.eef_site_id["right"]
        self._fingers = [self.env.sim.model.get_joint_qpos_addr(j) for j in self._gripper.joints]
        obj = next(o for o in self.env.model.mujoco_objects if o.name == task.object_name)
        self._object_body = self.env.sim.model.body_name2id(obj.root_body)
        self._frame = quat.from_yaw(-task.object_yaw).tolist()  # conj(from_yaw(object_yaw))
        self._sensor = SensorNoise(task.noise, task.obs_layout)

        # target positions: the table's surroundings (the space is descriptive: targets are not clipped)
        low = np.array([-1.0, -1.0, 0.5] + [-1.0] * 4 + [0.0], dtype=np.float32)
        high = np.array([1.0, 1.0, 1.5] + [1.0] * 4 + [MAX_OPENING], dtype=np.float32)
        self.action_space = gymnasium.spaces.Box(low, high, dtype=np.float32)
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, shape=(task.obs_layout.dim,),
                                                      dtype=np.float32)
        self._placement = np.zeros(3)  # (x, y, heading) until the first reset

    # ---- gymnasium API (reset and step: tasks.env_base.EnvBase) --------------------------------------
    def render(self):
        if self.render_mode != "rgb_array":
            return None
        # robosuite renders in OpenGL's convention (bottom row first)
        return self.env.sim.render(self._width, self._height, camera_name=self._camera)[::-1]

    def close(self):
        self.env.close()

    # ---- internals -----------------------------------------------------------------------------------
    def state(self) -> np.ndarray:
        """robosuite's flattened sim state (time, qpos, qvel): robomimic's `states`."""
        return np.asarray(self.env.sim.get_state().flatten(), dtype=np.float64)

    def _start_episode(self, rng: np.random.Generator) -> None:
        self._placements.poses = self.task.object_poses(self.env, self._placement, rng)
        self.env.rng = rng  # robosuite draws the robot's initialization noise from env.rng at reset
        self.env.reset()

    def _apply_action(self, a: list[float]) -> None:
        self.env.step(self._robosuite_action(a))

    def _is_success(self) -> bool:
        return bool(self.env._check_success())

    def _robosuite_action(self, a: list[float]) -> np.ndarray:
        """robosuite's action for target `a` after actuation noise: world position, world rotation vector,
        gripper command in {-1 (open), 0 (hold), 1 (close)}."""
        err = self._actuation_error = self.task.noise.next_actuation(self._actuation_error, self.np_random)
        e = err.tolist()
        pos = [a[i] + e[i] for i in range(3)]
        q = quat.mul_floats(quat.normalize_floats(a[3:7]), quat.rotvec_floats(e[3:6]))  # target * error
        world = np.array(quat.mul_floats(q, _HOME_QUAT.tolist()))
        rotvec = np.empty(3)
        mujoco.mju_quat2Vel(rotvec, world, 1.0)
        opening = a[7] + e[6]
        # robosuite's normalised gripper command u: commanded opening = MAX_OPENING * (1 + u) / 2
        u = float(self._gripper.current_action[0])
        goal = 2 * min(max(opening, 0.0), MAX_OPENING) / MAX_OPENING - 1
        grip = 0.0 if abs(goal - u) <= GRIPPER_SPEED / 2 else (-1.0 if goal > u else 1.0)
        return np.array([*pos, *rotvec, grip])

    def _observe(self) -> np.ndarray:
        data = self.env.sim.data
        world = np.empty(4)
        mujoco.mju_mat2Quat(world, data.site_xmat[self._site])
        rel = quat.normalize_floats(quat.mul_floats(world.tolist(), [_HOME_QUAT[0], *(-_HOME_QUAT[1:])]))
        body = self._object_body
        parts = [data.site_xpos[self._site], rel, [data.qpos[self._fingers[0]] - data.qpos[self._fingers[1]]],
                 data.xpos[body], quat.normalize_floats(quat.mul_floats(data.xquat[body].tolist(), self._frame))]
        if self.task.extra_obs:
            parts.append(self.task.extra_observation(self.env))
        obs = np.concatenate(parts)
        self._sensor.apply(obs, self.np_random)
        return obs.astype(np.float32)
