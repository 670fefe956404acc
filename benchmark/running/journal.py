"""The one writer of an invocation's record: what the run does becomes its record writes, its `Summary`, its
progress bar and its output lines, here and nowhere else.

    journal = Journal(StudyRecord(uri, study.name), study, out)
    journal.close_stale_runs(); journal.planned(plan); journal.start(plan, workers)   # the invocation opens
    journal.cell_done(cell, result)      # a cell finished, or failed in its worker   (the job nodes' events,
    journal.cell_failed(cell, error)     # a cell failed before or without running     benchmark.planning.jobs)
    journal.shared_done(phase, seconds)  # a dataset or stage product done (seconds None: it failed)
    journal.elsewhere(cell, why)         # a cell another invocation holds (`claim` asks the record)
    journal.end(seconds)                 # or journal.cut_short(): this invocation's runs closed as KILLED

The parent process logs each cell as it finishes, so a killed runner loses at most the cells in flight.
"""

from __future__ import annotations

import contextlib
import shutil
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, TextIO

from benchmark import names
from benchmark.execution.disk import DiskFull, is_disk_full
from benchmark.record.tracking import Heartbeat, StudyRecord
from benchmark.study import identity
from benchmark.study.cell import CellResult, failed
from benchmark.study.design import Cell, Study
from benchmark.study.estimate import format_seconds

if TYPE_CHECKING:
    from benchmark.planning.plan import Plan


@dataclass
class Summary:
    study: str
    finished_before: int
    finished_now: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)  # cell label -> error
    seconds: float = 0.0
    parent_run_id: str = ""
    elsewhere: dict[str, str] = field(default_factory=dict)  # cell label -> the invocation running it
    cell_seconds: list[float] = field(default_factory=list)  # compute, in the worker
    shared_seconds: dict[str, list[float]] = field(default_factory=dict)  # phase -> seconds of each shared job
    log_seconds: list[float] = field(default_factory=list)  # logging, in the parent

    @property
    def ok(self) -> bool:
        return not self.failed

    def text(self) -> str:
        lines = [f"study {self.study}: {self.finished_before + len(self.finished_now)} cells finished "
                 f"({len(self.finished_now)} now, {self.finished_before} before), {len(self.failed)} failed, "
                 f"in {format_seconds(self.seconds)}"]
        lines += [f"  FAILED {label}: {error}" for label, error in self.failed.items()]
        if self.elsewhere:
            lines.append(f"  {len(self.elsewhere)} cell(s) left to another invocation on the same store: "
                         + "; ".join(f"{label} ({why})" for label, why in self.elsewhere.items()))
        return "\n".join(lines)


