"""Quaternion helpers (w-x-y-z, MuJoCo's convention) on 4-sequences.

Scalar math (no numpy per call): the environment calls these once or twice per control step, where
numpy's per-call overhead on a 4-vector would be a visible fraction of the physics.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
Quat = Sequence[float]


def _floats(q: Sequence[float]) -> list[float]:
    return q.tolist() if isinstance(q, np.ndarray) else [float(v) for v in q]


def mul(a: Quat, b: Quat) -> np.ndarray:
    """Hamilton product a * b (rotate by b, then by a, in the fixed frame)."""
    return np.array(mul_floats(_floats(a), _floats(b)))


def mul_floats(a: list[float], b: list[float]) -> list[float]:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return [aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw]


def normalize(q: Quat) -> np.ndarray:
    """Unit quaternion with w >= 0 (q and -q are the same rotation); identity for a ~zero or
    non-finite vector."""
    return np.array(normalize_floats(_floats(q)))


def normalize_floats(q: list[float]) -> list[float]:
    w, x, y, z = q
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if not (norm > 1e-9 and math.isfinite(norm)):
        return [1.0, 0.0, 0.0, 0.0]
    if w < 0:
        norm = -norm
    return [w / norm, x / norm, y / norm, z / norm]


def from_rotvec(v: Sequence[float]) -> np.ndarray:
    """Quaternion of the rotation vector v (axis * angle, radians)."""
    return np.array(rotvec_floats(_floats(v)))


def rotvec_floats(v: list[float]) -> list[float]:
    x, y, z = v
    angle = math.sqrt(x * x + y * y + z * z)
    if angle < 1e-12:
        return [1.0, 0.5 * x, 0.5 * y, 0.5 * z]
    k = math.sin(angle / 2) / angle
    return [math.cos(angle / 2), k * x, k * y, k * z]


def from_euler_xyz(angles: Sequence[float]) -> np.ndarray:
    """Quaternion of intrinsic x-y-z Euler angles: R = Rx(a) Ry(b) Rz(c) (the base's hinge chain)."""
    a, b, c = angles
    return mul(mul(from_rotvec([a, 0, 0]), from_rotvec([0, b, 0])), from_rotvec([0, 0, c]))


def to_matrix(q: Quat) -> np.ndarray:
    w, x, y, z = normalize(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def to_euler_xyz(q: Quat) -> list[float]:
    """Intrinsic x-y-z Euler angles [a, b, c] with R = Rx(a) Ry(b) Rz(c); b in [-pi/2, pi/2]."""
    w, x, y, z = normalize_floats(_floats(q))
    b = math.asin(min(1.0, max(-1.0, 2 * (x * z + w * y))))  # R[0, 2]
    a = math.atan2(-2 * (y * z - w * x), 1 - 2 * (x * x + y * y))  # -R[1, 2], R[2, 2]
    c = math.atan2(-2 * (x * y - w * z), 1 - 2 * (y * y + z * z))  # -R[0, 1], R[0, 0]
    return [a, b, c]


def from_yaw(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def yaw_of(q: Quat) -> float:
    """Heading of the rotated x axis in the table plane."""
    w, x, y, z = normalize_floats(_floats(q))
    return math.atan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z))


def angle_between(a: Quat, b: Quat) -> float:
    """Rotation angle (radians) between two orientations."""
    dot = abs(float(np.dot(normalize(a), normalize(b))))
    return 2 * math.acos(min(1.0, dot))
