"""Data sources: where a study's demos come from. One module per source plus one line in a package's
pyproject.toml: the entry-point group `ccil_bench.data_sources` (`SOURCES`, tasks.plugins), name -> its
`FileSource`; the harness declares its own three there as a plugin package does.

- `expert`: the project's scripted expert, collected once per (task, task version, data_seed) and cached
  (`tasks.datasets`); the default.
- `ccil_pickle`: CCIL's reference format, a pickled list of dicts with `observations` and `actions`
  (read by a restricted unpickler that builds only plain data; `tasks.sources.ccil_pickle`).
- `minari`: a Minari dataset in its local on-disk format (a dataset directory or id; `tasks.sources.minari`).
- `robomimic`: a robomimic HDF5 file (`data/demo_<i>/{obs/<key>, actions}`; `tasks.sources.robomimic`),
  the project's own files included.

A fixed file is named by `DataRef(source, path)`; `resolve(source, path, task)` checks it before any work
(it exists, it parses, its dimensions match the task's env, every value is finite) and returns the ref with its content digest,
which goes into every run's record and into the cell id. `load(ref, task, num_demos)` gives the `Demos`.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tasks.demos import Demos
from tasks.errors import InputError
from tasks.family import TaskSpec
from tasks.plugins import Registry, is_instance

EXPERT = "expert"


@dataclass(frozen=True)
class Trajectories:
    """What a file source reads: per-trajectory arrays, before they are cut to a task's layouts."""

    observations: list  # [T_k, obs_dim] per trajectory
    actions: list  # [T_k, act_dim]
    next_observations: list | None  # [T_k, obs_dim], or None: built per trajectory (tasks.demos)


def _one_file(path: Path) -> list[Path]:
    return [path]


@dataclass(frozen=True)
class FileSource:
    """A source of fixed files: `read(path, task) -> Trajectories` (raises InputError naming the file),
    `locate(name) -> Path` (a name -> the file or directory `read` takes), `files(located) -> [Path]` (what
    is digested and shipped to a worker, main file first; `locate(str(main file))` finds it again)."""

    name: str
    read: Callable[[Path, TaskSpec], Trajectories]
    locate: Callable[[str], Path] = Path
    files: Callable[[Path], list[Path]] = _one_file
    doc: str = ""


@dataclass(frozen=True)
class DataRef:
    """A study's data: the source's name, the path as given ("" for the expert) and the content digest."""

    source: str = EXPERT
    path: str = ""
    sha256: str = ""
    num_demos: int = 0  # trajectories in the file (0 for the expert: the task's default_num_demos)

    @property
    def is_expert(self) -> bool:
        return self.source == EXPERT

    def identity(self) -> dict[str, str]:
        """What a cell id hashes (content, not the path: a moved file resumes, a swapped one does not)."""
        return {"source": self.source, "sha256": self.sha256}


SOURCES: Registry[FileSource] = Registry("data_sources", "data source", check=is_instance(FileSource))


def source_names() -> list[str]:
    return [EXPERT, *SOURCES]


def file_source(name: str) -> FileSource:
    if name not in SOURCES:
        raise InputError(f"unknown data source {name!r}; known sources: {', '.join(source_names())}")
    return SOURCES[name]


