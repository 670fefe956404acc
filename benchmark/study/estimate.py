"""How long the rest of a study will take: a cost model, calibrated on the study's finished cells.

Without finished cells the model uses rates measured on this project's 2-core machine (one thread per
worker, policy 256x256, a stage's network 2x512; a method's own `seconds_per_demo` for its extra work);
with finished cells, each (task, method)'s measured seconds per
training step and evaluation seconds replace them. Parallel work is assumed to split evenly over the
workers. An estimate, not a promise: the machine's speed varies several-fold from run to run.
"""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from typing import Any

from benchmark import names
from benchmark.study.design import Cell, Protocol
from benchmark.study.groups import GROUPED_STAGE_FACTOR, GROUPED_TRAIN_FACTOR

POLICY_STEPS_PER_SECOND = 200.0  # BC/NoiseBC/CCIL policy, 256x256 at batch 512
STAGE_STEPS_PER_SECOND = 100.0  # a stage's network (CCIL's dynamics model, 2x512 at batch 512)
EVAL_SECONDS = 20.0  # 48 trials stepped together
EVAL_TRIALS = 48  # the trials EVAL_SECONDS is for (an evaluation's time is taken in proportion to its trials)
VIDEO_SECONDS_PER_TRIAL = 8.0  # offscreen rendering (OSMesa, ~17 frames/s)
DATASET_SECONDS_PER_DEMO = 0.2  # scripted expert, including discarded failures
DEFAULT_TRAIN_STEPS = 3000


def estimate_seconds(todo: Sequence[Cell], datasets: Sequence[tuple[str, int]],
                     stages: Sequence[tuple[Cell, str]], protocol: Protocol, history: Sequence[Any],
                     workers: int, grouped: bool = False) -> float:
    """Seconds of wall time for `todo` cells, `datasets` to collect and `stages` products (a cell using
    it, the stage's name) to compute; `grouped`: the cells (or the stage products) train together (one job,
    benchmark.study.groups), at GROUPED_TRAIN_FACTOR (GROUPED_STAGE_FACTOR) of their time alone."""
    from baselines.registry import get_method
    from tasks.registry import get_task

    def config(cell: Cell) -> Any:
        return get_method(cell.method).config_cls.from_dict(cell.config)

    def rows(cell: Cell) -> int:  # an upper bound of the transitions: every demo to the time limit
        return cell.num_demos * max(1, get_task(cell.task).max_steps)

    def trials(cell: Cell) -> int:
        from benchmark.study.protocol import eval_plan

        return len(eval_plan(get_task(cell.task), cell.eval_seed, cell.eval_episodes or None))

    rates, evals = _calibration(history)
    total = sum(get_task(task).default_num_demos * DATASET_SECONDS_PER_DEMO for task, _ in datasets)
    total += sum(get_method(c.method).stage(stage).cost_steps(config(c), rows(c)) / STAGE_STEPS_PER_SECOND
                 for c, stage in stages) * (GROUPED_STAGE_FACTOR if grouped else 1.0)
    for cell in todo:
        if cell.kind != names.CELL_KIND_AGENT:
            total += 5.0  # load the model, one batched Jacobian pass
            continue
        steps = config(cell).policy_steps(rows(cell))
        per_step = rates.get((cell.task, cell.method), 1.0 / POLICY_STEPS_PER_SECOND)
        per_trial = evals.get(cell.task, EVAL_SECONDS / EVAL_TRIALS)
        total += steps * per_step * (GROUPED_TRAIN_FACTOR if grouped else 1.0) + per_trial * trials(cell)
        total += protocol.video_trials * VIDEO_SECONDS_PER_TRIAL
        if (cell.task, cell.method) not in rates:
            total += cell.num_demos * get_method(cell.method).seconds_per_demo
    return total / max(1, workers)


def _calibration(history: Sequence[Any]) -> tuple[dict[tuple[str, str], float], dict[str, float]]:
    """Medians over finished MLflow runs: seconds per training step by (task, method), eval seconds per trial by
    task (a plan of 100 episodes takes ten times one of 10)."""
    per_step: dict[tuple[str, str], list[float]] = {}
    evals: dict[str, list[float]] = {}
    for run in history:
        params, metrics = run.data.params, run.data.metrics
        if params.get(names.P_CELL_KIND) != names.CELL_KIND_AGENT:
            continue
        task = params.get(names.P_TASK, "")
        key = (task, params.get(names.P_METHOD, ""))
        steps = float(params.get("train_steps", DEFAULT_TRAIN_STEPS))
        # an epochs schedule (train_epochs, expert_epochs): its steps are not in the params
        epochs = float(params.get("train_epochs", 0)) + float(params.get("expert_epochs", 0))
        if names.M_TRAIN_SECONDS in metrics and steps > 0 and epochs == 0:
            # a cell trained in a group waited for the group's training: its share of that time, alone
            group = float(metrics.get(names.M_TRAIN_GROUP_SIZE, 1))
            factor = GROUPED_TRAIN_FACTOR if group > 1 else 1.0
            per_step.setdefault(key, []).append(metrics[names.M_TRAIN_SECONDS] / steps / group / factor)
        if names.M_EVAL_SECONDS in metrics and metrics.get(names.M_N_TRIALS, 0) > 0:
            evals.setdefault(task, []).append(metrics[names.M_EVAL_SECONDS] / metrics[names.M_N_TRIALS])
    return ({k: statistics.median(v) for k, v in per_step.items()},
            {k: statistics.median(v) for k, v in evals.items()})


def format_seconds(seconds: float) -> str:
    seconds = round(max(0.0, seconds))  # whole seconds first, so 179.6 s is 3m00s and never 2m60s
    if seconds < 60:
        return f"{seconds}s"
    if seconds < 3600:
        return f"{seconds // 60}m{seconds % 60:02d}s"
    minutes = round(seconds / 60)
    return f"{minutes // 60}h{minutes % 60:02d}m"
