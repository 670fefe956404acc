"""What CCIL's label distances and bounds are made of, per observation dimension.

A label's distance is ||z(s_G) - z(s*)|| in the dynamics model's standardised state coordinates
z = (s - mean) / std, and its bound is ||J_f|| times that distance: one number per label for both, so a
dimension's share of the squared distance (summed over all labels) is also its share of what the bounds
measure. A dimension whose data spread is tiny turns a physically small step into a large standardised one:
`dominant_tiny_spread` names the dimensions that do this (see its docstring for the rule).
Only the state part is measured (BackTrack's labels keep the expert's action: all of the distance is there).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from baselines.dynamics import DynamicsModel
from baselines.labels import Labels

# The rule for a dimension that dominates by a tiny spread (fixed before any task was measured):
DOMINANT_SHARE = 0.25  # it holds at least a quarter of the squared label distance...
TINY_SPREAD = 0.1  # ...and its data std is below a tenth of the median std of the dims of its kind


@dataclass(frozen=True)
class DimensionGeometry:
    name: str  # layout part and index, e.g. "gear_quat[0]"
    kind: str  # the layout part's kind
    std: float  # the data std the dynamics model standardises this dim by (physical units)
    share: float  # of the squared label distance summed over labels, in [0, 1]
    median_step: float  # median |z(s_G) - z(s*)| in this dim (standardised units)
    median_step_raw: float  # the same step in physical units
    flagged: bool  # dominates through a tiny spread (`dominant_tiny_spread`)


def label_geometry(model: DynamicsModel, labels: Labels) -> list[DimensionGeometry]:
    """Per observation dimension of `model.obs_layout`: its std, share and median step (module docstring)."""
    states = np.asarray(labels.states, dtype=np.float64)
    sources = np.asarray(labels.source_states, dtype=np.float64)
    scale = model.state_norm.scale.double().numpy()
    raw = states - sources
    step = raw / scale
    squared = (step ** 2).sum(0)
    share = squared / max(float(squared.sum()), 1e-300)
    names, kinds = [], []
    for part in model.obs_layout.parts:
        for i in range(part.size):
            names.append(f"{part.name}[{i}]" if part.size > 1 else part.name)
            kinds.append(part.kind)
    flagged = dominant_tiny_spread(share, scale, kinds)
    return [DimensionGeometry(names[d], kinds[d], float(scale[d]), float(share[d]),
                              float(np.median(np.abs(step[:, d]))), float(np.median(np.abs(raw[:, d]))),
                              bool(flagged[d])) for d in range(len(scale))]


def dominant_tiny_spread(share: np.ndarray, std: np.ndarray, kinds: list[str]) -> np.ndarray:
    """The dims that dominate the label distance through a tiny spread: share >= DOMINANT_SHARE and a std
    below TINY_SPREAD x the median std of the dims of the same kind (the same physical unit)."""
    kinds_a = np.asarray(kinds)
    flagged = np.zeros(len(share), dtype=bool)
    for kind in set(kinds):
        of_kind = kinds_a == kind
        reference = float(np.median(std[of_kind]))
        flagged |= of_kind & (share >= DOMINANT_SHARE) & (std < TINY_SPREAD * reference)
    return flagged
