"""Run a study: plan the shared work, run what is not finished yet, log every cell to MLflow.

    plan   = plan_study(study, results_dir, finished)   # what is done, what is cached, what is left
    summary = run_study(study, workers=2)              # datasets -> dynamics models -> cells

Shared work is computed once and reused: one dataset per (task, task version, data_seed) (cells cut
nested subsets from it), one dynamics model per (task, num_demos, seed, data_seed, dynamics
hyperparameters), cached under `results/cache/` for every quantile, cluster and generator choice that can
share it. Work runs in three waves on the executor: datasets; then dynamics models together with the
cells that need none (BC, NoiseBC); then the cells that use a dynamics model. A failed dataset or model
fails only the cells that depend on it. The parent process logs each cell as it finishes, so a killed
runner loses at most the cells in flight.
"""

from __future__ import annotations

import shutil
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from benchmark import names
from benchmark.cell import CellJob, CellResult, DatasetJob, DynamicsJob, JobResult, failed, run_job
from benchmark.estimate import estimate_seconds, format_seconds
from benchmark.executor import Executor, LocalPool
from benchmark.study import Cell, Study
from benchmark.tracking import StoreLock, StudyRecord, resolve_tracking_uri, store_exists
from tasks import integrity


def dynamics_path(results_dir: Path, cell: Cell) -> Path:
    return Path(results_dir) / "cache" / "dynamics" / cell.task / f"{cell.dynamics_id}.pt"


def artifact_dir(results_dir: Path, cell: Cell) -> Path:
    """Where a worker writes a cell's artifacts until the parent has logged them."""
    return Path(results_dir) / "tmp" / "cells" / cell.cell_id


def needs_dynamics(cell: Cell) -> bool:
    return bool(cell.dynamics_id)


@dataclass
class Plan:
    """What an invocation will do."""

    study: Study
    finished: dict[str, Any]  # cell id -> finished run
    todo: list[Cell]
    datasets: list[tuple[str, int]]  # needed by `todo`
    datasets_missing: list[tuple[str, int]]  # ... and not collected yet
    dynamics: dict[str, Cell]  # dynamics id -> a cell using it, needed by `todo`
    dynamics_missing: dict[str, Cell]  # ... and not trained yet (or their cached file failed its check)
    estimate_seconds: float
    damaged: dict[Path, str] = field(default_factory=dict)  # cached file -> why it cannot be used
    results_dir: Path = Path("results")

    def describe(self, workers: int) -> str:
        from tasks.datasets import dataset_path

        study = self.study
        lines = [f"study {study.name} ({study.path}): {len(study.cells)} cells, {len(self.finished)} finished, "
                 f"{len(self.todo)} to run"]
        lines.append(f"shared work: {len(self.datasets)} dataset(s) ({len(self.datasets_missing)} to collect), "
                     f"{len(self.dynamics)} dynamics model(s) ({len(self.dynamics_missing)} to train)")
        for task, seed in self.datasets:
            state = "to collect" if (task, seed) in self.datasets_missing else "cached"
            state = self._damaged(dataset_path(task, seed, self.results_dir), state)
            lines.append(f"  dataset {task} data_seed={seed}: {state}")
        for dyn_id, cell in self.dynamics.items():
            state = "to train" if dyn_id in self.dynamics_missing else "cached"
            state = self._damaged(dynamics_path(self.results_dir, cell), state)
            users = sum(1 for c in self.todo if c.dynamics_id == dyn_id)
            lines.append(f"  dynamics {dyn_id} {cell.task} demos={cell.num_demos} seed={cell.seed} "
                         f"lipschitz={cell.config.get('lipschitz')}: {state}, used by {users} cell(s)")
        lines.append("cells (as named in MLflow):")
        run_names = names.run_names(study.cells)
        for cell in study.cells:
            state = "finished" if cell.cell_id in self.finished else "todo"
            lines.append(f"  {cell.cell_id} {state:8s} {run_names[cell.cell_id]} [{','.join(cell.experiments)}]")
        lines.append(f"estimated time left on {workers} worker(s): {format_seconds(self.estimate_seconds)}")
        return "\n".join(lines)

    def _damaged(self, path: Path, state: str) -> str:
        problem = self.damaged.get(path)
        return f"cached file unusable ({problem}), {state} again" if problem else state

    def damage_lines(self) -> list[str]:
        """One line per cached file that failed its check (the run rebuilds each)."""
        return [f"cached {path}: {problem}; rebuilding it" for path, problem in self.damaged.items()]


