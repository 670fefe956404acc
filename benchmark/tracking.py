"""The MLflow record of a study: one experiment per study, one parent run per invocation, one child run
per cell. Every name comes from benchmark.names.

Only the runner's parent process writes here (workers return results), in batches. A cell counts as
finished only when its tag `ccil_bench.status = finished` is set, and that is the cell's last write: a
runner killed at any moment leaves at worst a run without it, which the next invocation closes as
KILLED and redoes. So the store always holds at most one finished run per cell id.

`import mlflow` takes about 2 s: it happens here, on first use, and nowhere else in the runner.
"""

from __future__ import annotations

import fcntl
import functools
import json
import logging
import os
import platform
import subprocess
import time
from collections.abc import Iterator, Mapping
from itertools import zip_longest
from pathlib import Path
from typing import TYPE_CHECKING, Any
from urllib.parse import unquote

from benchmark import names
from tasks.errors import InputError

if TYPE_CHECKING:
    from benchmark.cell import CellResult
    from benchmark.study import Cell, Study

PROJECT_ROOT = Path(__file__).resolve().parents[1]
_PACKAGES = ("torch", "mujoco", "numpy", "gymnasium", "mlflow", "h5py", "scipy")
# MLflow's log_batch limits per call
_MAX_PARAMS, _MAX_TAGS, _MAX_METRICS = 100, 100, 1000


def default_tracking_uri(results_dir: Path = Path("results")) -> str:
    """The embedded store: SQLite under `results/` (artifacts beside it in `results/mlartifacts`)."""
    return f"sqlite:///{(Path(results_dir).resolve() / 'mlflow.db')}"


def resolve_tracking_uri(uri: str | None = None, results_dir: Path = Path("results")) -> str:
    """`--tracking-uri`, else MLFLOW_TRACKING_URI, else the embedded store."""
    return uri or os.environ.get("MLFLOW_TRACKING_URI") or default_tracking_uri(results_dir)


def sqlite_path(uri: str) -> Path | None:
    """The database file of a `sqlite:///` URI (None for any other store)."""
    # SQLAlchemy's form: sqlite:///relative/path.db, sqlite:////absolute/path.db
    prefix = "sqlite:///"
    if not uri.startswith(prefix):
        return None
    return Path(unquote(uri[len(prefix):].split("?")[0])).resolve()


def store_exists(uri: str) -> bool:
    """False for an embedded store never written: a dry run must not create it."""
    path = sqlite_path(uri)
    return path is None or path.exists()


def param_value(value: Any) -> str:
    """Params as strings: lists as JSON ([256, 256]), everything else as str ("inf", "0.8", "100")."""
    return json.dumps(value) if isinstance(value, list | tuple | dict) else str(value)


def cell_params(cell: Cell) -> dict[str, str]:
    """A cell's params: its identity and every hyperparameter (for a dynamics cell, those of the model)."""
    params = {
        names.P_TASK: cell.task, names.P_TASK_VERSION: cell.task_version, names.P_METHOD: cell.method,
        names.P_METHOD_VERSION: cell.method_version, names.P_NUM_DEMOS: cell.num_demos, names.P_SEED: cell.seed,
        names.P_DATA_SEED: cell.data_seed, names.P_EVAL_SEED: cell.eval_seed, names.P_CELL_KIND: cell.kind,
    }
    hyper = cell.config
    if cell.kind == names.CELL_KIND_DYNAMICS:
        from baselines.registry import get_method

        hyper = get_method(cell.method).config_cls.from_dict(cell.config).dynamics_key()
    return {k: param_value(v) for k, v in {**hyper, **params}.items()}


@functools.cache
def environment_tags() -> dict[str, str]:
    """Tags every cell carries: the code's git commit, package versions, the machine."""
    from importlib.metadata import PackageNotFoundError, version

    versions = {"python": platform.python_version()}
    for package in _PACKAGES:
        try:
            versions[package] = version(package)
        except PackageNotFoundError:
            pass
    return {names.T_GIT_COMMIT: git_commit(), names.T_PACKAGE_VERSIONS: json.dumps(versions, sort_keys=True),
            names.T_MACHINE: f"{platform.node()} {platform.machine()} {os.cpu_count()} cpus"}


def git_commit() -> str:
    """HEAD of the project's checkout, "+dirty" if it has uncommitted changes; "unknown" outside git."""
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=PROJECT_ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=PROJECT_ROOT,
                               capture_output=True, text=True, check=True).stdout.strip()
        return f"{head}+dirty" if dirty else head
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _chunks(items: list, size: int) -> Iterator[list]:
    for i in range(0, len(items), size):
        yield items[i:i + size]


