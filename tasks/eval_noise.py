"""Evaluation noise of the protocol, for any env with flat Box spaces (a study's `[protocol] eval_noise`).

`mix` of size n (the CCIL reference's `evaluate_on_environment`, `sensor_noise_size` and
`actuator_noise_size`, both n): every observation the policy sees is o * (1 - n) + n * x with x a sample
of the observation space, and every action the env gets is a * (1 - n) + n * y with y a sample of the
action space. A sample of a Box follows gymnasium's `Box.sample` per dimension: uniform on [low, high]
where both bounds are finite, a standard normal where neither is (Hopper's observations), low + an
Exp(1) draw where only the lower bound is, high - an Exp(1) draw where only the upper bound is.

The draws come from the wrapper's own generator, seeded at every reset from the trial's reset seed
(`tasks.seeding.derive_seed("eval_noise", reset_seed)`): a trial's noise is the same whatever ran before
it, and independent of the env's own random streams. `none` (the default) is no wrapper at all.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

from tasks.errors import InputError
from tasks.seeding import derive_seed

EVAL_NOISES = ("none", "mix")


def sample_box(space: gymnasium.spaces.Box, rng: np.random.Generator) -> np.ndarray:
    """One sample of a float Box, with gymnasium's distribution per dimension (see the module docstring)."""
    low, high = np.asarray(space.low, np.float64), np.asarray(space.high, np.float64)
    lower, upper = np.isfinite(low), np.isfinite(high)
    # One draw of each kind for every dim, always in this order: the stream does not depend on the bounds.
    uniform = rng.uniform(size=space.shape)
    normal = rng.standard_normal(size=space.shape)
    exponential = rng.exponential(size=space.shape)
    out = normal
    both, only_low, only_high = lower & upper, lower & ~upper, ~lower & upper
    out[both] = low[both] + uniform[both] * (high[both] - low[both])
    out[only_low] = low[only_low] + exponential[only_low]
    out[only_high] = high[only_high] - exponential[only_high]
    return out


class MixingNoise(gymnasium.Wrapper):
    """`mix` noise of size `size` on observations and actions (see the module docstring)."""

    def __init__(self, env: gymnasium.Env, size: float):
        super().__init__(env)
        for what, space in (("observation", env.observation_space), ("action", env.action_space)):
            if not isinstance(space, gymnasium.spaces.Box):
                raise InputError(f"eval_noise 'mix' needs Box spaces; this env's {what} space is {space}")
        self.size = float(size)
        self._rng = np.random.default_rng(0)

    def _observe(self, obs: np.ndarray) -> np.ndarray:
        noise = sample_box(self.observation_space, self._rng)
        return (np.asarray(obs, np.float64) * (1 - self.size) + self.size * noise).astype(np.asarray(obs).dtype)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        if seed is not None:
            self._rng = np.random.default_rng(derive_seed("eval_noise", int(seed)))
        obs, info = self.env.reset(seed=seed, options=options)
        return self._observe(obs), info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        action = np.asarray(action)
        mixed = action.astype(np.float64) * (1 - self.size) + self.size * sample_box(self.action_space, self._rng)
        obs, reward, terminated, truncated, info = self.env.step(mixed.astype(action.dtype))
        return self._observe(obs), reward, terminated, truncated, info


def check_eval_noise(kind: str, size: float) -> None:
    """InputError unless (kind, size) is a valid evaluation noise."""
    if kind not in EVAL_NOISES:
        raise InputError(f"eval_noise {kind!r}: allowed: {', '.join(EVAL_NOISES)}")
    if kind == "none" and size != 0:
        raise InputError(f"eval_noise_size {size!r} with eval_noise 'none': give eval_noise = 'mix' (or size 0)")
    if kind != "none" and not 0 < size <= 1:
        raise InputError(f"eval_noise_size {size!r}: allowed: a number in (0, 1] (the mixing weight n)")


def with_eval_noise(env: gymnasium.Env, kind: str, size: float) -> gymnasium.Env:
    """`env` under the evaluation noise (`none`: `env` itself)."""
    check_eval_noise(kind, size)
    return env if kind == "none" else MixingNoise(env, size)
