"""Step a batch of trials of one task together under one policy (the protocol's and the demos' loop).

Generic over task families: the envs come from `spec.make_env()`; a trial ends when its env says
terminated or truncated. Per trial it records the steps, the return (sum of rewards) and success where
the env reports it (`info["success"]`, else None). The policy is reset once for the batch, then asked
once per control step for the actions of all trials still running.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tasks.family import TaskSpec
from tasks.policy import Policy


@dataclass
class Episode:
    success: bool | None  # info["success"] of the last step; None if the env does not report success
    steps: int
    ret: float  # the sum of the rewards
    # Recorded only with record=True (robomimic's per-demo arrays): obs/next_obs [T, obs_dim],
    # actions [T, act_dim], rewards, dones [T], and states [T, state_dim] (the state before each action)
    # where the env has `state()`.
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    frames: list[np.ndarray] = field(default_factory=list)


def run_episodes(task: TaskSpec, policy: Policy, reset_seeds: Sequence[int],
                 reset_options: Sequence[dict[str, Any] | None], policy_seed: int, *, record: bool = False,
                 envs: Sequence[Any] | None = None, env_ids: Sequence[int] | None = None,
                 num_envs: int | None = None, render: bool = False) -> list[Episode]:
    """Run one episode per seed, all stepped together. `env_ids` (default 0..B-1) are the ids the policy
    sees for the rows, after `policy.reset(num_envs, policy_seed)` (default num_envs = B); passing the
    same ids and num_envs as an earlier batch replays those trials exactly."""
    batch = len(reset_seeds)
    envs = list(envs) if envs is not None else [task.make_env() for _ in range(batch)]
    ids = np.asarray(env_ids if env_ids is not None else range(batch), dtype=np.int64)
    policy.reset(num_envs if num_envs is not None else batch, seed=policy_seed)

    obs = np.zeros((batch, task.obs_layout.dim), dtype=np.float32)
    for i, (env, seed, options) in enumerate(zip(envs, reset_seeds, reset_options, strict=True)):
        obs[i], _ = env.reset(seed=int(seed), options=options)
    states = [getattr(env.unwrapped, "state", None) if record else None for env in envs]
    keys = ("obs", "next_obs", "actions", "states", "rewards", "dones")
    logs: list[dict[str, list[Any]]] = [{k: [] for k in keys} for _ in range(batch)]
    frames: list[list[np.ndarray]] = [[env.render()] if render else [] for env in envs]
    returns = [0.0] * batch
    steps = [0] * batch
    done: list[Episode | None] = [None] * batch
    running = np.arange(batch)
    while len(running):
        actions = np.asarray(policy.act(obs[running], ids[running]), dtype=np.float32)
        still = []
        for row, i in enumerate(running.tolist()):
            env = envs[i]
            state = states[i]() if states[i] is not None else None
            next_obs, reward, terminated, truncated, info = env.step(actions[row])
            returns[i] += float(reward)
            steps[i] += 1
            if record:
                log = logs[i]
                log["obs"].append(obs[i].copy())
                log["next_obs"].append(np.asarray(next_obs, dtype=np.float32))
                log["actions"].append(actions[row])
                if state is not None:
                    log["states"].append(state)
                log["rewards"].append(reward)
                log["dones"].append(terminated or truncated)
            if render:
                frames[i].append(env.render())
            obs[i] = next_obs
            if terminated or truncated:
                arrays = _arrays(logs[i]) if record else {}
                success = bool(info["success"]) if "success" in info else None
                done[i] = Episode(success, steps[i], returns[i], arrays, frames[i])
            else:
                still.append(i)
        running = np.asarray(still, dtype=np.int64)
    return [e for e in done if e is not None]


def _arrays(log: dict[str, list[Any]]) -> dict[str, np.ndarray]:
    arrays = {k: np.asarray(v, dtype=np.float64 if k == "states" else None) for k, v in log.items() if v}
    arrays["rewards"] = arrays["rewards"].astype(np.float32)
    arrays["dones"] = arrays["dones"].astype(np.int64)
    return arrays
