"""Step a batch of trials of one task together under one policy (the protocol's and the demos' loop).

The policy is reset once for the batch, then asked once per control step for the actions of all trials
still running; each trial is recorded when it ends (success or time limit).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tasks.env import ChopstickEnv
from tasks.policy import Policy
from tasks.task import Task


@dataclass
class Episode:
    success: bool
    steps: int
    placement: np.ndarray
    # Recorded only with record=True (robomimic's per-demo arrays): obs/next_obs [T, obs_dim],
    # actions [T, act_dim], states [T, state_dim] (the state before each action), rewards, dones [T].
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    frames: list[np.ndarray] = field(default_factory=list)


def run_episodes(task: Task, policy: Policy, reset_seeds: Sequence[int],
                 reset_options: Sequence[dict[str, Any] | None], policy_seed: int, *, record: bool = False,
                 envs: Sequence[ChopstickEnv] | None = None, env_ids: Sequence[int] | None = None,
                 num_envs: int | None = None, render: bool = False) -> list[Episode]:
    """Run one episode per seed, all stepped together. `env_ids` (default 0..B-1) are the ids the policy
    sees for the rows, after `policy.reset(num_envs, policy_seed)` (default num_envs = B); passing the
    same ids and num_envs as an earlier batch replays those trials exactly."""
    batch = len(reset_seeds)
    envs = list(envs) if envs is not None else [ChopstickEnv(task) for _ in range(batch)]
    ids = np.asarray(env_ids if env_ids is not None else range(batch), dtype=np.int64)
    policy.reset(num_envs if num_envs is not None else batch, seed=policy_seed)

    obs = np.zeros((batch, task.obs_layout.dim), dtype=np.float32)
    placements = []
    for i, (env, seed, options) in enumerate(zip(envs, reset_seeds, reset_options, strict=True)):
        obs[i], info = env.reset(seed=int(seed), options=options)
        placements.append(info["placement"])
    logs: list[dict[str, list[np.ndarray]]] = [
        {k: [] for k in ("obs", "next_obs", "actions", "states", "rewards", "dones")} for _ in range(batch)]
    frames: list[list[np.ndarray]] = [[env.render()] if render else [] for env in envs]
    done: list[Episode | None] = [None] * batch
    running = np.arange(batch)
    while len(running):
        actions = np.asarray(policy.act(obs[running], ids[running]), dtype=np.float32)
        still = []
        for row, i in enumerate(running.tolist()):
            env = envs[i]
            state = env.state() if record else None
            next_obs, reward, terminated, truncated, info = env.step(actions[row])
            if record:
                log = logs[i]
                log["obs"].append(obs[i].copy())
                log["next_obs"].append(next_obs)
                log["actions"].append(actions[row])
                log["states"].append(state)
                log["rewards"].append(reward)
                log["dones"].append(terminated or truncated)
            if render:
                frames[i].append(env.render())
            obs[i] = next_obs
            if terminated or truncated:
                arrays = {}
                if record:
                    arrays = {k: np.asarray(v, dtype=np.float64 if k == "states" else None)
                              for k, v in logs[i].items()}
                    arrays["rewards"] = arrays["rewards"].astype(np.float32)
                    arrays["dones"] = arrays["dones"].astype(np.int64)
                done[i] = Episode(bool(terminated), int(info["steps"]), placements[i], arrays, frames[i])
            else:
                still.append(i)
        running = np.asarray(still, dtype=np.int64)
    return [e for e in done if e is not None]
