"""A real small filesystem for disk-full tests: a tmpfs mounted for the test (root only; skipped with the
reason elsewhere), and a way to fill it to the last byte."""

from __future__ import annotations

import errno
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest


@contextmanager
def small_disk(path: Path, megabytes: int = 32) -> Iterator[Path]:
    """`path` as a fresh tmpfs of `megabytes`, unmounted afterwards."""
    path.mkdir(parents=True, exist_ok=True)
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={megabytes}m", "tmpfs", str(path)],
                             capture_output=True, text=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (needs root / CAP_SYS_ADMIN): {mounted.stderr.strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], capture_output=True)


def fill(disk: Path, name: str = "filler") -> Path:
    """Write a file on `disk` until the filesystem is full; returns it (delete it to free the space)."""
    filler = disk / name
    chunk = b"\xff" * (1 << 16)
    with filler.open("wb", buffering=0) as f:
        try:
            while True:
                f.write(chunk)
        except OSError as exc:
            assert exc.errno == errno.ENOSPC, exc
    with filler.open("ab", buffering=0) as f:  # the last partial chunk's bytes
        try:
            while True:
                f.write(b"\xff" * 512)
        except OSError:
            pass
    return filler
