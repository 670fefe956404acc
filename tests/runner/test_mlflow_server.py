"""A real `mlflow server` on 127.0.0.1 as the tracking URI: a study run and its report through it, and
two drivers on one study against it giving one finished run per cell."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from benchmark import names
from benchmark.cli import main
from benchmark.record.tracking import StudyRecord
from benchmark.study.design import load_study
from tests.runner.conftest import MICRO, results_with_dataset, write_study
from tests.runner.mlflow_server import mlflow_server

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with mlflow_server(tmp_path_factory.mktemp("server")) as uri:
        yield uri


def finished_per_cell(uri: str, study: str) -> dict[str, int]:
    counts: dict[str, int] = {}
    for run in StudyRecord(uri, study, create=False).cell_runs():
        if run.data.tags.get(names.T_STATUS) == names.STATUS_FINISHED:
            counts[run.data.tags[names.T_CELL_ID]] = counts.get(run.data.tags[names.T_CELL_ID], 0) + 1
    return counts


def test_study_and_report_through_a_server(server, tmp_path, small_dataset, monkeypatch):
    path = write_study(tmp_path, MICRO.replace('name = "micro"', 'name = "served"'), "served.toml")
    results = results_with_dataset(tmp_path / "results", small_dataset)
    assert main(["run", str(path), "--workers", "2", "--results-dir", str(results), "--tracking-uri", server]) == 0
    study = load_study(path)
    assert finished_per_cell(server, "served") == {c.cell_id: 1 for c in study.cells}
    assert not (results / "mlflow.db").exists()  # everything went to the server
    record = StudyRecord(server, "served", create=False)
    run = next(r for r in record.finished_cells().values() if names.M_N_SUCCESS in r.data.metrics)
    assert names.A_TRIALS_CSV in {a.path for a in record.client.list_artifacts(run.info.run_id)}
    out = tmp_path / "served.pdf"
    assert main(["report", "served", "--tracking-uri", server, "--out", str(out)]) == 0
    assert out.read_bytes().startswith(b"%PDF")


def test_two_drivers_on_one_study_give_one_finished_run_per_cell(server, tmp_path, small_dataset):
    text = MICRO.replace('name = "micro"', 'name = "shared"').replace("video_trials = 1", "video_trials = 0")
    text = text.replace('seeds = [0]', 'seeds = [0, 1, 2]', 1)
    path = write_study(tmp_path, text, "shared.toml")
    drivers = []
    for i in range(2):  # each driver its own results dir (its own disk): only the server is shared
        results = results_with_dataset(tmp_path / f"driver{i}", small_dataset)
        cmd = [sys.executable, "-m", "benchmark", "run", str(path), "--workers", "1", "--results-dir", str(results),
               "--tracking-uri", server]
        drivers.append(subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                                        env={**os.environ, "PYTHONUNBUFFERED": "1"}))
    outputs = [d.communicate(timeout=1200)[0] for d in drivers]
    assert [d.returncode for d in drivers] == [0, 0], outputs
    study = load_study(path)
    assert finished_per_cell(server, "shared") == {c.cell_id: 1 for c in study.cells}
    done = [o.count("\ndone ") + o.startswith("done ") for o in outputs]
    assert sum(done) == len(study.cells)  # the two split the study