class StoreLock:
    """One writing invocation per embedded store at a time: closing stale runs must not close the runs of a
    live invocation. The kernel drops the lock when its holder dies, even by SIGKILL."""

    def __init__(self, uri: str):
        self.path = None if (db := sqlite_path(uri)) is None else db.with_name(db.name + ".lock")
        self._file: Any = None

    def __enter__(self) -> StoreLock:
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = self.path.open("a+")
            try:
                fcntl.flock(self._file, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                self._file.close()
                raise InputError(f"tracking store {self.path.with_suffix('')} is in use by another "
                                 f"`benchmark run`; wait for it or point --tracking-uri elsewhere") from None
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._file is not None:
            fcntl.flock(self._file, fcntl.LOCK_UN)
            self._file.close()


class StudyRecord:
    """Reads and writes one study's experiment."""

    def __init__(self, uri: str, study_name: str, create: bool = True):
        from mlflow.tracking import MlflowClient

        # "Creating initial MLflow database tables..." is MLflow's business, not a line of the study's log.
        logging.getLogger("mlflow.store.db.utils").setLevel(logging.WARNING)

        self.uri = uri
        self.study_name = study_name
        self.client = MlflowClient(tracking_uri=uri)
        experiment = self.client.get_experiment_by_name(study_name)
        if experiment is None and create:
            db = sqlite_path(uri)
            # Embedded store: artifacts beside the database, not in an `mlruns/` of whatever the cwd is.
            location = (db.parent / "mlartifacts" / study_name).as_uri() if db is not None else None
            self.experiment_id = self.client.create_experiment(
                study_name, artifact_location=location, tags={names.T_EXPERIMENT_KIND: names.EXPERIMENT_KIND})
        else:
            self.experiment_id = experiment.experiment_id if experiment is not None else None
        self.parent_run_id: str | None = None

    # --- reading ----------------------------------------------------------------------------------
    def cell_runs(self) -> list[Any]:
        """Every cell run of the study, from every invocation."""
        if self.experiment_id is None:
            return []
        runs, token = [], None
        while True:
            page = self.client.search_runs([self.experiment_id], f"tags.`{names.RUN_KIND}` = '{names.RUN_KIND_CELL}'",
                                           max_results=1000, page_token=token)
            runs.extend(page)
            token = page.token
            if not token:
                return runs

    def finished_cells(self) -> dict[str, Any]:
        """cell id -> its finished run."""
        return {r.data.tags[names.T_CELL_ID]: r for r in self.cell_runs()
                if r.data.tags.get(names.T_STATUS) == names.STATUS_FINISHED}

    # --- writing ----------------------------------------------------------------------------------
    def close_stale_runs(self) -> int:
        """Close runs left by a killed invocation (no status tag) as KILLED, so none is ever mistaken for a
        finished cell or a live invocation. Returns how many."""
        from mlflow.entities import RunStatus

        stale = [r for r in self.cell_runs() if names.T_STATUS not in r.data.tags]
        if self.experiment_id is not None:
            running = RunStatus.to_string(RunStatus.RUNNING)
            parents = self.client.search_runs(
                [self.experiment_id], f"tags.`{names.RUN_KIND}` = '{names.RUN_KIND_PARENT}' "
                f"and attributes.status = '{running}'", max_results=1000)
            stale += list(parents)
        for run in stale:
            self.client.set_terminated(run.info.run_id, "KILLED")
            if run.data.tags.get(names.RUN_KIND) == names.RUN_KIND_CELL:
                self.client.set_tag(run.info.run_id, names.T_STATUS, names.STATUS_KILLED)
        return len(stale)

    def update_experiments(self, cells: list[Cell], finished: Mapping[str, Any]) -> None:
        """Keep the experiments tag of finished cells in step with the study file (an experiment added
        later may reuse a finished cell)."""
        for cell in cells:
            run = finished.get(cell.cell_id)
            value = ",".join(cell.experiments)
            if run is not None and run.data.tags.get(names.T_EXPERIMENTS) != value:
                self.client.set_tag(run.info.run_id, names.T_EXPERIMENTS, value)

    def start_invocation(self, study: Study, workers: int, num_todo: int) -> str:
        tags = {names.RUN_KIND: names.RUN_KIND_PARENT, names.T_STUDY: study.name,
                names.T_STUDY_FILE: str(study.path), **environment_tags()}
        run = self.client.create_run(self.experiment_id, tags=tags,
                                     run_name=f"{study.name} {time.strftime('%Y-%m-%d %H:%M:%S')}")
        self.parent_run_id = run.info.run_id
        params = {"study": study.name, "data_seed": study.data_seed, "eval_seed": study.eval_seed,
                  "video_trials": study.protocol.video_trials, "n_cells": len(study.cells), "n_todo": num_todo,
                  "workers": workers}
        self._log_batch(self.parent_run_id, params=params)
        self.client.log_text(self.parent_run_id, study.text, names.A_STUDY_FILE)
        return self.parent_run_id

    def end_invocation(self, num_finished: int, num_failed: int, seconds: float) -> None:
        assert self.parent_run_id is not None
        self._log_batch(self.parent_run_id, metrics={"cells_finished": num_finished, "cells_failed": num_failed,
                                                     "wall_seconds": seconds})
        self.client.set_terminated(self.parent_run_id, "FAILED" if num_failed else "FINISHED")

    def log_cell(self, cell: Cell, result: CellResult, run_name: str | None = None) -> str:
        """One child run, spanning the cell's real start and end in its worker (its loss curves as step
        metrics); its status tag is its last write."""
        assert self.parent_run_id is not None, "start_invocation first"
        finished = result.status == names.STATUS_FINISHED
        tags = {
            names.RUN_KIND: names.RUN_KIND_CELL, names.PARENT_RUN_ID: self.parent_run_id,
            names.T_STUDY: self.study_name, names.T_CELL_ID: cell.cell_id,
            names.T_PAIRED_BC_CELL_ID: cell.paired_bc_cell_id, names.T_EXPERIMENTS: ",".join(cell.experiments),
            **environment_tags(), **result.tags,
        }
        if result.error:
            tags[names.T_ERROR] = result.error[:5000]
        start_ms = int(result.started_at * 1000) if result.started_at else None
        end_ms = int(result.ended_at * 1000) if result.ended_at else None
        run = self.client.create_run(self.experiment_id, run_name=run_name or cell.label(), start_time=start_ms,
                                     tags={names.RUN_KIND: names.RUN_KIND_CELL, names.T_CELL_ID: cell.cell_id,
                                           names.PARENT_RUN_ID: self.parent_run_id})
        run_id = run.info.run_id
        self._log_batch(run_id, params=cell_params(cell), metrics=result.metrics, tags=tags, at_ms=end_ms)
        self._log_curves(run_id, result.curves, start_ms, end_ms)
        if result.artifact_dir is not None and Path(result.artifact_dir).is_dir():
            self.client.log_artifacts(run_id, str(result.artifact_dir))
        self.client.set_terminated(run_id, "FINISHED" if finished else "FAILED", end_time=end_ms)
        self.client.set_tag(run_id, names.T_STATUS, result.status)  # last: now the cell counts as done
        return run_id

    def _log_curves(self, run_id: str, curves: Mapping[str, list[tuple[int, float]]], start_ms: int | None,
                    end_ms: int | None) -> None:
        """Loss curves as step metrics, in batches (timestamps spread over the run: the worker does not
        report when each step ran)."""
        from mlflow.entities import Metric

        start_ms = start_ms or int(time.time() * 1000)
        span = max(0, (end_ms or start_ms) - start_ms)
        points = []
        for key, curve in curves.items():
            last = max((step for step, _ in curve), default=1)
            points += [Metric(key, float(loss), start_ms + span * step // last, step) for step, loss in curve]
        for chunk in _chunks(points, _MAX_METRICS):
            self.client.log_batch(run_id, metrics=chunk)

    def _log_batch(self, run_id: str, params: Mapping[str, Any] | None = None,
                   metrics: Mapping[str, float] | None = None, tags: Mapping[str, str] | None = None,
                   at_ms: int | None = None) -> None:
        from mlflow.entities import Metric, Param, RunTag

        now = at_ms or int(time.time() * 1000)
        p = [Param(k, param_value(v)) for k, v in (params or {}).items()]
        m = [Metric(k, float(v), now, 0) for k, v in (metrics or {}).items()]
        t = [RunTag(k, str(v)) for k, v in (tags or {}).items()]
        # One call per batch, within MLflow's per-call limits (a cell fits in one).
        batches = zip_longest(_chunks(p, _MAX_PARAMS), _chunks(t, _MAX_TAGS), _chunks(m, _MAX_METRICS), fillvalue=[])
        for params_chunk, tags_chunk, metrics_chunk in batches:
            self.client.log_batch(run_id, params=params_chunk, tags=tags_chunk, metrics=metrics_chunk)
