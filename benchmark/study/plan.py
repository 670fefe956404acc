"""A study's comparisons before or while it runs (`plan STUDY`, `run --dry-run`): what each one's seeds can
detect at the spread the record shows so far (the power itself: benchmark.stats.power)."""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from benchmark import names
from benchmark.stats.power import (
    ALPHA,
    DEFAULT_BASE_RATE,
    DEFAULT_SEED_SD,
    MAX_SEEDS,
    POWER,
    REPLICATIONS,
    Design,
    detectable_effect,
    format_effect,
    return_detectable_difference,
    return_seed_sd,
    return_seeds_needed,
    seed_sd_estimate,
    seeds_needed,
)

if TYPE_CHECKING:
    from benchmark.study.design import Study


@dataclass(frozen=True)
class PlannedComparison:
    """A non-BC config against BC at one task and data size, over the study's paired seeds."""

    task: str
    num_demos: int
    label: str  # method and the hyperparameters that vary among its cells
    seeds: int
    base_rate: float  # BC's mean rate in the record, else DEFAULT_BASE_RATE
    base_measured: bool


def _seed_groups(study: Study, score_kind: str) -> dict[tuple, list[Any]]:
    """The study's agent cells scored by `score_kind`, one group per config (task, size, method,
    hyperparameters): the group's cells are its replicates (training seeds, each on its data seed and
    evaluation seed)."""
    groups: dict[tuple, list[Any]] = {}
    for cell in study.cells:
        if cell.kind == names.CELL_KIND_AGENT and _score_kind(cell.task) == score_kind:
            groups.setdefault(_group_key(cell), []).append(cell)
    return groups


def _group_key(cell: Any) -> tuple:
    # Not the data seed nor the evaluation seed: with data_seed / eval_seed = "per_seed" a replicate is (seed,
    # data seed) on its own evaluation seed, and the cells of one config on different draws are its replicates
    # (a study with one data seed and one evaluation seed groups as before).
    return (cell.task, cell.num_demos, cell.method, json.dumps(dict(cell.config), sort_keys=True, default=str))


def _rate(run: Any) -> float:
    metrics = run.data.metrics
    return float(metrics[names.M_N_SUCCESS]) / float(metrics[names.M_N_TRIALS])


def study_power(study: Study, finished: Mapping[str, Any], n_trials: int = 48) -> tuple[list[PlannedComparison],
                                                                                         dict[str, tuple[float, int]]]:
    """The study's method-level comparisons, and per task the seed SD (sd, df; df 0 = assumed) that the
    finished cells show. `finished`: cell id -> finished MLflow run (metrics n_success, n_trials)."""
    groups = _seed_groups(study, "success")
    agents = [c for cells in groups.values() for c in cells]
    spread: dict[str, tuple[float, int]] = {}
    for task in sorted({c.task for c in agents}):
        rates = [[_rate(finished[c.cell_id]) for c in cells if c.cell_id in finished]
                 for cells in groups.values() if cells[0].task == task]
        spread[task] = seed_sd_estimate(rates, n_trials) or (DEFAULT_SEED_SD, 0)
    varying = {m: sorted(k for k in {k for c in agents if c.method == m for k in c.config}
                         if len({json.dumps(c.config.get(k), default=str) for c in agents if c.method == m}) > 1)
               for m in {c.method for c in agents}}
    comparisons = []
    for (task, num_demos, method, *_), cells in sorted(groups.items(), key=lambda kv: kv[0]):
        paired = [c for c in cells if c.paired_bc_cell_id]
        if not paired:
            continue
        bc_rates = [_rate(finished[c.paired_bc_cell_id]) for c in paired if c.paired_bc_cell_id in finished]
        label = " ".join([method, *(f"{k}={paired[0].config[k]}" for k in varying[method] if k in paired[0].config)])
        comparisons.append(PlannedComparison(task, num_demos, label, len(paired),
                                             float(np.mean(bc_rates)) if bc_rates else DEFAULT_BASE_RATE,
                                             bool(bc_rates)))
    return comparisons, spread


