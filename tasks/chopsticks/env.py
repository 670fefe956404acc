"""The gymnasium environment shared by every task: a chopstick end effector in a task's scene.

Observation (float32, `task.obs_layout`): end-effector position and orientation, chopstick opening,
object pose, then the task's extra parts; each with sensor noise. Action (float32, `task.act_layout`):
an absolute target pose (position, quaternion) and opening, held for one control step (50 physics
steps at 1 kHz) after actuation noise is added. Episodes end on success (terminated) or at the task's
time limit (truncated); the reward is 1 on the step that succeeds, else 0.

Reset options: `{"initial_condition": k}` starts at the task's k-th fixed initial condition,
`{"placement": array}` at a given placement; otherwise the placement is drawn from the task's workspace
distribution away from the initial conditions (demonstrations). Everything random comes from the reset
seed, so a trial is exactly repeatable.
"""

from __future__ import annotations

import math

import gymnasium
import mujoco
import numpy as np

from tasks import quat
from tasks.chopsticks import scene
from tasks.chopsticks.task import Task
from tasks.env_base import EnvBase
from tasks.noise import SensorNoise

# MuJoCo's full physics state plus the poses of mocap bodies: fixtures a task places per trial (GearInsertion's
# board and feeder) live in data.mocap_pos, not in qpos. Restore with mujoco.mj_setState(m, d, state, STATE_SPEC).
STATE_SPEC = (mujoco.mjtState.mjSTATE_FULLPHYSICS | mujoco.mjtState.mjSTATE_MOCAP_POS
              | mujoco.mjtState.mjSTATE_MOCAP_QUAT)


class ChopstickEnv(EnvBase):
    metadata = {"render_modes": ["rgb_array"], "render_fps": scene.CONTROL_HZ}

    def __init__(self, task: str | Task, render_mode: str | None = None, width: int = 320,
                 height: int = 240, camera: str = "front"):
        super().__init__(task, render_mode)
        task = self.task
        self.model = task.model()
        self.data = mujoco.MjData(self.model)
        self._ee_qpos = np.array([self.model.joint(j).qposadr[0] for j in scene.EE_JOINTS])
        self._stick_qpos = np.array([self.model.joint(j).qposadr[0] for j in scene.STICK_JOINTS])
        self._ee_body = self.model.body("ee").id
        self._tcp = self.model.site("tcp").id
        self._object = self.model.body(task.object_body).id
        self._width, self._height, self._camera = width, height, camera
        self._renderer: mujoco.Renderer | None = None
        self._sensor = SensorNoise(task.noise, task.obs_layout)
        self._pos_low, self._pos_high = scene.POS_LOW.tolist(), scene.POS_HIGH.tolist()
        self._euler_low, self._euler_high = scene.EULER_LOW.tolist(), scene.EULER_HIGH.tolist()
        self.action_space, self.observation_space = _spaces(task)

    # ---- gymnasium API (reset and step: tasks.env_base.EnvBase) --------------------------------------
    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, self._height, self._width)
        self._renderer.update_scene(self.data, camera=self._camera)
        return self._renderer.render()

    def close(self):
        # Close the renderer explicitly: left to interpreter shutdown it raises a ctypes error (OSMesa).
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ---- internals -----------------------------------------------------------------------------------
    def state(self) -> np.ndarray:
        """The full physics state (`STATE_SPEC`), e.g. for the dataset's `states`."""
        out = np.empty(mujoco.mj_stateSize(self.model, STATE_SPEC))
        mujoco.mj_getState(self.model, self.data, out, STATE_SPEC)
        return out

    def _start_episode(self, rng: np.random.Generator) -> None:
        task, m, d = self.task, self.model, self.data
        mujoco.mj_resetData(m, d)
        task.place(m, d, self._placement, rng)
        start, euler, opening = task.start_setpoint(self._placement, rng)
        theta = float(scene.opening_to_angle(opening))
        setpoint = np.concatenate([start, euler, [theta, theta]])
        d.qpos[self._ee_qpos] = setpoint[:6]
        d.qpos[self._stick_qpos] = theta
        d.ctrl[:] = setpoint
        d.act[:] = setpoint  # the servos' filtered set points start at rest
        mujoco.mj_forward(m, d)

    def _apply_action(self, a: list[float]) -> None:
        self.data.ctrl[:] = self._servo_setpoints(a)
        mujoco.mj_step(self.model, self.data, nstep=scene.PHYSICS_STEPS_PER_ACTION)

    def _is_success(self) -> bool:
        return self.task.is_success(self.model, self.data)

    def _servo_setpoints(self, a: list[float]) -> list[float]:
        """Joint set points for action `a` after actuation noise (the AR(1) error advances one step).
        Scalar math on purpose: numpy's per-call overhead on 3- and 4-vectors would rival the physics."""
        err = self._actuation_error = self.task.noise.next_actuation(self._actuation_error, self.np_random)
        e = err.tolist()
        lo, hi = self._pos_low, self._pos_high
        pos = [min(max(a[i], lo[i]), hi[i]) + e[i] for i in range(3)]
        q = quat.mul_floats(quat.normalize_floats(a[3:7]), quat.rotvec_floats(e[3:6]))  # target * error
        euler = quat.to_euler_xyz(q)
        lo, hi = self._euler_low, self._euler_high
        euler = [min(max(euler[i], lo[i]), hi[i]) for i in range(3)]
        opening = min(max(a[7], scene.OPENING_LOW), scene.OPENING_HIGH) + e[6]
        theta = math.asin(min(max(opening / (2 * scene.TIP_ARM), -1.0), 1.0))
        return [*pos, *euler, theta, theta]

    def _observe(self) -> np.ndarray:
        """The observation: true values plus sensor noise, one normal draw per noisy degree of freedom
        (positions and the opening additive, orientations a random rotation)."""
        d = self.data
        left, right = d.qpos[self._stick_qpos].tolist()
        parts = [d.site_xpos[self._tcp], d.xquat[self._ee_body],
                 [scene.TIP_ARM * (math.sin(left) + math.sin(right))],
                 d.xpos[self._object], self.task.observed_object_quat(self.model, d)]
        if self.task.extra_obs:
            parts.append(self.task.extra_observation(self.model, d))
        obs = np.concatenate(parts)
        self._sensor.apply(obs, self.np_random)
        return obs.astype(np.float32)


_SPACES: dict[str, tuple[gymnasium.spaces.Box, gymnasium.spaces.Box]] = {}


def _spaces(task: Task) -> tuple[gymnasium.spaces.Box, gymnasium.spaces.Box]:
    """(action space, observation space) of a task, built once (a Box costs a millisecond)."""
    if task.gym_id not in _SPACES:
        low = np.concatenate([scene.POS_LOW, -np.ones(4), [scene.OPENING_LOW]]).astype(np.float32)
        high = np.concatenate([scene.POS_HIGH, np.ones(4), [scene.OPENING_HIGH]]).astype(np.float32)
        _SPACES[task.gym_id] = (
            gymnasium.spaces.Box(low, high, dtype=np.float32),
            gymnasium.spaces.Box(-np.inf, np.inf, shape=(task.obs_layout.dim,), dtype=np.float32))
    return _SPACES[task.gym_id]
