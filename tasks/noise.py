"""The noise model of a task: what a real robot adds, all drawn from the trial's seed.

Three sources, each a named magnitude (standard deviations; metres and radians) so that a task can raise
one in a new task version:

- sensor noise: Gaussian, independent per control step, on every observed position, orientation and
  the chopstick opening (motion capture and joint encoders);
- actuation noise: added to the tracked target (pose and opening) before the joint servos see it. It is
  an AR(1) process with per-step correlation `actuation_corr`, so an error persists for a few control
  steps: a feedback expert corrects it, a cloned policy drifts into states the demos never visited;
- placement jitter: the object's placement (position, heading) and the end effector's start position
  are jittered around the nominal placement.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from functools import cached_property

import mujoco
import numpy as np

from tasks.layout import Layout


@dataclass(frozen=True)
class NoiseModel:
    sensor_pos: float = 0.0005  # m, on each observed position coordinate
    sensor_rot: float = 0.01  # rad, random rotation of each observed orientation
    sensor_opening: float = 0.0003  # m, on the observed chopstick opening
    actuation_pos: float = 0.002  # m, stationary std of the target position error
    actuation_rot: float = 0.02  # rad, stationary std of the target orientation error
    actuation_opening: float = 0.001  # m, stationary std of the target opening error
    actuation_corr: float = 0.7  # AR(1) correlation of the actuation error between control steps
    placement_pos: float = 0.003  # m, object position jitter around its placement
    placement_yaw: float = 0.1  # rad, object heading jitter around its placement
    start_pos: float = 0.01  # m, end-effector start position jitter around home

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    def sensor_std(self, layout: Layout) -> np.ndarray:
        """The std of the sensor noise on each dimension of `layout`, in its observation units (what
        SensorNoise adds): `sensor_pos` on positions, `sensor_opening` on openings, none on other kinds;
        on each quaternion component sqrt(3)/4 x `sensor_rot`, the component's std under a rotation by
        N(0, sensor_rot^2) per axis averaged over the 4 components (q <- q exp(w/2): the 3 axes' variance
        (sensor_rot/2)^2 each, spread over the 4 components; exact to first order in sensor_rot)."""
        std = np.zeros(layout.dim)
        for part in layout.parts:
            if part.kind == "position":
                std[part.slice] = self.sensor_pos
            elif part.kind == "opening":
                std[part.slice] = self.sensor_opening
            elif part.kind == "quaternion":
                std[part.slice] = np.sqrt(3) / 4 * self.sensor_rot
        return std

    def initial_actuation(self, rng: np.random.Generator) -> np.ndarray:
        """A draw from the stationary distribution of the actuation error: [pos(3), rotvec(3), opening]."""
        return self._scale * rng.standard_normal(7)

    def next_actuation(self, error: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return self.actuation_corr * error + self._innovation * rng.standard_normal(7)

    @cached_property
    def _innovation(self) -> np.ndarray:
        """Std of the AR(1) innovation that keeps the stationary std at the stated magnitudes."""
        return np.sqrt(1.0 - self.actuation_corr ** 2) * self._scale

    @cached_property
    def _scale(self) -> np.ndarray:
        return np.array([self.actuation_pos] * 3 + [self.actuation_rot] * 3 + [self.actuation_opening])


class SensorNoise:
    """The sensor noise of one observation layout, by part kind: positions and openings get additive
    Gaussian noise (`sensor_pos`, `sensor_opening`), each quaternion a random rotation (`sensor_rot`),
    from one normal draw per noisy degree of freedom."""

    def __init__(self, noise: NoiseModel, layout: Layout):
        additive, scale, quats = [], [], []
        for part in layout.parts:
            if part.kind == "quaternion":
                quats.append(part.start)
            elif part.kind in ("position", "opening"):
                additive.extend(range(part.start, part.stop))
                sigma = noise.sensor_pos if part.kind == "position" else noise.sensor_opening
                scale.extend([sigma] * part.size)
        self._additive = np.array(additive, dtype=np.int64)
        self._scale = np.array(scale)
        self._quat_starts = tuple(quats)
        self._sensor_rot = noise.sensor_rot
        self._dims = len(additive) + 3 * len(quats)

    def apply(self, obs: np.ndarray, rng: np.random.Generator) -> None:
        """Add the noise to the true observation `obs` (float64) in place; quaternions stay unit, w >= 0."""
        z = rng.standard_normal(self._dims)
        n = len(self._additive)
        obs[self._additive] += self._scale * z[:n]
        rot = self._sensor_rot * z[n:]
        for k, start in enumerate(self._quat_starts):
            q = obs[start:start + 4]  # a view: updated in place
            mujoco.mju_quatIntegrate(q, rot[3 * k:3 * k + 3], 1.0)  # q <- q * exp(rotation noise)
            mujoco.mju_normalize4(q)
            if q[0] < 0:
                q *= -1
