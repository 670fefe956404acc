"""`Demos`: the transitions a method trains on, whatever their source (the project's expert, a fixed file).

Generic: it holds nothing that only one family's files have. Built from trajectories by `from_trajectories`,
which makes next observations per trajectory the way CCIL's reference code does when a source has none
(obs[1:] of each trajectory, the last transition dropped).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from tasks.layout import Layout


@dataclass
class Demos:
    """Transitions of the first `num_demos` trajectories of a source, flattened in trajectory order."""

    obs: np.ndarray  # float32 [N, obs_dim]
    actions: np.ndarray  # float32 [N, act_dim]
    next_obs: np.ndarray | None  # float32 [N, obs_dim]; None if the source has none (BC needs none)
    demo_index: np.ndarray  # int64 [N], which trajectory each transition belongs to
    time_index: np.ndarray  # int64 [N], step within its trajectory
    obs_layout: Layout
    act_layout: Layout
    num_demos: int
    task: str = ""  # the task the demos are for (the env a policy trained on them is evaluated on)
    task_version: int | None = None
    sha256: str = ""  # content digest of the source (file bytes; a directory's files)
    source: str = ""  # the data source's name (tasks.sources.SOURCES), e.g. "expert", "ccil_pickle"


def from_trajectories(observations: Sequence[np.ndarray], actions: Sequence[np.ndarray],
                      next_observations: Sequence[np.ndarray] | None, obs_layout: Layout, act_layout: Layout,
                      **fields: object) -> Demos:
    """Flatten trajectories. Without `next_observations`, each trajectory of T observations and actions
    gives T - 1 transitions (obs[t], actions[t], obs[t + 1]), as the reference code builds them."""
    obs, acts, nxt = [], [], []
    for k, (o, a) in enumerate(zip(observations, actions, strict=True)):
        if next_observations is None:
            o, a, n = o[:-1], a[:-1], o[1:]
        else:
            n = next_observations[k]
        obs.append(o)
        acts.append(a)
        nxt.append(n)
    lengths = [len(a) for a in acts]
    return Demos(
        obs=np.concatenate(obs).astype(np.float32), actions=np.concatenate(acts).astype(np.float32),
        next_obs=np.concatenate(nxt).astype(np.float32),
        demo_index=np.repeat(np.arange(len(lengths), dtype=np.int64), lengths),
        time_index=np.concatenate([np.arange(n, dtype=np.int64) for n in lengths]),
        obs_layout=obs_layout, act_layout=act_layout, num_demos=len(lengths), **fields)  # type: ignore[arg-type]
