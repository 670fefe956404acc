"""The project's expert datasets: collection with the scripted expert, HDF5 files, the cache, subsets.

File layout (robomimic's, so robomimic's own readers open it; layout version 2): `data/demo_<i>/`
holds `obs/<part>` and `next_obs/<part>` (one dataset per part of the task's `obs_layout`, e.g.
`obs/ee_pos`), `actions`, `states` (where the env has them), `rewards`, `dones`, with `num_samples` on
each demo group; `mask/train` lists every demo (no held-out split: agents are evaluated in the env); on
`data` the attributes that say how it was made: `task`, `task_version`, `obs_layout`, `act_layout`
(JSON), `expert`, `seed`, `attempts`, `kept`, `total`, `layout_version`, and `env_args` (JSON:
robomimic's `env_name` (the gym id), `type` (2, gym) and `env_kwargs`, plus the spec's `env_args()`).
Layout-1 files (a flat `obs` array per demo) still load. Demos are stored in collection order; each
starts from a placement drawn at random, so the first N demos of a file are a random subset of it and a
larger N contains a smaller one (nested subsets for data-size ablations).

The same arguments give the same bytes: every attempt has its own seed derived from (task, seed,
attempt), HDF5 object timestamps are off, and the file is written to a temporary name and renamed, so
an interrupted collection never leaves a partial file under the final name. Its SHA-256 is then written
beside it (`tasks.integrity`): a cached file is used only while it matches, and collected again otherwise.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np

from tasks import integrity
from tasks.demos import Demos
from tasks.errors import InputError
from tasks.family import TaskSpec
from tasks.layout import Layout
from tasks.registry import get_task
from tasks.rollout import Episode, run_episodes
from tasks.seeding import derive_seed
from tasks.sources.robomimic import read_obs

BATCH = 16  # attempts stepped together
ARRAYS = ("obs", "next_obs", "actions", "states", "rewards", "dones")
SPLIT = ("obs", "next_obs")  # stored as one dataset per observation layout part (robomimic's obs keys)
DATASET_LAYOUT_VERSION = 2  # 1: flat `obs`/`next_obs` arrays; 2: a group of named parts, mask/, env_args
GYM_ENV_TYPE = 2  # robomimic's EnvType.GYM_TYPE


def attempt_seed(task: str, seed: int, attempt: int) -> int:
    return derive_seed("demo", task, seed, attempt)


def collect_demos(task_name: str, num: int, seed: int,
                  progress: Callable[[int], None] | None = None) -> tuple[list[Episode], int]:
    """Run the expert from random placements until `num` successes; return them (in attempt order) and
    the number of attempts up to the last kept one. `progress(n)` is called with each new success count."""
    task = get_task(task_name)
    if num < 1:
        raise InputError(f"--num {num}: the number of demos must be at least 1")
    expert = task.make_expert()
    # attempts stepped together: BATCH, or fewer for a task whose env is costly to build (`env_batch`);
    # the envs are built once and reset for every batch
    batch = min(BATCH, getattr(task, "env_batch", None) or BATCH)
    envs = [task.make_env() for _ in range(batch)]
    kept: list[Episode] = []
    attempts = 0
    max_attempts = 20 * num + 100
    batch_index = 0
    while len(kept) < num:
        if attempts >= max_attempts:
            raise RuntimeError(f"{task_name}: only {len(kept)} of {attempts} expert attempts succeeded")
        seeds = [attempt_seed(task_name, seed, attempts + i) for i in range(batch)]
        episodes = run_episodes(task, expert, seeds, [None] * batch,
                                derive_seed("expert", task_name, seed, batch_index), record=True, envs=envs)
        batch_index += 1
        for episode in episodes:
            attempts += 1
            if episode.success:
                kept.append(episode)
                if progress is not None:
                    progress(len(kept))
                if len(kept) == num:
                    break
    return kept, attempts


def robomimic_env_args(task: TaskSpec) -> dict:
    """`env_args` as robomimic reads it (env_name, type, env_kwargs), with the family's own on top."""
    return {"env_name": task.gym_id, "type": GYM_ENV_TYPE, "env_kwargs": {}, **task.env_args()}


