"""The policy interface shared by scripted experts and trained policies.

The protocol resets a policy for a batch of B trials, then asks it once per control step (20 Hz) for the
actions of the trials still running:

    policy.reset(num_envs=48, seed=s)
    actions = policy.act(observations, env_ids)   # float32[b, obs_dim] -> float32[b, act_dim]

`env_ids` (int64[b]) are the indices, in 0..num_envs-1 of the last reset, of the rows of `observations`:
trials drop out of the batch as they end, so a stateful policy (an expert's phase machine) uses them to
find its per-trial state; a stateless policy ignores them. A trained policy is deterministic and ignores
`seed`; an expert draws its per-trial variation (paths, speeds) from it.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Policy(Protocol):
    def reset(self, num_envs: int, seed: int | None = None) -> None: ...

    def act(self, observations: np.ndarray, env_ids: np.ndarray) -> np.ndarray: ...
