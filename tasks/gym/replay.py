"""Does a data file agree with an env? The one-step replay error of the file's transitions in the env.

For each recorded transition (o, a, o'): restore the simulator state that o allows, apply a (clipped to
the action space, as evaluation does), and compare the env's next observation with the recorded o'. A
file recorded in this env replays with an error at float32 round-off (only what the observation does not
hold, e.g. Hopper's x position, is free); a file recorded in another version of the robot or the
simulator does not.

The MuJoCo locomotion envs of gymnasium (Hopper, Walker2d, HalfCheetah, with their default
`exclude_current_positions_from_observation=True`) observe `qpos[1:]` and `qvel`: `qpos[0]` (the x
position) is free, and every env of these robots is invariant in it, so it is set to 0. Hopper and
Walker2d clip the observed velocities to +-10: a transition whose observation holds a clipped velocity
cannot be restored exactly and is counted apart (`clipped`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium
import numpy as np

from tasks.errors import InputError

VELOCITY_CLIP = 10.0  # Hopper / Walker2d: observation = clip(qvel, -10, 10)
PERCENTILES = (50, 95, 100)


@dataclass(frozen=True)
class ReplayReport:
    """Per transition: `error` = ||env's next observation - recorded next observation||, `step` =
    ||recorded next observation - observation|| (how far one step moves, the error's scale), `clipped`
    (the observation holds a velocity at the clip, so its state was not restored exactly)."""

    env_id: str
    error: np.ndarray
    step: np.ndarray
    clipped: np.ndarray
    per_dim_rms: np.ndarray  # RMS error per observation dim, over the exactly restored transitions

    def summary(self) -> dict[str, Any]:
        """JSON-able figures: over the exactly restored transitions, the error's mean and percentiles,
        and the relative error (median error / median step)."""
        exact = ~self.clipped
        error, step = self.error[exact], self.step[exact]
        out: dict[str, Any] = {"env": self.env_id, "transitions": int(len(self.error)),
                               "restored_exactly": int(exact.sum()), "clipped": int(self.clipped.sum())}
        if exact.any():
            out["error_mean"] = float(error.mean())
            out |= {f"error_p{p}": float(np.percentile(error, p)) for p in PERCENTILES}
            out["step_median"] = float(np.median(step))
            out["relative_error_median"] = float(np.median(error) / max(np.median(step), 1e-12))
            out["per_dim_rms"] = [float(v) for v in self.per_dim_rms]
        return out


def replay(env_id: str, obs: np.ndarray, actions: np.ndarray, next_obs: np.ndarray) -> ReplayReport:
    """The one-step replay error of the transitions (o, a, o') [N, .] in `env_id` (InputError if the env's
    observation is not qpos[1:] ++ qvel of a MuJoCo model)."""
    env = gymnasium.make(env_id)
    try:
        sim = env.unwrapped
        model = getattr(sim, "model", None)
        if model is None or not hasattr(sim, "set_state"):
            raise InputError(f"task {env_id!r}: the replay check needs a MuJoCo env (set_state); this env has none")
        nq, nv = int(model.nq), int(model.nv)
        if obs.shape[1] != nq - 1 + nv or not getattr(sim, "_exclude_current_positions_from_observation", False):
            raise InputError(f"task {env_id!r}: the replay check restores observations of the form qpos[1:] ++ "
                             f"qvel ({nq - 1 + nv} dims); this env observes {obs.shape[1]} dims otherwise")
        low, high = env.action_space.low, env.action_space.high
        env.reset(seed=0)
        predicted = np.empty_like(next_obs, dtype=np.float64)
        for i, (o, a) in enumerate(zip(obs.astype(np.float64), actions.astype(np.float64), strict=True)):
            qpos = np.concatenate([[0.0], o[:nq - 1]])
            sim.set_state(qpos, o[nq - 1:])
            predicted[i] = sim.step(np.clip(a, low, high))[0]
    finally:
        env.close()
    diff = predicted - next_obs.astype(np.float64)
    clipped = (np.abs(obs[:, nq - 1:]) >= VELOCITY_CLIP - 1e-6).any(axis=1)
    exact = ~clipped
    rms = np.sqrt((diff[exact] ** 2).mean(axis=0)) if exact.any() else np.full(obs.shape[1], np.nan)
    return ReplayReport(env_id, np.linalg.norm(diff, axis=1),
                        np.linalg.norm(next_obs.astype(np.float64) - obs.astype(np.float64), axis=1), clipped, rms)
