"""The shared work a study's cells need, and where it lies: a stage product (`StageWork`) cached under
`results/cache/<stage>/` (`stage_path`), a cell's artifacts until the parent has logged them (`artifact_dir`)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from benchmark.study.design import Cell


def stage_path(results_dir: Path, cell: Cell, stage: str) -> Path:
    """The cached product of one of the cell's stages: results/cache/<stage>/<task>/<stage id><suffix>."""
    from baselines.registry import get_method

    suffix = get_method(cell.method).stage(stage).suffix
    return Path(results_dir) / "cache" / stage / cell.task / f"{cell.stage_ids[stage]}{suffix}"


def artifact_dir(results_dir: Path, cell: Cell) -> Path:
    """Where a worker writes a cell's artifacts until the parent has logged them."""
    return Path(results_dir) / "tmp" / "cells" / cell.cell_id


@dataclass(frozen=True)
class StageWork:
    """One shared product: the stage, its id, and a cell that uses it (its task, demos, seeds, config)."""

    stage: str
    stage_id: str
    cell: Cell

    @property
    def label(self) -> str:
        return f"{self.stage} {self.cell.task} {self.cell.method} demos={self.cell.num_demos} seed={self.cell.seed}"