def plan_study(study: Study, results_dir: Path, finished: dict[str, Any], workers: int = 1) -> Plan:
    """What is left to do. A cached dataset or dynamics model counts only if it matches the digest
    written beside it when it was made (`tasks.integrity`); one that does not is listed in `damaged`."""
    from tasks.datasets import dataset_path

    todo = [c for c in study.cells if c.cell_id not in finished]
    datasets = study.datasets(todo)
    damaged: dict[Path, str] = {}

    def usable(path: Path) -> bool:
        problem = integrity.problem(path)
        if problem and problem != "missing":
            damaged[path] = problem
        return not problem

    datasets_missing = [(t, s) for t, s in datasets if not usable(dataset_path(t, s, results_dir))]
    dynamics: dict[str, Cell] = {}
    for cell in todo:
        if needs_dynamics(cell):
            dynamics.setdefault(cell.dynamics_id, cell)
    dynamics_missing = {k: c for k, c in dynamics.items() if not usable(dynamics_path(results_dir, c))}
    seconds = estimate_seconds(todo, datasets_missing, list(dynamics_missing.values()), study.protocol,
                               list(finished.values()), workers)
    return Plan(study, finished, todo, datasets, datasets_missing, dynamics, dynamics_missing, seconds, damaged,
                Path(results_dir))


@dataclass
class Summary:
    study: str
    finished_before: int
    finished_now: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)  # cell label -> error
    seconds: float = 0.0
    parent_run_id: str = ""
    cell_seconds: list[float] = field(default_factory=list)  # compute, in the worker
    log_seconds: list[float] = field(default_factory=list)  # logging, in the parent

    @property
    def ok(self) -> bool:
        return not self.failed

    def text(self) -> str:
        lines = [f"study {self.study}: {self.finished_before + len(self.finished_now)} cells finished "
                 f"({len(self.finished_now)} now, {self.finished_before} before), {len(self.failed)} failed, "
                 f"in {format_seconds(self.seconds)}"]
        lines += [f"  FAILED {label}: {error}" for label, error in self.failed.items()]
        return "\n".join(lines)


def dry_run(study: Study, *, workers: int, tracking_uri: str | None = None,
            results_dir: Path = Path("results")) -> Plan:
    """The plan, read without writing anything (an embedded store never written is not created)."""
    uri = resolve_tracking_uri(tracking_uri, results_dir)
    finished = StudyRecord(uri, study.name, create=False).finished_cells() if store_exists(uri) else {}
    return plan_study(study, results_dir, finished, workers)


def run_study(study: Study, *, workers: int | None = None, tracking_uri: str | None = None,
              results_dir: Path = Path("results"), executor: Executor | None = None,
              out: TextIO | None = None) -> Summary:
    """Run every unfinished cell of the study and log it; returns what happened."""
    from tqdm import tqdm

    out = out or sys.stdout

    start = time.perf_counter()
    results_dir = Path(results_dir).resolve()
    uri = resolve_tracking_uri(tracking_uri, results_dir)
    executor = executor or LocalPool(workers)
    with StoreLock(uri), executor:
        record = StudyRecord(uri, study.name)
        stale = record.close_stale_runs()
        plan = plan_study(study, results_dir, record.finished_cells(), executor.workers)
        record.update_experiments(list(study.cells), plan.finished)
        summary = Summary(study.name, finished_before=len(plan.finished))
        print(plan.describe(executor.workers).splitlines()[0] + f" on {executor.workers} worker(s)"
              + (f"; closed {stale} stale run(s) of an interrupted invocation" if stale else ""), file=out)
        for line in plan.damage_lines():
            print(line, file=out, flush=True)
        for path in plan.damaged:
            integrity.remove(path)  # the jobs below rebuild it
        summary.parent_run_id = record.start_invocation(study, executor.workers, len(plan.todo))
        bar = tqdm(total=len(plan.todo), unit="cell", file=sys.stderr, dynamic_ncols=True,
                   disable=not plan.todo)

        run_names = names.run_names(study.cells)

        def finish(cell: Cell, result: CellResult) -> None:
            log_start = time.perf_counter()
            record.log_cell(cell, result, run_names[cell.cell_id])
            summary.log_seconds.append(time.perf_counter() - log_start)
            summary.cell_seconds.append(result.seconds)
            if result.artifact_dir is not None:
                shutil.rmtree(result.artifact_dir, ignore_errors=True)
            if result.status == names.STATUS_FINISHED:
                summary.finished_now.append(cell.cell_id)
            else:
                summary.failed[run_names[cell.cell_id]] = result.error
            bar.update(1)
            bar.write(_cell_line(run_names[cell.cell_id], cell, result), file=out)
            out.flush()  # one line per finished cell, visible at once in a log file too

        try:
            _execute(plan, study, results_dir, executor, finish, out)
        except BaseException:
            record.client.set_terminated(summary.parent_run_id, "KILLED")
            raise
        finally:
            bar.close()
        summary.seconds = time.perf_counter() - start
        record.end_invocation(len(summary.finished_now), len(summary.failed), summary.seconds)
    print(summary.text(), file=out)
    return summary


