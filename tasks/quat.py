"""Quaternion helpers (w-x-y-z, MuJoCo's convention) for vectors of shape (4,)."""

from __future__ import annotations

import numpy as np

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b (rotate by b, then by a, in the fixed frame)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ])


def normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternion with w >= 0 (q and -q are the same rotation); identity for a ~zero vector."""
    norm = float(np.linalg.norm(q))
    if not np.isfinite(norm) or norm < 1e-9:
        return IDENTITY.copy()
    q = np.asarray(q, dtype=np.float64) / norm
    return -q if q[0] < 0 else q


def from_rotvec(v: np.ndarray) -> np.ndarray:
    """Quaternion of the rotation vector v (axis * angle, radians)."""
    angle = float(np.linalg.norm(v))
    if angle < 1e-12:
        return np.array([1.0, *(0.5 * np.asarray(v, dtype=np.float64))])
    return np.array([np.cos(angle / 2), *(np.sin(angle / 2) / angle * np.asarray(v))])


def from_euler_xyz(angles: np.ndarray) -> np.ndarray:
    """Quaternion of intrinsic x-y-z Euler angles: R = Rx(a) Ry(b) Rz(c) (the base's hinge chain)."""
    a, b, c = angles
    return mul(mul(from_rotvec([a, 0, 0]), from_rotvec([0, b, 0])), from_rotvec([0, 0, c]))


def to_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = normalize(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def to_euler_xyz(q: np.ndarray) -> np.ndarray:
    """Intrinsic x-y-z Euler angles (a, b, c) with R = Rx(a) Ry(b) Rz(c); b in [-pi/2, pi/2]."""
    r = to_matrix(q)
    b = np.arcsin(np.clip(r[0, 2], -1.0, 1.0))
    a = np.arctan2(-r[1, 2], r[2, 2])
    c = np.arctan2(-r[0, 1], r[0, 0])
    return np.array([a, b, c])


def from_yaw(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def yaw_of(q: np.ndarray) -> float:
    """Heading of the rotated x axis in the table plane."""
    r = to_matrix(q)
    return float(np.arctan2(r[1, 0], r[0, 0]))


def angle_between(a: np.ndarray, b: np.ndarray) -> float:
    """Rotation angle (radians) between two orientations."""
    dot = abs(float(np.dot(normalize(a), normalize(b))))
    return float(2 * np.arccos(min(1.0, dot)))