class Journal:
    """An invocation's record, summary, progress bar and output lines, written as the run's events come."""

    def __init__(self, record: StudyRecord, study: Study, out: TextIO):
        self.record, self.out = record, out
        self.summary = Summary(study.name, finished_before=0)
        self.run_names = identity.run_names(study.cells)
        self.bar: Any = None

    # The invocation

    def close_stale_runs(self) -> int:
        """Close the runs an interrupted invocation left RUNNING; how many."""
        return self.record.close_stale_runs()

    def finished_cells(self) -> dict[str, Any]:
        return self.record.finished_cells()

    def planned(self, plan: Plan) -> None:
        """The plan made: the finished cells' experiments brought up to the study file's."""
        self.record.update_experiments(list(plan.study.cells), plan.finished)
        self.summary.finished_before = plan.finished_of_study()

    def start(self, plan: Plan, workers: int) -> None:
        """The invocation's parent run opened, and its progress bar."""
        from tqdm import tqdm

        self.summary.parent_run_id = self.record.start_invocation(plan.study, workers, len(plan.todo))
        shared_jobs = len(plan.datasets_missing) + len(plan.stages_missing)
        self.bar = tqdm(total=len(plan.todo) + shared_jobs, unit="job", file=sys.stderr, dynamic_ncols=True,
                        disable=not plan.todo, desc=f"{len(plan.todo)} cells + {shared_jobs} shared")

    @contextlib.contextmanager
    def running(self, uri: str) -> Iterator[None]:
        """While the jobs run: the invocation's heartbeat on a shared store; the progress bar closed after."""
        # No heartbeat needed where the store's lock says nobody else is alive (and SQLite prefers one writer).
        heartbeat = contextlib.nullcontext() if self.record.exclusive else Heartbeat(uri, self.summary.parent_run_id)
        try:
            with heartbeat:
                yield
        finally:
            self.bar.close()

    def end(self, seconds: float) -> None:
        summary = self.summary
        summary.seconds = seconds
        self.record.end_invocation(len(summary.finished_now), len(summary.failed), summary.seconds,
                                   summary.shared_seconds)

    def cut_short(self) -> None:
        """The invocation ended by an exception: its runs closed as KILLED (their cells rerun next time)."""
        self.record.close_invocation(self.summary.parent_run_id)

    # The job nodes' events (benchmark.planning.jobs.Events)

    def cell_done(self, cell: Cell, result: CellResult) -> None:
        if result.status != names.STATUS_FINISHED and is_disk_full(result.error):
            raise DiskFull(f"disk full in a worker: {result.error}")  # every job after it would fail alike
        summary, run_name = self.summary, self.run_names[cell.cell_id]
        log_start = time.perf_counter()
        self.record.log_cell(cell, result, run_name)
        summary.log_seconds.append(time.perf_counter() - log_start)
        summary.cell_seconds.append(result.seconds)
        if result.artifact_dir is not None:
            shutil.rmtree(result.artifact_dir, ignore_errors=True)
        if result.status == names.STATUS_FINISHED:
            summary.finished_now.append(cell.cell_id)
        else:
            summary.failed[run_name] = result.error
        self.bar.update(1)
        self.bar.write(_cell_line(run_name, cell, result), file=self.out)
        self.out.flush()  # one line per finished cell, visible at once in a log file too

    def cell_failed(self, cell: Cell, error: str) -> None:
        self.cell_done(cell, failed(cell, error))

    def shared_done(self, phase: str, seconds: float | None) -> None:
        self.bar.update(1)
        if seconds is not None:
            self.summary.shared_seconds.setdefault(phase, []).append(seconds)

    def claim(self, cell: Cell) -> str:
        holder = self.record.claim(cell.cell_id)
        return {"": "", "finished": "finished by another invocation meanwhile"}.get(holder, f"claimed by {holder}")

    def elsewhere(self, cell: Cell, why: str) -> None:
        run_name = self.run_names[cell.cell_id]
        self.summary.elsewhere[run_name] = why
        self.bar.update(1)
        self.bar.write(f"skip   {run_name}: {why}", file=self.out)


def _cell_line(run_name: str, cell: Cell, result: CellResult) -> str:
    m = result.metrics
    if result.status != names.STATUS_FINISHED:
        return f"FAILED {run_name}: {result.error}"
    if cell.kind not in (names.CELL_KIND_AGENT, names.CELL_KIND_POLICY):
        values = ", ".join(f"{k} {v:.3g}" for k, v in m.items())
        return f"done   {run_name}: {values} ({result.seconds:.0f}s)"
    scores = []
    if names.M_N_SUCCESS in m:  # the env reports success
        scores.append(f"success {int(m[names.M_N_SUCCESS])}/{int(m[names.M_N_TRIALS])} = {m[names.M_SUCCESS_RATE]:.2f} "
                      f"[{m[names.M_CI_LOW]:.2f}, {m[names.M_CI_HIGH]:.2f}]")
    if names.M_MEAN_RETURN in m:  # scored by return
        scores.append(f"return {m[names.M_MEAN_RETURN]:.0f} [{m[names.M_RETURN_CI_LOW]:.0f}, "
                      f"{m[names.M_RETURN_CI_HIGH]:.0f}] over {int(m[names.M_N_TRIALS])} episodes")
    train = f"train {m[names.M_TRAIN_SECONDS]:.0f}s, " if names.M_TRAIN_SECONDS in m else ""  # not a policy's
    return f"done   {run_name}: {'; '.join(scores)} ({train}eval {m[names.M_EVAL_SECONDS]:.0f}s)"
