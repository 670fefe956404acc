"""Loading any saved policy file (every method here saves an MLPPolicy; no arbitrary unpickling)."""

from __future__ import annotations

from pathlib import Path

from baselines.mlp_policy import MLPPolicy


def load_policy(path: str | Path) -> MLPPolicy:
    """The policy in `path`; InputError if it is missing or not a ccil-bench policy file."""
    return MLPPolicy.load(path)
