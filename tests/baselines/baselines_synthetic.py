"""Synthetic datasets with known dynamics and experts, in the Demos shape of tasks.datasets."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tasks.layout import Layout


@dataclass
class SyntheticDemos:
    """Same fields as tasks.datasets.Demos."""

    obs: np.ndarray
    next_obs: np.ndarray
    actions: np.ndarray
    demo_index: np.ndarray
    time_index: np.ndarray
    obs_layout: Layout
    act_layout: Layout
    num_demos: int
    task: str = "synthetic"
    task_version: int = 1
    sha256: str = "0" * 64


@dataclass
class LinearSystem:
    """s' = s + A s + B a, expert a = M s + c + exploration noise."""

    A: np.ndarray
    B: np.ndarray
    M: np.ndarray
    c: np.ndarray

    def step(self, s: np.ndarray, a: np.ndarray) -> np.ndarray:
        return s + s @ self.A.T + a @ self.B.T

    def expert(self, s: np.ndarray) -> np.ndarray:
        return s @ self.M.T + self.c


def linear_system(obs_dim: int = 4, act_dim: int = 2, seed: int = 0) -> LinearSystem:
    rng = np.random.default_rng(seed)
    A = rng.normal(0, 0.15, (obs_dim, obs_dim))
    B = rng.normal(0, 0.3, (obs_dim, act_dim))
    M = rng.normal(0, 0.5, (act_dim, obs_dim))
    c = rng.normal(0, 0.5, act_dim)
    return LinearSystem(A, B, M, c)


def linear_demos(system: LinearSystem, num_demos: int = 20, steps: int = 25, action_noise: float = 0.3,
                 seed: int = 0) -> SyntheticDemos:
    rng = np.random.default_rng(seed + 1)
    obs_dim, act_dim = system.A.shape[0], system.B.shape[1]
    obs, nxt, act, di, ti = [], [], [], [], []
    for d in range(num_demos):
        s = rng.normal(0, 1, obs_dim)
        for t in range(steps):
            a = system.expert(s) + rng.normal(0, action_noise, act_dim)
            s_next = system.step(s, a)
            obs.append(s), act.append(a), nxt.append(s_next), di.append(d), ti.append(t)
            s = np.clip(s_next, -3, 3)  # stay in a bounded region
    f32 = lambda x: np.asarray(x, dtype=np.float32)  # noqa: E731
    return SyntheticDemos(f32(obs), f32(nxt), f32(act), np.asarray(di, dtype=np.int64),
                          np.asarray(ti, dtype=np.int64),
                          Layout.build(("state", obs_dim, "vector")), Layout.build(("command", act_dim, "vector")),
                          num_demos)


def pose_demos(num_demos: int = 6, steps: int = 20, seed: int = 0) -> SyntheticDemos:
    """Observations and actions with position/quaternion/opening parts (a drifting pose)."""
    rng = np.random.default_rng(seed)
    obs_layout = Layout.build(("ee_pos", 3, "position"), ("ee_quat", 4, "quaternion"), ("opening", 1, "opening"))
    act_layout = Layout.build(("target_pos", 3, "position"), ("target_quat", 4, "quaternion"),
                              ("target_opening", 1, "opening"))
    obs, nxt, act, di, ti = [], [], [], [], []
    for d in range(num_demos):
        pos, angle, opening = rng.normal(0, 0.05, 3), rng.uniform(-0.5, 0.5), 0.3
        for t in range(steps):
            quat = np.array([np.cos(angle / 2), 0, 0, np.sin(angle / 2)])
            target = (pos + 0.01, angle + 0.05, opening - 0.01)
            target_quat = np.array([np.cos(target[1] / 2), 0, 0, np.sin(target[1] / 2)])
            o = np.concatenate([pos, quat, [opening]])
            a = np.concatenate([target[0], target_quat, [target[2]]])
            pos, angle, opening = pos + 0.5 * 0.01, angle + 0.5 * 0.05, opening - 0.5 * 0.01
            quat_next = np.array([np.cos(angle / 2), 0, 0, np.sin(angle / 2)])
            obs.append(o), act.append(a), nxt.append(np.concatenate([pos, quat_next, [opening]]))
            di.append(d), ti.append(t)
    f32 = lambda x: np.asarray(x, dtype=np.float32)  # noqa: E731
    return SyntheticDemos(f32(obs), f32(nxt), f32(act), np.asarray(di, dtype=np.int64),
                          np.asarray(ti, dtype=np.int64), obs_layout, act_layout, num_demos)
