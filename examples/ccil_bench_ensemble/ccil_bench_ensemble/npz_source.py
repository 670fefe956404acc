"""The `npz` data source: one NumPy .npz file of flat, row-per-step arrays, the layout of LeRobot's and
D4RL's tables: `observations` [N, obs_dim], `actions` [N, act_dim], `episode_index` [N] (ints; a
trajectory is a run of rows with one index, in file order) and optionally `next_observations` [N, obs_dim].

Read with `allow_pickle=False`: an untrusted file gives numbers or an InputError naming the file, never
objects. `write` makes one from per-trajectory arrays (e.g. to hand the project's expert demos to another
tool, or back).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tasks.errors import InputError
from tasks.family import TaskSpec
from tasks.sources import FileSource, Trajectories

REQUIRED = ("observations", "actions", "episode_index")
OPTIONAL = ("next_observations",)


def read(path: Path, task: TaskSpec) -> Trajectories:
    if not path.is_file():
        raise InputError(f"dataset {path}: no such file (an .npz with {', '.join(REQUIRED)})")
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {key: npz[key] for key in npz.files}
    except Exception as exc:  # not a zip, a damaged member, an object array: bad input, not a bug
        raise InputError(f"dataset {path}: not a readable .npz of numeric arrays ({type(exc).__name__}: "
                         f"{str(exc).splitlines()[0] if str(exc) else ''})") from None
    missing = [key for key in REQUIRED if key not in arrays]
    if missing:
        raise InputError(f"dataset {path}: no {', '.join(missing)} array; it holds {sorted(arrays)}")
    for key in (*REQUIRED, *OPTIONAL):
        if key in arrays and arrays[key].dtype.kind not in "biuf":
            raise InputError(f"dataset {path}: `{key}` has dtype {arrays[key].dtype}; allowed: numbers")
    index = arrays["episode_index"]
    rows = len(arrays["actions"])
    if index.ndim != 1 or len(index) != rows or any(len(arrays[k]) != rows for k in arrays if k in REQUIRED + OPTIONAL):
        raise InputError(f"dataset {path}: {', '.join(k for k in REQUIRED + OPTIONAL if k in arrays)} must have "
                         f"one row per step each ({rows} actions)")
    starts = np.flatnonzero(np.r_[True, index[1:] != index[:-1]]) if rows else np.zeros(0, dtype=int)
    bounds = list(zip(starts, [*starts[1:], rows], strict=True))

    def cut(key: str) -> list[np.ndarray]:
        return [arrays[key][a:b].astype(np.float32) for a, b in bounds]

    nxt = cut("next_observations") if "next_observations" in arrays else None
    return Trajectories(cut("observations"), cut("actions"), nxt)


def write(path: Path, observations: list[np.ndarray], actions: list[np.ndarray],
          next_observations: list[np.ndarray] | None = None) -> Path:
    """An .npz of these trajectories, as `read` reads it."""
    arrays = {"observations": np.concatenate(observations), "actions": np.concatenate(actions),
              "episode_index": np.concatenate([np.full(len(a), k, dtype=np.int64) for k, a in enumerate(actions)])}
    if next_observations is not None:
        arrays["next_observations"] = np.concatenate(next_observations)
    with Path(path).open("wb") as f:
        np.savez(f, **arrays)
    return Path(path)


SOURCE = FileSource("npz", read, doc=__doc__.splitlines()[0])
