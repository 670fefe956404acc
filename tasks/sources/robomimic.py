"""robomimic HDF5 files: `data/demo_<i>/{obs/<key>, next_obs/<key>, actions}` with `num_samples` on each
demo group and `env_args` (JSON with `env_name`, `type`, `env_kwargs`) on `data`; `mask/<filter>` lists
demo names. This project's own dataset files are such files (`tasks.datasets`).

Reading for a task: the observation keys are the parts of the file's `obs_layout` attribute (this
project's files) or else the part names of the task's `obs_layout` (e.g. robosuite's `robot0_eef_pos`),
concatenated in layout order; a flat `obs` array (this project's files before layout 2) is read as it is.
Demos are taken in numeric order of their index. Without `next_obs`, next observations are built per
demo (obs[1:], the last transition dropped). A file without the needed keys is refused, naming the
keys it lacks and those it has.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from tasks.errors import InputError
from tasks.family import TaskSpec
from tasks.layout import Layout
from tasks.sources import FileSource, Trajectories


def demo_names(data: h5py.Group, path: Path) -> list[str]:
    """`demo_<i>` groups of `data`, in numeric order of i."""
    names = [k for k in data if k.startswith("demo_") and k[5:].isdigit()]
    if not names:
        raise InputError(f"dataset {path}: no data/demo_<i> groups (not a robomimic file)")
    return sorted(names, key=lambda k: int(k[5:]))


def read_obs(group: h5py.Group, what: str, keys: list[str] | None, path: Path) -> np.ndarray:
    """`obs` or `next_obs` of one demo as a flat [T, dim] array: a group's `keys` concatenated in order,
    or a flat dataset (keys None: the file's own layout)."""
    node = group.get(what)
    if isinstance(node, h5py.Dataset):
        return node[()]
    if not isinstance(node, h5py.Group):
        raise InputError(f"dataset {path}: {group.name} has no `{what}`; keys: {sorted(group)}")
    if keys is None:
        raise InputError(f"dataset {path}: {group.name}/{what} is a group; say which keys make the observation")
    missing = [k for k in keys if k not in node]
    if missing:
        raise InputError(f"dataset {path}: {group.name}/{what} lacks the observation key(s) {missing}; it has "
                         f"{sorted(node)}")
    parts = [np.asarray(node[k][()]) for k in keys]
    return np.concatenate([p.reshape(len(p), -1) for p in parts], axis=1)


def file_layout(data: h5py.Group) -> Layout | None:
    text = data.attrs.get("obs_layout")
    return Layout.from_json(text) if text is not None else None


def read(path: Path, task: TaskSpec) -> Trajectories:
    if not path.is_file():
        raise InputError(f"dataset {path}: no such file (a robomimic HDF5 file)")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise InputError(f"dataset {path}: not a readable HDF5 file ({exc})") from None
    with f:
        data = f.get("data")
        if not isinstance(data, h5py.Group):
            raise InputError(f"dataset {path}: no `data` group (not a robomimic file); top-level keys: {sorted(f)}")
        layout = file_layout(data) or task.obs_layout
        keys = [p.name for p in layout.parts]
        observations, actions, next_observations = [], [], []
        names = demo_names(data, path)
        for name in names:
            group = data[name]
            if not isinstance(group.get("actions"), h5py.Dataset):
                raise InputError(f"dataset {path}: data/{name} has no `actions`; keys: {sorted(group)}")
            observations.append(read_obs(group, "obs", keys, path))
            actions.append(group["actions"][()])
            next_observations.append(read_obs(group, "next_obs", keys, path) if "next_obs" in group else None)
    have_next = all(n is not None for n in next_observations)
    return Trajectories(observations, actions, next_observations if have_next else None)


SOURCE = FileSource("robomimic", read, doc=__doc__.splitlines()[0])
