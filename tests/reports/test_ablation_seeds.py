"""An ablation figure's points, and the BC they are drawn against, average over the same training seeds: in the
paper's design the headline config (GraspCube, 100 demos) has the data ablation's seeds, the sweeps' other
configs fewer, and a panel that mixed them would show a dip or a peak made of seeds, not of the ablated knob."""

from __future__ import annotations

import numpy as np
from matplotlib.patches import Rectangle

from baselines import ccil
from benchmark import names
from reports.ccil_figures import cluster_ablation, quantile_ablation
from reports.estimates import estimate, paired_bc


def _panel(figure, title: str):
    return next(ax for ax in figure.axes if ax.get_title().startswith(title))


def _graspcube_100(record):
    a = record.agents
    return a[(a[names.P_TASK] == "GraspCube") & (a[names.P_NUM_DEMOS] == 100)]


def test_the_quantile_panel_and_its_bc_use_the_seeds_every_quantile_has(paper_like_record) -> None:
    record = paper_like_record
    at_100 = _graspcube_100(record)
    sweep = at_100[(at_100[names.P_METHOD] == "ccil") & (at_100[ccil.P_LABEL_SELECTION] == "quantile")
                   & (at_100[ccil.P_LIPSCHITZ] == 2.0)]
    seeds = sweep.groupby(ccil.P_QUANTILE)[names.P_SEED].agg(set)
    assert seeds[0.8] == {0, 1} and all(s == {0} for q, s in seeds.items() if q != 0.8)  # the design's mix
    seed0 = sweep[sweep[names.P_SEED] == 0].sort_values(ccil.P_QUANTILE)
    bc = estimate(record, [paired_bc(record, seed0[names.T_CELL_ID].iloc[0])])
    assert bc.n_seeds == 1

    ax = _panel(quantile_ablation(record), "GraspCube")
    lines = {line.get_label(): line for line in ax.get_lines()}
    expected = [estimate(record, [c]) for c in seed0[names.T_CELL_ID]]
    np.testing.assert_allclose(lines["CCIL"].get_data()[1], [e.rate for e in expected])
    band = ax.collections[0].get_paths()[0].vertices[:, 1]  # the CCIL band: Wilson intervals of one seed each
    np.testing.assert_allclose([band.min(), band.max()], [min(e.low for e in expected), max(e.high for e in expected)])
    np.testing.assert_allclose(lines["BC with the same data"].get_ydata(), bc.rate)
    span = next(p for p in ax.patches if isinstance(p, Rectangle))  # BC's band: seed 0's interval, not 0 and 1's
    np.testing.assert_allclose([span.get_y(), span.get_y() + span.get_height()], [bc.low, bc.high])


def test_the_cluster_panel_draws_bc_at_the_seeds_of_its_bars(paper_like_record) -> None:
    record = paper_like_record
    at_100 = _graspcube_100(record)
    clusters = at_100[at_100[ccil.P_LABEL_SELECTION].isin(["low", "high", "all"])]
    assert set(clusters[names.P_SEED]) == {0} and set(at_100.loc[at_100[names.P_METHOD] == "bc", names.P_SEED]) == {0, 1}
    bc = estimate(record, [paired_bc(record, clusters[names.T_CELL_ID].iloc[0])])
    ax = _panel(cluster_ablation(record), "GraspCube")
    assert ax.patches[0].get_height() == bc.rate  # the first bar is BC
    caps = [line for line in ax.get_lines() if len(line.get_xdata()) and line.get_xdata()[0] == 0]
    ys = sorted(float(y) for line in caps for y in line.get_ydata())
    np.testing.assert_allclose([ys[0], ys[-1]], [bc.low, bc.high])  # its interval: seed 0's Wilson interval
