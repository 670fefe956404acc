"""Input checks the commands share (each raises InputError naming the option and the value)."""

from __future__ import annotations

import os
from pathlib import Path

from tasks.errors import InputError


def check_seed(seed: int, option: str = "--seed") -> int:
    if seed < 0:
        raise InputError(f"{option} {seed}: a seed must be a non-negative integer")
    return seed


def check_output(path: Path, option: str, overwrite: bool, create_parent: bool = False) -> Path:
    """An output file we may write: not an existing file unless `overwrite`, in a writable directory."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{option} {path}: is a directory, expected a file path")
    if path.exists() and not overwrite:
        raise InputError(f"{option} {path}: file exists; pass --overwrite to replace it")
    parent = path.parent
    if create_parent and not parent.exists():
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"{option} {path}: cannot create directory {parent} ({exc.strerror})") from exc
    if not parent.is_dir():
        raise InputError(f"{option} {path}: directory {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(f"{option} {path}: directory {parent} is not writable")
    return path
