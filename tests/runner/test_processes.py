"""Dying and signalled processes lose nothing and leave nothing behind: real `benchmark run` processes,
real spawned workers, real signals, a real SQLite store."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from benchmark import names
from benchmark.record.tracking import StudyRecord
from tests.runner.conftest import MICRO, results_with_dataset, store_uri, write_study

ROOT = Path(__file__).resolve().parents[2]
NOVIDEO = MICRO.replace("video_trials = 1", "video_trials = 0")


def _stat(pid: str) -> list[str] | None:
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return text[text.rindex(")") + 2:].split()  # fields after "pid (comm)": state, ppid, pgrp, session, ...


def session_pids(sid: int) -> list[int]:
    """Live (not zombie) processes of a session."""
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit() and (fields := _stat(entry)) and int(fields[3]) == sid and fields[0] != "Z":
            out.append(int(entry))
    return out


def spawn_workers(parent: int) -> list[int]:
    """The multiprocessing workers a runner has spawned, oldest first."""
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit() and (fields := _stat(entry)) and int(fields[1]) == parent:
            try:
                if b"spawn_main" in Path(f"/proc/{entry}/cmdline").read_bytes():
                    found.append(int(entry))
            except OSError:
                pass
    return sorted(found, key=lambda pid: (int((_stat(str(pid)) or ["0"] * 22)[19]), pid))  # by start time


def start_run(study: Path, results: Path, workers: int = 1) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "benchmark", "run", str(study), "--workers", str(workers),
           "--results-dir", str(results)]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})


def wait_for(condition, timeout: float, every: float = 0.01):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if value := condition():
            return value
        time.sleep(every)
    return None


def assert_session_gone(proc: subprocess.Popen, timeout: float = 30) -> None:
    proc.wait(timeout=120)
    left = wait_for(lambda: not session_pids(proc.pid), timeout, every=0.2)
    if not left:
        survivors = session_pids(proc.pid)
        for pid in survivors:  # do not leak them into the rest of the test session
            os.kill(pid, signal.SIGKILL)
        pytest.fail(f"processes left behind by the killed runner: {survivors}")


def runs_by_status(results: Path, study: str = "micro") -> dict[str, list]:
    from mlflow.tracking import MlflowClient

    record = StudyRecord(store_uri(results), study, create=False)
    out: dict[str, list] = {}
    for run in MlflowClient(store_uri(results)).search_runs([record.experiment_id]):
        out.setdefault(run.info.status, []).append(run)
    return out


@pytest.fixture
def micro(tmp_path, small_dataset) -> tuple[Path, Path]:
    return write_study(tmp_path, NOVIDEO, "micro.toml"), results_with_dataset(tmp_path / "results", small_dataset)


def test_sigkill_as_the_pool_starts_leaves_no_process(micro):
    """SIGKILL of the runner at the moment its first worker is spawned, before the worker has run a line
    of its own: the worker (and multiprocessing's resource tracker) must not outlive it."""
    study, results = micro
    for delay in (0.0, 0.2):
        proc = start_run(study, results)
        worker = wait_for(lambda p=proc: spawn_workers(p.pid), timeout=120)
        assert worker, proc.communicate()
        time.sleep(delay)
        os.kill(proc.pid, signal.SIGKILL)
        assert_session_gone(proc)


def test_sigterm_is_ctrl_c(micro):
    """SIGTERM: the parent run closed as KILLED, workers stopped, exit 143 with one line."""
    study, results = micro
    proc = start_run(study, results)
    assert wait_for(lambda: spawn_workers(proc.pid), timeout=120)
    time.sleep(1.0)  # the worker is under way
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert err.strip().splitlines()[-1] == "terminated (SIGTERM)", err
    assert_session_gone(proc)
    runs = runs_by_status(results)
    assert "RUNNING" not in runs, {k: len(v) for k, v in runs.items()}
    parents = [r for r in runs["KILLED"] if r.data.tags.get(names.RUN_KIND) == names.RUN_KIND_PARENT]
    assert len(parents) == 1


@pytest.mark.slow
def test_killing_one_worker_fails_only_its_cell(tmp_path, small_dataset):
    """Two jobs in flight on two workers, the dynamics model (made long here) and the BC cell; SIGKILL the
    first-spawned worker: only what depends on its job fails, the job beside it finishes. Which of the two
    jobs the first worker took depends on start-up order (under load either), so both outcomes are checked."""
    study = write_study(tmp_path, NOVIDEO.replace("dynamics_steps = 30", "dynamics_steps = 3000"), "micro.toml")
    results = results_with_dataset(tmp_path / "results", small_dataset)
    proc = start_run(study, results, workers=2)
    workers = wait_for(lambda: len(found := spawn_workers(proc.pid)) == 2 and found, timeout=240)
    assert workers, proc.communicate()
    time.sleep(1.0)
    os.kill(workers[0], signal.SIGKILL)
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 1, out + err
    failed = [line for line in out.splitlines() if line.startswith("  FAILED")]
    assert failed and all("WorkerLost" in f and "killed by signal 9" in f for f in failed), out
    assert "BrokenProcessPool" not in out
    runs = runs_by_status(results)
    finished = [r for r in runs["FINISHED"] if r.data.tags.get(names.T_STATUS) == names.STATUS_FINISHED]
    assert "RUNNING" not in runs
    if any("FAILED GraspCube bc demos=3 seed=0" in f for f in failed):  # the BC cell's worker: it alone fails
        assert len(failed) == 1 and "done   GraspCube ccil demos=3 seed=0" in out, out
        assert len(finished) == 2  # the CCIL cell and the dynamics cell, both on the model that was not lost
    else:  # the dynamics model's worker: the two cells that need the model fail, BC finishes
        assert len(failed) == 2 and "done   GraspCube bc demos=3 seed=0" in out, out
        assert len(finished) == 1


GROUP = """
name = "grouped"
data_seed = 0
eval_seed = 3

[protocol]
video_trials = 0

[hyperparameters.bc]
train_steps = 1500
hidden_sizes = [16]

[[experiment]]
name = "agents"
tasks = ["GraspCube"]
methods = ["bc"]
num_demos = [2, 3]
seeds = [0]
"""


@pytest.mark.slow  # three spawned workers' start-up (about a minute idle, more under load)
def test_a_dead_worker_of_a_training_group_fails_only_its_own_cell(tmp_path, small_dataset):
    """One worker trains both cells together; SIGKILL it: each cell is trained again alone. SIGKILL the worker
    of the first of those: that cell fails, the other finishes, with the very numbers it gets grouped (a
    clean run in this process)."""
    from benchmark.execution.executor import SerialExecutor
    from benchmark.running.invocation import run_study
    from benchmark.study.design import load_study

    study = write_study(tmp_path, GROUP, "grouped.toml")  # bc at 2 and 3 demos: one group on one worker
    results = results_with_dataset(tmp_path / "results", small_dataset)
    proc = start_run(study, results, workers=1)
    killed = []
    for _ in range(2):  # the group's worker, then the worker of the first cell alone
        worker = wait_for(lambda: [w for w in spawn_workers(proc.pid) if w not in killed], timeout=240)
        assert worker, proc.communicate()
        time.sleep(1.0)  # under way: a worker takes seconds to import torch before it trains
        os.kill(worker[0], signal.SIGKILL)
        killed.append(worker[0])
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 1, out + err
    assert "2 cells trained together: lost (WorkerLost" in out and "each cell trained again alone" in out, out
    failed = [line for line in out.splitlines() if line.startswith("FAILED") or line.startswith("  FAILED")]
    done = [line for line in out.splitlines() if line.startswith("done   ")]
    assert len(done) == 1 and len(failed) >= 1 and all("WorkerLost" in f for f in failed), out
    runs = runs_by_status(results, "grouped")
    assert "RUNNING" not in runs
    finished = {r.data.tags[names.T_CELL_ID]: r for r in runs["FINISHED"]
                if r.data.tags.get(names.T_STATUS) == names.STATUS_FINISHED}
    assert len(finished) == 1
    (cell_id, alone), = finished.items()
    assert alone.data.metrics[names.M_TRAIN_GROUP_SIZE] == 1.0  # retrained alone

    clean = tmp_path / "clean"  # the same study, both cells trained together in this process
    summary = run_study(load_study(study), results_dir=results_with_dataset(clean, small_dataset),
                        executor=SerialExecutor())
    assert summary.ok
    grouped = StudyRecord(store_uri(clean), "grouped", create=False).finished_cells()[cell_id]
    assert grouped.data.metrics[names.M_TRAIN_GROUP_SIZE] == 2.0
    for metric in (names.M_N_SUCCESS, "final_train_loss"):
        assert alone.data.metrics[metric] == grouped.data.metrics[metric], metric  # the same bits

