"""The runner's jobs, as they run inside a worker process: a dataset, a method stage's product, a cell.

Workers never touch MLflow (SQLite handles concurrent writers poorly): a cell job writes its artifact
files into a directory of its own and returns a `CellResult` that the parent process logs. Every job
catches its own failure and returns it as a value, so one bad cell never stops the study.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from benchmark import names
from benchmark.study.design import Cell
from tasks import integrity


@dataclass(frozen=True)
class DatasetJob:
    task: str
    data_seed: int
    results_dir: Path
    num_demos: int | None = None  # at least this many (None: the task's default size)


@dataclass(frozen=True)
class StageJob:
    """Compute one shared product of a method stage (`baselines.method.Stage`)."""

    stage: str  # the stage's name
    stage_id: str
    cell: Cell  # any cell that uses the product: its task, method, demos, seeds and config
    dataset_path: Path
    product_path: Path


@dataclass(frozen=True)
class CellJob:
    cell: Cell
    dataset_path: Path
    stage_paths: dict[str, Path]  # stage name -> its cached product, for every stage id of the cell
    artifact_dir: Path
    video_trials: int


@dataclass
class JobResult:
    """What a shared-work job returns: its output path, or its error."""

    path: Path | None
    error: str = ""
    seconds: float = 0.0


@dataclass
class CellResult:
    cell_id: str
    status: str  # names.STATUS_FINISHED or names.STATUS_FAILED
    error: str = ""
    metrics: dict[str, float] = field(default_factory=dict)
    tags: dict[str, str] = field(default_factory=dict)
    artifact_dir: Path | None = None
    seconds: float = 0.0
    started_at: float = 0.0  # wall clock (time.time()) in the worker: the run's real start and end in MLflow
    ended_at: float = 0.0
    curves: dict[str, list[tuple[int, float]]] = field(default_factory=dict)  # loss metric -> (step, loss)


def failed(cell: Cell, error: str) -> CellResult:
    return CellResult(cell_id=cell.cell_id, status=names.STATUS_FAILED, error=error)


def describe(exc: BaseException) -> str:
    """An error message for the record: the exception and where it was raised."""
    where = traceback.extract_tb(exc.__traceback__)[-1] if exc.__traceback__ else None
    at = f" (at {Path(where.filename).name}:{where.lineno})" if where else ""
    return f"{type(exc).__name__}: {exc}{at}"


def load_cell_demos(cell: Cell, dataset_path: Path) -> Any:
    """The cell's demos: its fixed file (`cell.data`, received at `dataset_path`, checked against the digest it
    was planned with) or the expert dataset at `dataset_path`."""
    from tasks.registry import get_task
    from tasks.sources import DataRef, load

    if cell.data:
        return load(DataRef(**cell.data), get_task(cell.task), cell.num_demos, local_path=dataset_path)
    return load(DataRef(), get_task(cell.task), cell.num_demos, expert_path=dataset_path)


def data_tags(cell: Cell, demos: Any) -> dict[str, str]:
    """What every run records about its data: the source, the path (files) and the content digest."""
    return {names.T_DATASET_SHA256: demos.sha256, names.T_DATA_SOURCE: demos.source or "expert",
            names.T_DATA_PATH: str(cell.data.get("path", ""))}


# --- shared work -------------------------------------------------------------------------------------
def collect_dataset(job: DatasetJob) -> JobResult:
    from tasks.datasets import ensure_dataset

    start = time.perf_counter()
    try:
        return JobResult(ensure_dataset(job.task, job.data_seed, job.results_dir,
                                        num_demos=job.num_demos), seconds=time.perf_counter() - start)
    except Exception as exc:
        return JobResult(None, describe(exc), time.perf_counter() - start)


def run_stage(job: StageJob) -> JobResult:
    """Compute and cache the product many cells share (written atomically: no half files)."""
    from baselines.registry import get_method

    start = time.perf_counter()
    try:
        demos = load_cell_demos(job.cell, job.dataset_path)
        method = get_method(job.cell.method)
        stage = method.stage(job.stage)
        product = stage.run(demos, method.config_cls.from_dict(job.cell.config), job.cell.seed)
        job.product_path.parent.mkdir(parents=True, exist_ok=True)
        partial = job.product_path.with_name(f"{job.product_path.name}.{os.getpid()}.partial")
        stage.save(product, partial)
        os.replace(partial, job.product_path)
        integrity.write_digest(job.product_path)
        return JobResult(job.product_path, seconds=time.perf_counter() - start)
    except Exception as exc:
        return JobResult(None, describe(exc), time.perf_counter() - start)


def run_stages(jobs: list[StageJob]) -> list[JobResult]:
    """Several stage products computed side by side, their networks trained as stacks where they match
    (`baselines.stacked.grouped`; the same products as one by one). Each result's seconds are its share
    of the group's time; a job's failure is its own."""
    from baselines.stacked import grouped

    results: list[JobResult | None] = [None] * len(jobs)
    start = time.perf_counter()
    with grouped(len(jobs)) as group:
        for i, job in enumerate(jobs):
            group.start(lambda i=i, job=job: results.__setitem__(i, run_stage(job)))
    share = (time.perf_counter() - start) / len(jobs)
    return [JobResult(r.path, r.error, share) if r is not None else JobResult(None, "its thread ended without a result")
            for r in results]


def load_stage_product(stage: Any, path: Path) -> Any:
    """A cached stage product, only if it still matches the digest written when it was computed."""
    if problem := integrity.problem(path):
        raise RuntimeError(f"cached {stage.name} product {path}: {problem}; the next run computes it again")
    return stage.load(path)


# --- one cell, or several trained together ---------------------------------------------------------------
def run_cell(job: CellJob) -> CellResult:
    """Train and evaluate one agent (or analyse one stage product); never raises."""
    return run_cells([job])[0]


def run_cells(jobs: list[CellJob]) -> list[CellResult]:
    """Train and evaluate several agents; never raises. Their networks are trained together, as stacks
    (`baselines.stacked.grouped`: each cell's fit in its own thread, the same numbers as alone), then
    each is evaluated in turn. A cell's failure is its own result; the others are unaffected."""
    from baselines.stacked import grouped

    if len(jobs) == 1:
        trained = [_train(jobs[0])]
    else:
        trained = [None] * len(jobs)
        with grouped(len(jobs)) as group:
            for i, job in enumerate(jobs):
                group.start(lambda i=i, job=job: trained.__setitem__(i, _train(job)))
    results = [_finish(job, t if t is not None else _Trained(job, time.time(), 0.0, None, None,
                                                             RuntimeError("its thread ended without a result")))
               for job, t in zip(jobs, trained, strict=True)]
    for result in results:
        if result.status == names.STATUS_FINISHED and names.M_TRAIN_SECONDS in result.metrics:
            result.metrics[names.M_TRAIN_GROUP_SIZE] = float(len(jobs))
    return results


@dataclass
class _Trained:
    """What a cell's first part (its training, in its own thread of a group) leaves for its second."""

    job: CellJob
    started_at: float  # wall clock
    seconds: float  # the first part's compute
    curves: Any  # benchmark.study.progress.LossCurves
    done: Any  # (demos, fit) of an agent cell, or the CellResult of a stage-only cell
    error: BaseException | None = None


def _train(job: CellJob) -> _Trained:
    from baselines.training import observe
    from benchmark.study.progress import LossCurves

    started_at, start = time.time(), time.perf_counter()
    curves = LossCurves()
    try:
        if job.artifact_dir.exists():  # left by an interrupted run
            shutil.rmtree(job.artifact_dir)
        job.artifact_dir.mkdir(parents=True)
        with observe(curves):
            first = {names.CELL_KIND_AGENT: _fit_agent, names.CELL_KIND_POLICY: _policy_cell}.get(job.cell.kind,
                                                                                                  _stage_cell)
            done = first(job)
        return _Trained(job, started_at, time.perf_counter() - start, curves, done)
    except Exception as exc:
        return _Trained(job, started_at, time.perf_counter() - start, curves, None, exc)


def _finish(job: CellJob, trained: _Trained) -> CellResult:
    from benchmark.study.progress import curve_metrics

    start = time.perf_counter()
    cell = job.cell
    try:
        if trained.error is not None:
            raise trained.error
        result = trained.done if isinstance(trained.done, CellResult) else _evaluate_agent(job, *trained.done)
    except Exception as exc:
        result = failed(cell, describe(exc))
        result.artifact_dir = job.artifact_dir if job.artifact_dir.exists() else None
    result.seconds = trained.seconds + time.perf_counter() - start
    curves = trained.curves.curves if trained.curves is not None else {}
    result.started_at, result.ended_at, result.curves = trained.started_at, time.time(), curves
    if result.status == names.STATUS_FINISHED and cell.kind == names.CELL_KIND_AGENT:
        result.metrics |= curve_metrics(curves)
    result.tags |= numerics_tags()
    return result


def numerics_tags() -> dict[str, str]:
    """This worker's numeric settings and hardware (they, not the parent's, made the cell's numbers)."""
    from baselines import numerics

    described = numerics.describe()
    return {names.T_NUMERICS: json.dumps(described, sort_keys=True), names.T_PLATFORM: described["platform"]}


def _fit_agent(job: CellJob) -> tuple[Any, Any]:
    """(demos, the method's FitResult) of an agent cell."""
    from baselines.registry import get_method

    cell = job.cell
    _write_config(cell, job.artifact_dir)
    demos = load_cell_demos(cell, job.dataset_path)
    method = get_method(cell.method)
    config = method.config_cls.from_dict(cell.config)
    stages = {name: load_stage_product(method.stage(name), path) for name, path in job.stage_paths.items()}
    return demos, method.fit(demos, config, cell.seed, stages=stages)


def _evaluate_agent(job: CellJob, demos: Any, fit: Any) -> CellResult:
    out = job.artifact_dir
    fit.policy.save(out / names.A_POLICY)
    if fit.diagnostics:
        np.savez_compressed(out / names.A_DIAGNOSTICS, **fit.diagnostics)
    return _evaluated(job, fit.policy, fit.train_seconds, {k: float(v) for k, v in fit.metrics.items()},
                      data_tags(job.cell, demos))


def _policy_cell(job: CellJob) -> CellResult:
    """A policy from elsewhere (`module:factory`, benchmark.study.policy_factory): made for the task in this
    worker and evaluated on the protocol like a trained agent, with what identifies it as a tag."""
    from benchmark.study.design import POLICY_FILE
    from benchmark.study.policy_factory import load
    from tasks.registry import get_task

    cell = job.cell
    _write_config(cell, job.artifact_dir)
    file = cell.config.get(POLICY_FILE) or None  # checked against its SHA-256 when the study was read
    policy, identity = load(cell.method, get_task(cell.task), file, what="policy")
    return _evaluated(job, policy, None, {}, {names.T_POLICY: json.dumps(identity, sort_keys=True)})


def _evaluated(job: CellJob, policy: Any, train_seconds: float | None, fit_metrics: dict[str, float],
               tags: dict[str, str]) -> CellResult:
    """Evaluate `policy` on the cell's protocol: its trial rows, scores and video, beside what training
    recorded (None and {}: a policy trained elsewhere)."""
    from benchmark.stats.scores import get_score_kind
    from benchmark.stats.statistics import wilson_interval
    from benchmark.study.protocol import evaluate
    from tasks.registry import get_task

    cell, out = job.cell, job.artifact_dir
    eval_start = time.perf_counter()
    evaluation = evaluate(policy, cell.task, cell.eval_seed, noise=(cell.eval_noise, cell.eval_noise_size),
                          episodes=cell.eval_episodes or None)
    eval_seconds = time.perf_counter() - eval_start
    _write_trials(evaluation.trials, out / names.A_TRIALS_CSV)
    trained = {} if train_seconds is None else {names.M_TRAIN_SECONDS: train_seconds}
    metrics = {names.M_N_TRIALS: evaluation.n_trials, **trained, names.M_EVAL_SECONDS: eval_seconds, **fit_metrics}
    if any(t.success is not None for t in evaluation.trials):  # the env reports success
        low, high = wilson_interval(evaluation.n_success, evaluation.n_trials)
        metrics |= {names.M_SUCCESS_RATE: evaluation.success_rate, names.M_N_SUCCESS: evaluation.n_success,
                    names.M_CI_LOW: low, names.M_CI_HIGH: high}
    metrics |= get_score_kind(evaluation.score_kind).cell_metrics(evaluation.returns,
                                                                  getattr(get_task(cell.task), "reference_returns", None))
    video_error = _record_video(policy, cell, job.video_trials, out / names.A_VIDEO)
    if video_error:
        tags = {**tags, names.T_VIDEO_ERROR: video_error}
    return CellResult(cell.cell_id, names.STATUS_FINISHED, metrics=metrics, tags=tags, artifact_dir=out)


def _stage_cell(job: CellJob) -> CellResult:
    """A stage's product analysed alone (CCIL's dynamics: the local-coefficient figure's data)."""
    from baselines.registry import get_method

    cell, out = job.cell, job.artifact_dir
    _write_config(cell, out)
    demos = load_cell_demos(cell, job.dataset_path)
    stage = get_method(cell.method).stage(cell.kind)
    if stage.analyse is None:
        raise ValueError(f"stage {stage.name!r} of {cell.method} has no analysis for a stage-only cell")
    analysis = stage.analyse(load_stage_product(stage, job.stage_paths[cell.kind]), demos)
    np.savez_compressed(out / names.A_DIAGNOSTICS, **analysis.diagnostics)
    return CellResult(cell.cell_id, names.STATUS_FINISHED, metrics=dict(analysis.metrics),
                      tags=data_tags(cell, demos), artifact_dir=out)


def _write_config(cell: Cell, out: Path) -> None:
    (out / names.A_CELL_CONFIG).write_text(json.dumps(cell.resolved(), indent=2, sort_keys=True) + "\n")


def _write_trials(trials: Any, path: Path) -> None:
    """The protocol's trial rows (ic, trial, success, steps) as CSV."""
    rows = [t.row() for t in trials]
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def _record_video(policy: Any, cell: Cell, num_trials: int, path: Path) -> str:
    """A rollout video of a few trials (the first trial of ICs spread over the 16); returns why not if
    rendering is unavailable."""
    if num_trials <= 0:
        return ""
    try:
        from benchmark.study.protocol import record_rollout, video_trials

        episodes = cell.eval_episodes or None
        record_rollout(policy, cell.task, cell.eval_seed, video_trials(cell.task, cell.eval_seed, num_trials, episodes),
                       path, noise=(cell.eval_noise, cell.eval_noise_size), episodes=episodes)
        return ""
    except Exception as exc:  # no OpenGL, no ffmpeg: the cell's numbers stand without a video
        path.unlink(missing_ok=True)
        return describe(exc)