def _score_kind(task: str) -> str:
    from tasks.registry import get_task

    return get_task(task).score_kind


def _return_lines(study: Study, finished: Mapping[str, Any]) -> list[str]:
    """Per return-scored task: the seed spread of mean returns, and what each comparison's seeds detect."""
    by_config = _seed_groups(study, "return")
    lines = [f"power of the method-level test on returns (paired seed t-test on per-seed mean returns, p < {ALPHA}, "
             f"power {POWER}, exact by the noncentral t; benchmark.stats.power):"] if by_config else []
    for task in sorted({cells[0].task for cells in by_config.values()}):
        groups = {key: cells for key, cells in by_config.items() if cells[0].task == task}
        spread = return_seed_sd([[float(finished[c.cell_id].data.metrics[names.M_MEAN_RETURN])
                                  for c in cells if c.cell_id in finished] for cells in groups.values()])
        head = (f"seed SD of the mean return {spread[0]:.0f} (from the record, {spread[1]} df)" if spread else
                "seed SD of the mean return not known yet (no 2 finished seeds of one config): sizes in seed SDs")
        lines.append(f"  {task}: {head}; a difference of 1 seed SD needs "
                     f"{return_seeds_needed(1.0)} seeds per method")
        for (_, num_demos, method, *_), cells in sorted(groups.items(), key=lambda kv: kv[0]):
            if not any(c.paired_bc_cell_id for c in cells):
                continue
            if len(cells) < 2:
                lines.append(f"    {method} demos={num_demos}: 1 seed, per-agent claims only")
                continue
            in_sd = return_detectable_difference(len(cells), 1.0)
            size = f"{in_sd:.1f} seed SDs" + (f" = {in_sd * spread[0]:.0f}" if spread else "")
            lines.append(f"    {method} demos={num_demos}: {len(cells)} seeds: detects a difference of {size}")
    return lines


def spread_text(sd: float, dof: int) -> str:
    return f"seed SD {sd:.2f} " + ("(assumed)" if dof == 0 else f"(from the record, {dof} df)")


def describe_study_power(study: Study, finished: Mapping[str, Any], n_trials: int = 48,
                         effect: float = 0.15) -> str:
    """Text for `plan STUDY` and `run --dry-run`: per comparison the smallest gain detectable with power 0.8,
    and per task the seeds a gain of `effect` needs."""
    comparisons, spread = study_power(study, finished, n_trials)
    lines = [f"power of the method-level test (seed t-test, p < {ALPHA}, power {POWER}, {n_trials} trials per "
             f"agent, {REPLICATIONS} simulated replications; benchmark.stats.power):"] if spread else []
    for task, (sd, dof) in spread.items():
        rows = [c for c in comparisons if c.task == task]
        bases = [c.base_rate for c in rows] or [DEFAULT_BASE_RATE]
        base = float(np.mean(bases))
        needed = seeds_needed(effect, n_trials, base, sd) if 0 < effect <= 1 - base else None
        lines.append(f"  {task}: {spread_text(sd, dof)}; a gain of +{100 * effect:.0f} pts over BC at "
                     f"{100 * base:.0f}% needs " + (f"{needed} seeds per method" if needed else
                                                   f"more than {MAX_SEEDS} seeds (or is not possible)"))
        for c in rows:
            bc = f"BC at {100 * c.base_rate:.0f}%" + ("" if c.base_measured else " (assumed)")
            if c.seeds < 2:
                lines.append(f"    {c.label} demos={c.num_demos}: 1 seed, per-agent claims only")
                continue
            gain = detectable_effect(Design(c.seeds, n_trials, round(c.base_rate, 4), round(sd, 4)))
            lines.append(f"    {c.label} demos={c.num_demos}: {c.seeds} seeds, {bc}: detects "
                         f"{format_effect(gain, c.base_rate)}")
    return "\n".join(lines + _return_lines(study, finished))
