"""Run a study: plan the shared work, run what is not finished yet, log every cell to MLflow.

    summary = run_study(study, workers=2)              # datasets -> stage products -> cells

The plan's job graph (`benchmark.planning`) runs on any executor through `benchmark.execution.scheduler`: a job
is handed in as soon as what it needs is done (a CCIL cell when its dynamics model is trained, BC cells at once),
files travel by value (`benchmark.execution.byvalue`), and a cell another driver on the same tracking server has
claimed is left to it. A failed dataset or product fails only the cells that depend on it. Every outcome is
written to the record by the invocation's `Journal` (benchmark.running.journal), as each job finishes.
"""

from __future__ import annotations

import shutil
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from benchmark import names
from benchmark.execution.byvalue import run_by_value
from benchmark.execution.disk import DiskFull, Reserve, disk_full_line, free_space, is_disk_full
from benchmark.execution.executor import Executor, LocalPool
from benchmark.execution.scheduler import schedule
from benchmark.planning.jobs import job_graph
from benchmark.planning.plan import Plan, plan_study
from benchmark.record.tracking import StoreLock, StudyRecord, resolve_tracking_uri, sqlite_path
from benchmark.running.journal import Journal, Summary
from benchmark.running.signals import signals_as_interrupt
from benchmark.study.design import Cell, Study
from tasks import integrity
from tasks.errors import InputError


def run_study(study: Study, *, workers: int | None = None, tracking_uri: str | None = None,
              results_dir: Path = Path("results"), executor: Executor | None = None,
              out: TextIO | None = None) -> Summary:
    """Run every unfinished cell of the study and log it; returns what happened. However it ends (Ctrl-C,
    SIGTERM, a full disk), no run of this invocation is left RUNNING and no worker outlives it."""
    out = out or sys.stdout

    start = time.perf_counter()
    results_dir = Path(results_dir).resolve()
    uri = resolve_tracking_uri(tracking_uri, results_dir)
    executor = executor or LocalPool(workers)
    db = sqlite_path(uri)
    with signals_as_interrupt(), StoreLock(uri), Reserve(db.parent if db else None) as reserve, executor:
        # The embedded store's lock is held: no other invocation can be alive. A server has no lock: other
        # drivers may be running this study, and cells are claimed through the store (StudyRecord.claim).
        journal = Journal(StudyRecord(uri, study.name, exclusive=db is not None), study, out)
        try:
            _run_invocation(study, journal, uri, results_dir, executor, out)
        except BaseException as exc:
            _close_after_failure(exc, journal, reserve, executor, results_dir)
            raise
        journal.end(time.perf_counter() - start)
    print(journal.summary.text(), file=out)
    return journal.summary


@dataclass
class Invocation:
    """What the job nodes of one invocation act on while it runs (`benchmark.planning.jobs.RunContext`)."""

    events: Journal
    executor: Executor
    results_dir: Path
    out: TextIO
    datasets: dict[tuple[str, int], Path] = field(default_factory=dict)
    products: dict[str, Path] = field(default_factory=dict)
    lost: dict[str, str] = field(default_factory=dict)

    def say(self, line: str) -> None:
        print(line, file=self.out, flush=True)

    def share(self, path: Path, extras: Sequence[Path] = ()) -> Any:
        return self.executor.share(path, extras)


def _run_invocation(study: Study, journal: Journal, uri: str, results_dir: Path, executor: Executor,
                    out: TextIO) -> None:
    stale = journal.close_stale_runs()
    plan = plan_study(study, results_dir, journal.finished_cells(), executor.workers)
    _check_simulator(plan.todo)
    journal.planned(plan)
    print(plan.describe(executor.workers).splitlines()[0] + f" on {executor.workers} worker(s)"
          + (f"; closed {stale} stale run(s) of an interrupted invocation" if stale else ""), file=out)
    for line in plan.damage_lines():
        print(line, file=out, flush=True)
    for path in plan.damaged:
        integrity.remove(path)  # the jobs below rebuild it
    journal.start(plan, executor.workers)
    with journal.running(uri):
        _execute(plan, Invocation(journal, executor, results_dir, out))


def _execute(plan: Plan, invocation: Invocation) -> None:
    """Every job as soon as what it needs is done, on any executor; each node's outcome is its own
    (`benchmark.planning.jobs.JobNode`)."""
    schedule(invocation.executor, run_by_value, job_graph(plan, invocation),
             on_done=lambda node, returned: node.payload.on_done(invocation, returned),
             on_failed=lambda node, error: node.payload.on_failed(invocation, error),
             admit=lambda node: node.payload.admit(invocation),
             on_refused=lambda node, why: node.payload.on_refused(invocation, why))


def _check_simulator(todo: list[Cell]) -> None:
    """Refuse, before any work, cells to run whose MuJoCo is not this environment's (protocol.simulator_problem)."""
    from benchmark.study.protocol import simulator_problem

    for mujoco in sorted({c.mujoco for c in todo if c.kind in (names.CELL_KIND_AGENT, names.CELL_KIND_POLICY)}):
        problem = simulator_problem(mujoco)
        if problem:
            experiments = sorted({e for c in todo if c.mujoco == mujoco for e in c.experiments})
            raise InputError(f"experiment(s) {', '.join(experiments)}: {problem}; `run --experiment NAME` runs "
                             "the others")


def _close_after_failure(exc: BaseException, journal: Journal, reserve: Reserve, executor: Executor,
                         results_dir: Path) -> None:
    """An invocation cut short (Ctrl-C, a signal, a full disk, a bug): stop the workers, free the reserve
    and the cells' temporary files, close this invocation's runs as KILLED (their cells rerun next time).
    A full disk becomes one `DiskFull` line."""
    executor.cancel_pending()
    reserve.release()
    shutil.rmtree(Path(results_dir) / "tmp" / "cells", ignore_errors=True)
    disk_full = is_disk_full(exc) and not isinstance(exc, KeyboardInterrupt)
    try:
        journal.cut_short()
    except Exception as close_exc:
        if disk_full or is_disk_full(close_exc):
            raise DiskFull(f"disk full ({free_space(results_dir)}), and this invocation's runs could not be "
                           "closed: the next run closes them; free space and run again") from None
        raise
    if disk_full:
        what = exc.strerror if isinstance(exc, DiskFull) else f"disk full: {disk_full_line(exc)}"
        raise DiskFull(f"{what} ({free_space(results_dir)}); this invocation's runs are closed as KILLED and "
                       "nothing finished is lost: free space and run again") from None
