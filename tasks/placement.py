"""Fixed initial conditions shared by the task families whose placements are (x, y, heading) on a table."""

from __future__ import annotations

import numpy as np


def grid_initial_conditions(xs: tuple[float, ...], ys: tuple[float, ...], yaw_span: float) -> np.ndarray:
    """16 placements (x, y, heading) on a 4 x 4 grid, headings spread over [-yaw_span, yaw_span] in a
    fixed shuffled order so that heading is not tied to the grid position."""
    order = (0, 11, 6, 13, 4, 9, 2, 15, 8, 3, 14, 5, 12, 7, 10, 1)
    cells = [(x, y) for y in ys for x in xs]
    yaws = np.linspace(-yaw_span, yaw_span, len(cells))
    return np.array([(x, y, yaws[order[k]]) for k, (x, y) in enumerate(cells)])