def write_dataset(path: Path, task: TaskSpec, episodes: list[Episode], expert: str, seed: int,
                  attempts: int) -> None:
    """Write the demos atomically (temporary file in the same directory, then rename)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        # Fixed file format version and no object timestamps: the same demos give the same bytes.
        with h5py.File(tmp, "w", libver=("v110", "v110")) as f:
            data = f.create_group("data")
            for i, episode in enumerate(episodes):
                group = data.create_group(f"demo_{i}")
                group.attrs["num_samples"] = episode.steps
                for name in (a for a in ARRAYS if a in episode.arrays):  # states: where the env has them
                    if name in SPLIT:
                        parts = group.create_group(name, track_order=True)
                        for part in task.obs_layout.parts:
                            parts.create_dataset(part.name, data=episode.arrays[name][:, part.slice],
                                                 track_times=False)
                    else:
                        group.create_dataset(name, data=episode.arrays[name], track_times=False)
            f.create_dataset("mask/train", data=np.array([f"demo_{i}" for i in range(len(episodes))], dtype="S"),
                             track_times=False)
            attrs = {"task": task.name, "task_version": task.version, "obs_layout": task.obs_layout.to_json(),
                     "act_layout": task.act_layout.to_json(), "expert": expert, "seed": seed,
                     "attempts": attempts, "kept": len(episodes), "total": sum(e.steps for e in episodes),
                     "layout_version": DATASET_LAYOUT_VERSION, "env_args": json.dumps(robomimic_env_args(task), sort_keys=True)}
            for key, value in attrs.items():
                data.attrs[key] = value
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it private; the dataset is an ordinary file
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    integrity.write_digest(path)


def make_dataset(task_name: str, num: int, seed: int, path: Path,
                 progress: Callable[[int], None] | None = None) -> tuple[int, int]:
    """Collect `num` demos and write them to `path`; returns (kept, attempts)."""
    task = get_task(task_name)
    episodes, attempts = collect_demos(task_name, num, seed, progress)
    write_dataset(path, task, episodes, task.make_expert().name, seed, attempts)
    return len(episodes), attempts


def dataset_path(task: str, seed: int, results_dir: str | Path = "results") -> Path:
    """The cached dataset of (task, task version, seed) under results_dir/datasets/."""
    spec = get_task(task)
    return Path(results_dir) / "datasets" / f"{spec.name}-v{spec.version}-seed{seed}.hdf5"


def ensure_dataset(task: str, seed: int, results_dir: str | Path = "results",
                   progress: Callable[[int], None] | None = None, num_demos: int | None = None) -> Path:
    """The cached dataset of (task, seed) with at least `num_demos` demos (default: the task's default size).

    Collected the first time it is asked for, again when a larger size is asked for (collection is
    sequential, so the first N demos of any size are the same bits: nested subsets survive a regrowth),
    and again whenever the cached file no longer matches its digest (one line on stderr says why).
    """
    path = dataset_path(task, seed, results_dir)
    needed = int(num_demos) if num_demos is not None else get_task(task).default_num_demos
    problem = integrity.problem(path)
    if not problem and cached_num_demos(path) < needed:
        problem = "too few demos"
    if problem:
        if problem not in ("missing", "too few demos"):
            print(f"cached dataset {path}: {problem}; collecting it again", file=sys.stderr, flush=True)
        integrity.remove(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        make_dataset(task, needed, seed, path, progress)
    return path


def cached_num_demos(path: str | Path) -> int:
    """How many demos a dataset file holds (0 if it cannot be read)."""
    try:
        with h5py.File(path, "r") as f:
            return int(f["data"].attrs["kept"])
    except (OSError, KeyError):
        return 0


CONTENT_DIGEST_VERSION = 1  # bump if what content_digest hashes changes (not when the file layout does)


def content_digest(path: str | Path, num_demos: int | None = None) -> str:
    """SHA-256 of what the first `num_demos` demos contain: each array's name, dtype, shape and bytes, in
    demo order, plus the layouts. Independent of the file's layout and bytes (HDF5 version, attributes,
    how many more demos the file holds), so it names the data a cell trained on."""
    h = hashlib.sha256(f"ccil-bench demos v{CONTENT_DIGEST_VERSION}".encode())
    with h5py.File(path, "r") as f:
        data = f["data"]
        n = int(data.attrs["kept"]) if num_demos is None else int(num_demos)
        h.update(str(data.attrs["obs_layout"]).encode() + str(data.attrs["act_layout"]).encode())
        keys = [p.name for p in Layout.from_json(data.attrs["obs_layout"]).parts]
        for i in range(n):
            group = data[f"demo_{i}"]
            for name in (a for a in ARRAYS if a in group):
                # obs/next_obs as the flat vector whether stored flat (layout 1) or by part (layout 2)
                array = np.ascontiguousarray(read_obs(group, name, keys, path) if name in SPLIT else group[name][()])
                h.update(f"{i}/{name}/{array.dtype.str}/{array.shape}".encode())
                h.update(array.tobytes())
    return h.hexdigest()


def load_demos(path: str | Path, num_demos: int | None = None) -> Demos:
    """The first `num_demos` demos of a dataset file (all when None), as flat transition arrays.

    InputError (one line naming the file) if it is missing, is not a readable dataset, or no longer matches
    the digest written beside it."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"dataset {path}: no such file")
    digest = integrity.file_sha256(path)
    if integrity.recorded_sha256(path) is not None and (problem := integrity.problem(path, digest)):
        raise InputError(f"dataset {path}: {problem}")
    try:
        return _read_demos(path, num_demos, digest)
    except (OSError, KeyError, ValueError, TypeError) as exc:
        if isinstance(exc, InputError):
            raise
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"dataset {path}: not a readable ccil-bench dataset ({reason})") from None


def _read_demos(path: Path, num_demos: int | None, digest: str) -> Demos:
    with h5py.File(path, "r") as f:
        if "data" not in f or "kept" not in f["data"].attrs:
            raise InputError(f"dataset {path}: not a ccil-bench dataset (no data group with attributes)")
        data = f["data"]
        available = int(data.attrs["kept"])
        n = available if num_demos is None else int(num_demos)
        if not 1 <= n <= available:
            raise InputError(f"dataset {path}: num_demos {n} must be in 1..{available} (demos in the file)")
        obs_layout = Layout.from_json(data.attrs["obs_layout"])
        keys = [p.name for p in obs_layout.parts]
        groups = [data[f"demo_{i}"] for i in range(n)]
        obs = np.concatenate([read_obs(g, "obs", keys, path) for g in groups]).astype(np.float32)
        next_obs = np.concatenate([read_obs(g, "next_obs", keys, path) for g in groups]).astype(np.float32)
        actions = np.concatenate([g["actions"][()] for g in groups]).astype(np.float32)
        lengths = [len(g["actions"]) for g in groups]
        return Demos(
            obs=obs, next_obs=next_obs, actions=actions,
            demo_index=np.repeat(np.arange(n, dtype=np.int64), lengths),
            time_index=np.concatenate([np.arange(k, dtype=np.int64) for k in lengths]),
            obs_layout=obs_layout, act_layout=Layout.from_json(data.attrs["act_layout"]),
            num_demos=n, task=str(data.attrs["task"]), task_version=int(data.attrs["task_version"]),
            sha256=digest, source="expert")
