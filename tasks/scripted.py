"""What the scripted experts share: per-trial state, per-trial random variation, rate-limited motion.

An expert is a feedback controller on the observation alone (the same vector a trained policy sees)
acting through the same action interface. It keeps one small state per trial (its phase and its last
commanded target) and draws per-trial variation (speeds, heights, offsets) from
(reset seed, env id), so a trial's expert behaviour does not depend on which other trials share the batch.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tasks import quat
from tasks.layout import Layout


class ScriptedExpert:
    """Base class: subclasses implement `new_trial(rng, obs)` and `act_one(state, obs)`."""

    name: str = "expert"

    def __init__(self, obs_layout: Layout, act_layout: Layout):
        self.obs_layout, self.act_layout = obs_layout, act_layout
        self._seed = 0
        self._states: dict[int, Any] = {}

    def reset(self, num_envs: int, seed: int | None = None) -> None:
        self._seed = 0 if seed is None else int(seed)
        self._states = {}

    def act(self, observations: np.ndarray, env_ids: np.ndarray) -> np.ndarray:
        out = np.empty((len(observations), self.act_layout.dim), dtype=np.float32)
        for row, (obs, env_id) in enumerate(zip(observations, env_ids, strict=True)):
            obs = self.parse(obs)
            state = self._states.get(int(env_id))
            if state is None:
                rng = np.random.default_rng([self._seed, int(env_id)])
                state = self._states[int(env_id)] = self.new_trial(rng, obs)
            out[row] = self.act_one(state, obs)
        return out

    def parse(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        return {p.name: np.asarray(obs[p.slice], dtype=np.float64) for p in self.obs_layout.parts}

    def new_trial(self, rng: np.random.Generator, obs: dict[str, np.ndarray]) -> Any:
        raise NotImplementedError

    def act_one(self, state: Any, obs: dict[str, np.ndarray]) -> np.ndarray:
        raise NotImplementedError


def step_towards(current: np.ndarray, goal: np.ndarray, max_step: float) -> np.ndarray:
    """Move from `current` towards `goal` by at most `max_step` (Euclidean)."""
    delta = np.asarray(goal) - current
    dist = float(np.linalg.norm(delta))
    return np.array(goal, dtype=np.float64) if dist <= max_step else current + delta * (max_step / dist)


def action(pos: np.ndarray, yaw: float, opening: float) -> np.ndarray:
    """An action (target_pos, target_quat, target_opening) with the sticks vertical, heading `yaw`."""
    return np.concatenate([pos, quat.from_yaw(yaw), [opening]])


def fold_yaw(yaw: float, period: float) -> float:
    """The heading equivalent to `yaw` modulo `period` (an object's symmetry) closest to zero."""
    return float((yaw + period / 2) % period - period / 2)
