"""Studies through the Ray executor (one Ray instance for the module, `ray.init(num_cpus=2)`): the same
record as the local pool, and a Ray worker killed mid-study costs only its cell."""

from __future__ import annotations

import csv
import io
import os
import shutil
import signal
import threading
import time
from pathlib import Path

import pytest

from baselines import ccil
from benchmark import names
from benchmark.execution.executor import make_executor
from benchmark.record.tracking import StudyRecord
from benchmark.running.invocation import run_study
from benchmark.study.design import load_study
from tests.runner.conftest import MICRO, results_with_dataset, store_uri, write_study

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("ray")]  # one Ray user at a time (tests/conftest.py)


def record_of(results: Path, study: str) -> dict[str, tuple]:
    """cell id -> (successes, trial rows) of every finished cell run."""
    record = StudyRecord(store_uri(results), study, create=False)
    out = {}
    for cell_id, run in record.finished_cells().items():
        rows = None
        if names.M_N_SUCCESS in run.data.metrics:
            with open(record.client.download_artifacts(run.info.run_id, names.A_TRIALS_CSV)) as f:
                rows = [tuple(r.values()) for r in csv.DictReader(f)]
        out[cell_id] = (run.data.metrics.get(names.M_N_SUCCESS), run.data.metrics.get(ccil.M_LOCAL_L_MEAN), rows)
    return out


def test_smoke_through_ray_gives_the_local_pools_record(ray_session, tmp_path_factory):
    study = load_study("smoke")
    local = tmp_path_factory.mktemp("local")
    assert run_study(study, results_dir=local, executor=make_executor("local", workers=2), out=io.StringIO()).ok
    on_ray = tmp_path_factory.mktemp("ray")
    shutil.copytree(local / "datasets", on_ray / "datasets")  # the dataset the local run collected
    summary = run_study(study, results_dir=on_ray, executor=make_executor("ray", workers=2), out=io.StringIO())
    assert summary.ok and len(summary.finished_now) == len(study.cells)
    expected = record_of(local, "smoke")
    assert sorted(expected) == sorted(c.cell_id for c in study.cells)
    assert record_of(on_ray, "smoke") == expected  # same cells, counts and trial rows


def _busy_ray_workers() -> list[int]:
    """Ray worker processes running a job right now (Ray names them after the task while it runs)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if (entry / "cmdline").read_bytes().startswith(b"ray::_run_in_worker"):
                    pids.append(int(entry.name))
            except OSError:
                pass
    return pids


def test_a_killed_ray_worker_costs_only_its_cell(ray_session, tmp_path, small_dataset):
    text = MICRO.split("[[experiment]]")[0].replace('name = "micro"', 'name = "kill"').replace(
        "video_trials = 1", "video_trials = 0").replace("train_steps = 30", "train_steps = 3000", 1) + """
[[experiment]]
name = "agents"
tasks = ["GraspCube"]
methods = ["bc"]
num_demos = [3]
seeds = [0, 1, 2]
"""
    study = load_study(write_study(tmp_path, text, "kill.toml"))
    results = results_with_dataset(tmp_path / "results", small_dataset)
    outcome = {}
    runner = threading.Thread(target=lambda: outcome.setdefault("summary", run_study(
        study, results_dir=results, executor=make_executor("ray", workers=2), out=io.StringIO())))
    runner.start()
    deadline = time.monotonic() + 300
    while not (busy := _busy_ray_workers()) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert busy, "no Ray worker ever ran a cell"
    time.sleep(1.0)
    os.kill(busy[0], signal.SIGKILL)  # a node lost mid-cell
    runner.join(timeout=900)
    summary = outcome["summary"]
    assert len(summary.failed) == 1 and len(summary.finished_now) == 2
    assert "worker lost" in next(iter(summary.failed.values()))
    again = run_study(study, results_dir=results, executor=make_executor("ray", workers=2), out=io.StringIO())
    assert again.ok and len(again.finished_now) == 1  # the rerun redoes that cell only
    finished = StudyRecord(store_uri(results), "kill", create=False).finished_cells()
    assert sorted(finished) == sorted(c.cell_id for c in study.cells)
