"""An experiment that names its MuJoCo (`mujoco = "2.3.7"`: the CCIL authors' data come from MuJoCo 2.x): its
cells have ids of their own, pair among themselves, and run only where that version is installed
(`tox -e mujoco2`); elsewhere the run refuses them before any work, and the rest of the study runs."""

from __future__ import annotations

import json
import pickle
from importlib.metadata import version
from pathlib import Path

import numpy as np
import pytest

from benchmark.record.transfer import _config_cell_id
from benchmark.running.invocation import run_study
from benchmark.study.design import load_study
from benchmark.study.protocol import simulator_problem
from tasks.errors import InputError

STUDY = """
name = "pinned"
[data]
source = "ccil_pickle"
path = "{path}"
[protocol]
video_trials = 0
[hyperparameters.bc]
train_steps = 5
hidden_sizes = [8]
[hyperparameters.noise_bc]
train_steps = 5
hidden_sizes = [8]
[[experiment]]
name = "here"
tasks = ["Hopper-v5"]
methods = ["bc", "noise_bc"]
num_demos = [3]
seeds = [0]
[[experiment]]
name = "old_mujoco"
tasks = ["Hopper-v5"]
methods = ["bc", "noise_bc"]
num_demos = [3]
seeds = [0]
mujoco = "{mujoco}"
"""


def _study(tmp_path: Path, mujoco: str = "2.3.7") -> Path:
    rng = np.random.default_rng(0)
    data = [{"observations": rng.normal(size=(6, 11)).astype(np.float32),
             "actions": rng.uniform(-1, 1, (6, 3)).astype(np.float32)} for _ in range(3)]
    (tmp_path / "hopper.pkl").write_bytes(pickle.dumps(data))
    path = tmp_path / "pinned.toml"
    path.write_text(STUDY.format(path=tmp_path / "hopper.pkl", mujoco=mujoco))
    return path


def test_pinned_cells_are_cells_of_their_own(tmp_path: Path) -> None:
    study = load_study(_study(tmp_path))
    here = [c for c in study.cells if c.experiments == ("here",)]
    pinned = [c for c in study.cells if c.experiments == ("old_mujoco",)]
    assert {c.mujoco for c in here} == {""} and {c.mujoco for c in pinned} == {"2.3.7"}
    assert {c.cell_id for c in here}.isdisjoint(c.cell_id for c in pinned)
    by_id = {c.cell_id: c for c in study.cells}
    for c in study.cells:
        if c.method == "noise_bc":
            assert by_id[c.paired_bc_cell_id].mujoco == c.mujoco
        assert _config_cell_id(tmp_path, json.loads(json.dumps(c.resolved()))) == c.cell_id
    assert "mujoco" not in here[0].resolved() and pinned[0].resolved()["mujoco"] == "2.3.7"
    with pytest.raises(InputError, match=r"experiment 'old_mujoco'.mujoco: got '2.3'; allowed"):
        load_study(_study(tmp_path, mujoco="2.3"))


def test_a_run_refuses_cells_of_another_mujoco_before_any_work(tmp_path: Path) -> None:
    installed = version("mujoco")
    assert simulator_problem("") == "" and simulator_problem(installed) == ""
    assert "tox -e mujoco2" in simulator_problem("2.3.7")
    study = load_study(_study(tmp_path))
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    with pytest.raises(InputError, match="old_mujoco: its agents are evaluated in mujoco 2.3.7, this environment"):
        run_study(study, workers=1, tracking_uri=uri, results_dir=tmp_path / "results")
    summary = run_study(study.select(["here"]), workers=1, tracking_uri=uri, results_dir=tmp_path / "results")
    assert len(summary.finished_now) == 2 and not summary.failed