def _execute(plan: Plan, study: Study, results_dir: Path, executor: Executor,
             finish: Callable[[Cell, CellResult], None], out: TextIO) -> None:
    # Wave 1: datasets.
    dataset_jobs = [DatasetJob(task, seed, results_dir) for task, seed in plan.datasets]
    dataset_paths: dict[tuple[str, int], Path] = {}
    dataset_errors: dict[tuple[str, int], str] = {}
    for job, result in _run(executor, dataset_jobs):
        key = (job.task, job.data_seed)
        if result.path is not None:
            dataset_paths[key] = result.path
            if key in plan.datasets_missing:
                print(f"dataset {job.task} data_seed={job.data_seed}: collected in "
                      f"{format_seconds(result.seconds)}", file=out, flush=True)
        else:
            dataset_errors[key] = f"dataset {job.task} data_seed={job.data_seed} failed: {result.error}"

    def cell_job(cell: Cell) -> CellJob:
        dyn = dynamics_path(results_dir, cell) if needs_dynamics(cell) else None
        return CellJob(cell, dataset_paths[(cell.task, cell.data_seed)], dyn, artifact_dir(results_dir, cell),
                       study.protocol.video_trials)

    ready = []
    for cell in plan.todo:
        error = dataset_errors.get((cell.task, cell.data_seed))
        if error:
            finish(cell, failed(cell, error))
        else:
            ready.append(cell)

    # Wave 2: dynamics models, alongside the cells that need none.
    dynamics_jobs = [DynamicsJob(dyn_id, cell, dataset_paths[(cell.task, cell.data_seed)],
                                 dynamics_path(results_dir, cell))
                     for dyn_id, cell in plan.dynamics_missing.items() if (cell.task, cell.data_seed) in dataset_paths]
    independent = [cell_job(c) for c in ready if not needs_dynamics(c)]
    dynamics_errors: dict[str, str] = {}
    for job, result in _run(executor, [*dynamics_jobs, *independent]):
        if isinstance(job, DynamicsJob):
            if result.path is None:
                dynamics_errors[job.dynamics_id] = f"dynamics model {job.dynamics_id} failed: {result.error}"
            else:
                print(f"dynamics {job.cell.task} demos={job.cell.num_demos} seed={job.cell.seed}: trained in "
                      f"{format_seconds(result.seconds)}", file=out, flush=True)
        else:
            finish(job.cell, result)

    # Wave 3: the cells that use a dynamics model.
    dependent = []
    for cell in ready:
        if needs_dynamics(cell):
            if cell.dynamics_id in dynamics_errors:
                finish(cell, failed(cell, dynamics_errors[cell.dynamics_id]))
            else:
                dependent.append(cell_job(cell))
    for job, result in _run(executor, dependent):
        finish(job.cell, result)


def _run(executor: Executor, jobs: Sequence[Any]) -> Any:
    """(job, result) as they finish; a lost worker becomes that job's failure."""
    for index, result in executor.map_unordered(run_job, jobs):
        job = jobs[index]
        if isinstance(result, BaseException):
            error = f"worker lost: {type(result).__name__}: {result}"
            result = failed(job.cell, error) if isinstance(job, CellJob) else JobResult(None, error)
        yield job, result


def _cell_line(run_name: str, cell: Cell, result: CellResult) -> str:
    m = result.metrics
    if result.status != names.STATUS_FINISHED:
        return f"FAILED {run_name}: {result.error}"
    if cell.kind == names.CELL_KIND_DYNAMICS:
        return (f"done   {run_name}: local L mean {m.get(names.M_LOCAL_L_MEAN, float('nan')):.3g}, "
                f"train mse {m.get(names.M_DYNAMICS_TRAIN_MSE, float('nan')):.3g} ({result.seconds:.0f}s)")
    return (f"done   {run_name}: success "
            f"{int(m[names.M_N_SUCCESS])}/{int(m[names.M_N_TRIALS])} = {m[names.M_SUCCESS_RATE]:.2f} "
            f"[{m[names.M_CI_LOW]:.2f}, {m[names.M_CI_HIGH]:.2f}] (train {m[names.M_TRAIN_SECONDS]:.0f}s, "
            f"eval {m[names.M_EVAL_SECONDS]:.0f}s)")
