"""Seeds derived from named integers: every trial and demo attempt has its own reproducible seed."""

from __future__ import annotations

import zlib

import numpy as np


def derive_seed(*keys: int | str) -> int:
    """A 63-bit seed from a tuple of ints and strings (strings hashed with crc32, stable across runs)."""
    ints = [zlib.crc32(k.encode()) if isinstance(k, str) else int(k) for k in keys]
    state = np.random.SeedSequence(ints).generate_state(2, dtype=np.uint32)
    return int((int(state[0]) << 31) ^ int(state[1]))


def trial_seed(task: str, ic: int, trial: int, eval_seed: int) -> int:
    """The seed of one evaluation trial: (task, initial condition, trial, evaluation seed)."""
    return derive_seed("trial", task, ic, trial, eval_seed)