def digest(files: Path | list[Path]) -> str:
    """SHA-256 of one file's bytes, or of several files' names and bytes (in the order given)."""
    files = [files] if isinstance(files, Path) else files
    h = hashlib.sha256()
    for f in files:
        if len(files) > 1:
            h.update(f.name.encode() + b"\0")
        with f.open("rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
    return h.hexdigest()


def source_files(ref: DataRef) -> list[Path]:
    """The files of a fixed data source (main file first), as the driver has them."""
    src = file_source(ref.source)
    return src.files(src.locate(ref.path))


def resolve(source: str, path: str, task: TaskSpec) -> DataRef:
    """Check a fixed file for `task` before any work and return its ref (with digest and size)."""
    if source == EXPERT:
        if path:
            raise InputError(f"data path {path}: the expert source takes no path; give a file source "
                             f"({', '.join(SOURCES)})")
        return DataRef()
    if not path:
        raise InputError(f"data source {source}: no path given (a file, or a dataset for minari)")
    src = file_source(source)
    located = src.locate(path)
    trajectories = src.read(located, task)
    check_dims(trajectories, located, task)
    return DataRef(source, path, digest(src.files(located)), len(trajectories.actions))


def check_dims(traj: Trajectories, path: Path, task: TaskSpec) -> None:
    """InputError unless every trajectory's arrays are 2-D, match the task's env and hold only finite
    numbers (a NaN or inf would train a policy of NaNs, or fail every cell of a study in its worker)."""
    want_obs, want_act = task.obs_layout.dim, task.act_layout.dim
    if not traj.actions:
        raise InputError(f"dataset {path}: holds no trajectories")
    for k, (o, a) in enumerate(zip(traj.observations, traj.actions, strict=True)):
        for what, array, want in (("observations", o, want_obs), ("actions", a, want_act)):
            if array.ndim != 2 or array.shape[1] != want:
                raise InputError(f"dataset {path}: trajectory {k}: {what} have shape {array.shape}; task "
                                 f"{task.name} expects [T, {want}]")
        nxt = traj.next_observations[k] if traj.next_observations is not None else None
        if nxt is not None and nxt.shape != o.shape:
            raise InputError(f"dataset {path}: trajectory {k}: next observations have shape {nxt.shape}, "
                             f"observations {o.shape}")
        for what, array in (("observations", o), ("actions", a), ("next observations", nxt)):
            _check_finite(array, path, k, what)
        short = len(a) < (2 if traj.next_observations is None else 1)
        if len(o) != len(a) or short:
            raise InputError(f"dataset {path}: trajectory {k}: {len(o)} observations and {len(a)} actions; "
                             f"expected as many of each (at least {2 if traj.next_observations is None else 1})")


def _check_finite(array: np.ndarray | None, path: Path, k: int, what: str) -> None:
    if array is None or array.dtype.kind not in "fc":  # integers and booleans are always finite
        return
    bad = ~np.isfinite(array)
    if bad.any():
        step, column = (int(i) for i in np.argwhere(bad)[0])
        raise InputError(f"dataset {path}: trajectory {k}: {what} hold {int(bad.sum())} non-finite value(s) "
                         f"(NaN or inf), the first at step {step}, column {column} ({array[step, column]}); "
                         "allowed: finite numbers")


def load(ref: DataRef, task: TaskSpec, num_demos: int | None = None, expert_path: Path | None = None,
         local_path: Path | None = None) -> Demos:
    """The first `num_demos` trajectories (all when None) of the data, cut to the task's layouts.
    For the expert, `expert_path` is the cached dataset file (`tasks.datasets.ensure_dataset`); for a file,
    `local_path` is its main file where a worker received it (default: `ref.path`)."""
    if ref.is_expert:
        from tasks.datasets import load_demos

        if expert_path is None:
            raise ValueError("the expert source needs the path of the cached dataset")
        return load_demos(expert_path, num_demos)
    from tasks.demos import from_trajectories

    src = file_source(ref.source)
    located = src.locate(str(local_path) if local_path is not None else ref.path)
    traj = src.read(located, task)
    check_dims(traj, located, task)
    available = len(traj.actions)
    n = available if num_demos is None else int(num_demos)
    if not 1 <= n <= available:
        raise InputError(f"dataset {located}: num_demos {n} must be in 1..{available} (trajectories in it)")
    sha = digest(src.files(located))
    if ref.sha256 and sha != ref.sha256:
        raise InputError(f"dataset {located}: its content changed since the study was planned "
                         f"(sha256 {sha[:12]}, planned {ref.sha256[:12]}); rerun to plan it anew")
    nxt = traj.next_observations[:n] if traj.next_observations is not None else None
    return from_trajectories(traj.observations[:n], traj.actions[:n], nxt, task.obs_layout, task.act_layout,
                             task=task.name, task_version=task.version, sha256=sha, source=ref.source)
