"""A full disk: telling it apart from other failures, and keeping enough room to close the record.

A full disk is the machine's state, neither bad input nor a bug: the command line says so in one line
(exit 1). The runner holds a small reserve file beside the embedded store while it runs and frees it when
a write fails, so that it can still close its runs (the record is never left with a run RUNNING).
"""

from __future__ import annotations

import errno
import os
import shutil
from pathlib import Path

# How a full disk shows in messages: the OS, SQLite (through SQLAlchemy and MLflow), HDF5, torch.
MARKERS = ("No space left on device", "database or disk is full", "Disk quota exceeded", "errno = 28")
RESERVE_BYTES = 1 << 20


class DiskFull(OSError):
    """A write failed because the disk is full; the message says what and where."""

    def __init__(self, message: str):
        super().__init__(errno.ENOSPC, message)

    def __str__(self) -> str:
        return str(self.strerror)


def is_disk_full(error: BaseException | str | None) -> bool:
    """True if the exception (or any it was raised from), or an error message, says the disk is full."""
    seen: set[int] = set()
    while isinstance(error, BaseException) and id(error) not in seen:
        seen.add(id(error))
        if isinstance(error, OSError) and error.errno in (errno.ENOSPC, errno.EDQUOT):
            return True
        if any(marker in str(error) for marker in MARKERS):
            return True
        error = error.__cause__ or error.__context__
    return isinstance(error, str) and any(marker in error for marker in MARKERS)


def disk_full_line(error: BaseException) -> str:
    """The line that says the disk is full, from the exception or any it was raised from (SQLAlchemy
    puts its autoflush hint first, the database's own words after it); else the error's first line."""
    seen: set[int] = set()
    current: BaseException | None = error
    while current is not None and id(current) not in seen:
        seen.add(id(current))
        for line in str(current).splitlines():
            if any(marker in line for marker in MARKERS):
                return line.strip()[:300]
        current = current.__cause__ or current.__context__
    text = str(error).strip()
    return text.splitlines()[0][:300] if text else type(error).__name__


def free_space(path: Path) -> str:
    """'12.3 MB free of 16.0 MB' for the filesystem holding `path` (or its nearest existing parent)."""
    path = Path(path).resolve()
    while not path.exists() and path != path.parent:
        path = path.parent
    usage = shutil.disk_usage(path)
    return f"{usage.free / 1e6:.1f} MB free of {usage.total / 1e6:.1f} MB"


class Reserve:
    """A file of RESERVE_BYTES held while writing, deleted (`release`) to make room for closing writes."""

    def __init__(self, directory: Path | None):
        self.path = None if directory is None else Path(directory) / ".ccil-bench-reserve"

    def __enter__(self) -> Reserve:
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            try:
                with self.path.open("wb") as f:
                    f.write(b"\0" * RESERVE_BYTES)
                    f.flush()
                    os.fsync(f.fileno())
            except OSError as exc:
                self.release()
                if is_disk_full(exc):
                    raise DiskFull(f"disk full before the run started ({self.path.parent}: "
                                   f"{free_space(self.path.parent)}); nothing was written") from None
                raise
        return self

    def release(self) -> None:
        if self.path is not None:
            self.path.unlink(missing_ok=True)

    def __exit__(self, *exc: object) -> None:
        self.release()
