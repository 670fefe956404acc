"""Digests beside written artifacts: a cached file is used only if it still holds the bytes it was made with.

Every artifact `x` the project caches (datasets, dynamics models) gets a sidecar `x.sha256` in
sha256sum's format (so `sha256sum -c x.sha256` checks it by hand), written atomically after the artifact:
a crash between the two leaves an artifact without a digest, which counts as unverified, never as good.

    write_atomic(path, data)   # temporary file in the same folder, fsync, rename
    write_digest(path)         # after the artifact is complete
    problem(path)              # "" if the file matches its digest, else one phrase saying why not
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

SUFFIX = ".sha256"
_CHUNK = 1 << 20


def digest_path(path: str | Path) -> Path:
    path = Path(path)
    return path.with_name(path.name + SUFFIX)


def file_sha256(path: str | Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(_CHUNK):
            digest.update(chunk)
    return digest.hexdigest()


def write_atomic(path: str | Path, data: bytes) -> Path:
    """`data` under `path`, never half written: a temporary file in the same folder, then a rename."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it private; artifacts are ordinary files
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def write_digest(path: str | Path, sha256: str | None = None) -> str:
    """Write `path`'s SHA-256 beside it (computed unless given); returns the digest."""
    path = Path(path)
    sha256 = sha256 or file_sha256(path)
    write_atomic(digest_path(path), f"{sha256}  {path.name}\n".encode())
    return sha256


def recorded_sha256(path: str | Path) -> str | None:
    """The digest written beside `path`, or None if there is none (or it is not one)."""
    try:
        text = digest_path(path).read_text(encoding="ascii")
    except (OSError, UnicodeDecodeError):
        return None
    value = text.split(" ", 1)[0].strip().lower()
    return value if len(value) == 64 and all(c in "0123456789abcdef" for c in value) else None


def problem(path: str | Path, sha256: str | None = None) -> str:
    """Why `path` cannot be trusted ("" when it matches the digest written beside it). `sha256`: the
    file's digest if the caller has already computed it."""
    path = Path(path)
    if not path.is_file():
        return "missing"
    recorded = recorded_sha256(path)
    if recorded is None:
        return f"no digest beside it ({digest_path(path).name} missing or unreadable: written before digests, " \
               "or interrupted)"
    try:
        actual = sha256 or file_sha256(path)
    except OSError as exc:
        return f"unreadable ({exc.strerror or exc})"
    if actual != recorded:
        return f"SHA-256 {actual[:12]}... differs from the {recorded[:12]}... recorded when it was written " \
               "(damaged or changed)"
    return ""


def remove(path: str | Path) -> None:
    """Delete an artifact and its digest (either half left by a crash reads as missing or unverified)."""
    Path(path).unlink(missing_ok=True)
    digest_path(path).unlink(missing_ok=True)
