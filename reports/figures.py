"""The paper's figures (Results section), in its order, drawn from the record alone; each says why when it
is skipped.

Every figure is one landscape page (reports.layout): panels, then a caption that names the agents it
shows, what the bands are and which test made every star. Figure 1 and the per-IC grids are any study's
(reports.general_figures); figures 2-8 are CCIL's (reports.ccil_figures).
"""

from __future__ import annotations

from collections.abc import Callable

from matplotlib.figure import Figure

from .ccil_figures import (
    cluster_ablation,
    label_scatter,
    lipschitz_quantile_grid,
    local_lipschitz,
    quantile_ablation,
    trajectory_labels,
    tuning_aids,
)
from .general_figures import data_ablation, ic_grids
from .layout import FigureOut, Unsupported
from .record import Record

__all__ = ["FIGURES", "FigureOut", "draw_figures", "ic_grids"]

# The numbered figures, in the paper's order: (file stem, title, function).
FIGURES: tuple[tuple[str, str, Callable[[Record], Figure]], ...] = (
    ("fig1_data_ablation", "1. Data ablation", data_ablation),
    ("fig2_local_lipschitz", "2. Local Lipschitz coefficients against K", local_lipschitz),
    ("fig3_label_scatter", "3. Labels: local Lipschitz against label distance", label_scatter),
    ("fig4_trajectory_labels", "4. Labels along one expert trajectory", trajectory_labels),
    ("fig5_cluster_ablation", "5. Cluster ablation", cluster_ablation),
    ("fig6_quantile_ablation", "6. Quantile ablation", quantile_ablation),
    ("fig7_lipschitz_quantile_grid", "7. Lipschitz x quantile grid", lipschitz_quantile_grid),
    ("fig8_tuning_aids", "8. Tuning aids", tuning_aids),
)


def draw_figures(record: Record) -> list[FigureOut]:
    """Every numbered figure (drawn or skipped with its reason)."""
    out = []
    for name, title, draw in FIGURES:
        try:
            out.append(FigureOut(name, title, draw(record)))
        except Unsupported as exc:
            out.append(FigureOut(name, title, None, skipped=str(exc)))
    return out
