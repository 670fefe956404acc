"""Watching training as it runs (through `baselines.training.observe`): loss curves for the record,
progress bars with an ETA for people."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, TextIO

from benchmark import names

CURVE_POINTS = 100  # points per training loop: a curve's shape without thousands of metric rows per run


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
