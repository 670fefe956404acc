"""Loss curves as the record and `train --curve` keep them: interval means at evenly spaced steps."""

from __future__ import annotations

from benchmark import names
from benchmark.study.progress import LossCurves


def test_a_curve_point_is_the_mean_loss_since_the_previous_point(tmp_path) -> None:
    curves = LossCurves(points=4)
    for _ in range(2):  # a second loop of the same name restarts its running mean
        for step in range(1, 11):
            curves("bc_policy", step, 10, float(step))
    curve = curves.curves[names.loss_metric("bc_policy")]
    assert curve[:5] == [(2, 1.5), (4, 3.5), (6, 5.5), (8, 7.5), (10, 9.5)]
    assert curve[5:] == curve[:5]
    path = tmp_path / "curve.csv"
    curves.write_csv(path)
    lines = path.read_text().splitlines()
    assert lines[0] == "metric,step,loss" and lines[1] == f"{names.loss_metric('bc_policy')},2,1.5"
    assert len(lines) == 11
