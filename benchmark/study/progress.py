"""Watching training as it runs (through `baselines.training.observe`): loss curves for the record,
progress bars with an ETA for people."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, TextIO

from benchmark import names

CURVE_POINTS = 100  # points per training loop: a curve's shape without thousands of metric rows per run

# The "flattened" rule (stated before any run was judged by it): see `curve_metrics`.
FLAT_TAIL = 0.2  # the last 20% of training
FLAT_THRESHOLD = 0.02  # improved by less than 2% of its loss there


class LossCurves:
    """Records every training loop's loss at about `points` evenly spaced steps (and the last one):
    `curves[metric name] = [(step, mean minibatch loss of the steps since the previous point), ...]`,
    logged as MLflow step metrics by the driver. The mean, not one minibatch's loss, so that a curve is
    smooth enough to say where training has flattened."""

    def __init__(self, points: int = CURVE_POINTS):
        self.points = points
        self.curves: dict[str, list[tuple[int, float]]] = {}
        self._sum, self._count = 0.0, 0

    def __call__(self, what: str, step: int, steps: int, loss: float) -> None:
        if step == 1:
            self._sum, self._count = 0.0, 0
        self._sum += loss
        self._count += 1
        if step % max(1, steps // self.points) == 0 or step == steps:
            self.curves.setdefault(names.loss_metric(what), []).append((step, self._sum / self._count))
            self._sum, self._count = 0.0, 0

    def held_out(self, what: str, step: int, loss: float) -> None:
        """A loop's loss on its held-out demos (`baselines.training.train`'s `held_out`)."""
        self.curves.setdefault(names.heldout_metric(what), []).append((step, loss))

    def write_csv(self, path: Path) -> None:
        """The curves as `metric,step,loss` rows (what `train --curve` writes)."""
        rows = [f"{metric},{step},{loss:.6g}" for metric, curve in self.curves.items() for step, loss in curve]
        path.write_text("\n".join(["metric,step,loss", *rows]) + "\n")


class ProgressBars:
    """One tqdm bar per training loop (steps, rate, ETA, the loss), on stderr."""

    def __init__(self, file: TextIO | None = None):
        self.file = file or sys.stderr
        self._bar: Any = None

    def __call__(self, what: str, step: int, steps: int, loss: float) -> None:
        from tqdm import tqdm

        if step == 1 or self._bar is None:
            self.close()
            self._bar = tqdm(total=steps, desc=f"training {what}", unit="step", file=self.file,
                             dynamic_ncols=True, mininterval=0.5)
        self._bar.update(1)
        if step % max(1, steps // 100) == 0:
            self._bar.set_postfix(loss=f"{loss:.4g}", refresh=False)
        if step == steps:
            self.close()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def curve_metrics(curves: dict[str, list[tuple[int, float]]]) -> dict[str, float]:
    """What a cell records about its last training loop (the policy's: every method trains it last):
    its final training loss (the curve's last point), its final held-out loss where demos were held out,
    and whether training had flattened.

    The rule: take the held-out curve if there is one, else the training curve; let a be its mean over the
    points in (0.7 S, 0.8 S] and b its mean over (0.9 S, S], S the last step; the relative improvement over
    the last 20% of training is (a - b) / a, and training had flattened if it is below 2% (FLAT_THRESHOLD).
    Means of 10% windows rather than two points, so that one noisy point decides nothing. A curve too short
    for both windows (under 10 points) records no judgement."""
    loops = [key for key in curves if key.startswith(names.M_TRAIN_LOSS_PREFIX)]
    if not loops:
        return {}
    train = curves[loops[-1]]
    held = curves.get(names.M_HELDOUT_LOSS_PREFIX + loops[-1][len(names.M_TRAIN_LOSS_PREFIX):])
    out = {names.M_FINAL_TRAIN_LOSS: float(train[-1][1])}
    if held:
        out[names.M_FINAL_HELDOUT_LOSS] = float(held[-1][1])
    improvement = tail_improvement(held or train)
    if improvement is not None:
        out[names.M_LOSS_TAIL_IMPROVEMENT] = improvement
        out[names.M_LOSS_FLATTENED] = float(improvement < FLAT_THRESHOLD)
    return out


def tail_improvement(curve: list[tuple[int, float]]) -> float | None:
    """(a - b) / a of `curve_metrics`' rule, or None if a window holds no point or a is not positive."""
    last = curve[-1][0]
    before = [loss for step, loss in curve if (0.9 - FLAT_TAIL) * last < step <= (1 - FLAT_TAIL) * last]
    end = [loss for step, loss in curve if 0.9 * last < step <= last]
    if len(curve) < 10 or not before or not end:
        return None
    a, b = sum(before) / len(before), sum(end) / len(end)
    return (a - b) / a if a > 0 else None
