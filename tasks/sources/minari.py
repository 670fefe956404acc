"""Minari datasets in the `minari` package's local on-disk format, read with h5py (the `minari` package
itself needs numpy >= 2, which this project's pins exclude).

A dataset is a directory `<root>/<namespace>/<name>-v<version>/data/` holding `metadata.json` (with
`data_format` "hdf5", `total_episodes`, ...) and `main_data.hdf5`, whose groups `episode_<i>` hold
`observations` [T + 1, obs_dim], `actions` [T, act_dim], `rewards`, `terminations`, `truncations` [T].
The path is that dataset directory (or its `data/` folder), or a dataset id such as
`mujoco/hopper/expert-v0`, looked up under $MINARI_DATASETS_PATH (default `~/.minari/datasets`) as
`minari` does. Transitions: (observations[t], actions[t], observations[t + 1]) for t < T. Only flat Box
observations and actions (a dataset, not a group of keys) are read.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import h5py
import numpy as np

from tasks.errors import InputError
from tasks.family import TaskSpec
from tasks.sources import FileSource, Trajectories

MAIN_FILE = "main_data.hdf5"
METADATA_FILE = "metadata.json"


def datasets_root() -> Path:
    return Path(os.environ.get("MINARI_DATASETS_PATH") or Path.home() / ".minari" / "datasets")


def locate(name: str) -> Path:
    """The dataset's `data/` directory, from a directory path or a dataset id."""
    path = Path(name).expanduser()
    if path.name == MAIN_FILE and path.is_file():  # the main file alone (as a worker receives it)
        path = path.parent
    candidates = [path, path / "data"] if path.is_dir() else [datasets_root() / name / "data"]
    for candidate in candidates:
        if (candidate / METADATA_FILE).is_file() and (candidate / MAIN_FILE).is_file():
            return candidate
    where = path if path.is_dir() else datasets_root() / name
    raise InputError(f"minari dataset {name}: not found (looked for data/{METADATA_FILE} and data/{MAIN_FILE} "
                     f"in {where}; a dataset directory, or an id under $MINARI_DATASETS_PATH = {datasets_root()})")


def read(data_dir: Path, task: TaskSpec) -> Trajectories:
    try:
        metadata = json.loads((data_dir / METADATA_FILE).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(f"minari dataset {data_dir}: unreadable {METADATA_FILE} ({exc})") from None
    fmt = metadata.get("data_format", "hdf5")
    if fmt != "hdf5":
        raise InputError(f"minari dataset {data_dir}: data_format {fmt!r}; allowed: 'hdf5'")
    path = data_dir / MAIN_FILE
    observations, actions = [], []
    try:
        with h5py.File(path, "r") as f:
            episodes = sorted((k for k in f if k.startswith("episode_")), key=lambda k: int(k.split("_")[1]))
            for key in episodes:
                group = f[key]
                for name in ("observations", "actions"):
                    if not isinstance(group.get(name), h5py.Dataset):
                        raise InputError(f"minari dataset {path}: {key} has no `{name}` array (a dataset; "
                                         f"grouped Dict/Tuple spaces are not read); keys: {sorted(group)}")
                obs, act = np.asarray(group["observations"][()]), np.asarray(group["actions"][()])
                if len(obs) != len(act) + 1:
                    raise InputError(f"minari dataset {path}: {key} has {len(obs)} observations for "
                                     f"{len(act)} actions; expected one more observation than actions")
                observations.append(obs)
                actions.append(act)
    except OSError as exc:
        raise InputError(f"minari dataset {path}: not a readable HDF5 file ({exc})") from None
    if not episodes:
        raise InputError(f"minari dataset {path}: no episode_<i> groups")
    return Trajectories([o[:-1] for o in observations], actions, [o[1:] for o in observations])


def files(data_dir: Path) -> list[Path]:
    return [data_dir / MAIN_FILE, data_dir / METADATA_FILE]


SOURCE = FileSource("minari", read, locate, files, doc=__doc__.splitlines()[0])
