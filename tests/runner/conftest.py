"""Shared fixtures of the runner tests: a micro study, a small real dataset, real SQLite stores."""

from __future__ import annotations

import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from benchmark.record.tracking import default_tracking_uri
from benchmark.study.design import load_study
from tasks import integrity
from tasks.errors import InputError

ROOT = Path(__file__).resolve().parents[2]

TASK = "GraspCube"
DATASET_DEMOS = 6  # a small real dataset; the micro study cuts at most this many demos from it

# A study that runs in seconds per invocation: BC, CCIL (its shared dynamics model) and a dynamics-only
# cell, tiny networks. (NoiseBC takes BC's code path in the runner; the smoke study runs all three.)
MICRO = """
name = "micro"
description = "runner tests"
data_seed = 0
eval_seed = 3

[protocol]
video_trials = 1

[hyperparameters.bc]
train_steps = 30
hidden_sizes = [16]
[hyperparameters.ccil]
train_steps = 30
hidden_sizes = [16]
dynamics_steps = 30
dynamics_hidden_sizes = [16]
lipschitz = 5.0
quantile = 0.5

[[experiment]]
name = "agents"
tasks = ["GraspCube"]
methods = ["bc", "ccil"]
num_demos = [3]
seeds = [0]

[[experiment]]
name = "local_lipschitz"
kind = "dynamics"
tasks = ["GraspCube"]
num_demos = [3]
seeds = [0]
"""


# Each kind of bad file, with a fragment its error message must contain (the field, the allowed values).
INVALID = {
    "typo_top": (MICRO.replace("eval_seed = 3", "eval_sed = 3"), ["eval_sed", "allowed", "eval_seed"]),
    "typo_experiment": (MICRO.replace("seeds = [0]", "seed = [0]", 1), ["seed", "allowed", "seeds"]),
    "typo_hyperparameter": (MICRO.replace("lipschitz = 5.0", "lipshitz = 5.0"), ["lipshitz", "lipschitz"]),
    "unknown_task": (MICRO.replace('tasks = ["GraspCube"]', 'tasks = ["GraspCubes"]', 1),
                     ["tasks", "GraspCubes", "GraspCube"]),
    "unknown_method": (MICRO.replace('"ccil"]', '"cil"]'), ["methods", "cil", "noise_bc"]),
    "empty_grid": (MICRO + '\n[grid.ccil]\nquantile = []\n', ["grid.ccil.quantile", "empty"]),
    "out_of_range": (MICRO.replace("quantile = 0.5", "quantile = 1.5"), ["quantile", "1.5"]),
    "too_many_demos": (MICRO.replace("num_demos = [3]", "num_demos = [501]", 1), ["num_demos", "501", "1..500"]),
    "negative_seed": (MICRO.replace("seeds = [0]", "seeds = [-1]", 1), ["seeds", "-1", ">= 0"]),
    "bad_kind": (MICRO.replace('kind = "dynamics"', 'kind = "dynamic"'), ["kind", "dynamic", "agent"]),
    "grid_for_absent_method": (MICRO + '\n[experiment.grid.noise_bc]\nnoise_std = [0.1, 0.2]\n',
                               ["grid.noise_bc", "not one of this experiment's methods"]),
    "no_experiment": ('name = "x"\n', ["experiment", "missing"]),
    "not_toml": (MICRO.replace("[protocol]", "[protocol"), ["not valid TOML"]),
    # Tables of a method no experiment uses are validated too.
    "unused_method_nan": (MICRO + "\n[hyperparameters.noise_bc]\nnoise_std = nan\n",
                          ["hyperparameters.noise_bc", "noise_std", "nan"]),
    "unused_method_negative": (MICRO + "\n[hyperparameters.noise_bc]\nnoise_std = -1\n",
                               ["hyperparameters.noise_bc", "noise_std", "-1"]),
    "unused_method_string": (MICRO + '\n[hyperparameters.noise_bc]\nnoise_std = "abc"\n',
                             ["hyperparameters.noise_bc", "noise_std", "abc"]),
    "unused_method_grid": (MICRO + "\n[grid.noise_bc]\nnoise_std = [0.1, -1.0]\n", ["grid.noise_bc", "noise_std"]),
}


@pytest.fixture(autouse=True)
def _embedded_store_only(monkeypatch: pytest.MonkeyPatch) -> None:
    """The tests choose their store by --results-dir; a user's MLFLOW_TRACKING_URI must not leak in."""
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)


@pytest.fixture(scope="module")
def ray_session():
    """One Ray instance for the module (its start-up is the heavy part)."""
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="WARNING")
    yield ray
    ray.shutdown()


def write_study(directory: Path, text: str, name: str = "study.toml") -> Path:
    path = directory / name
    path.write_text(textwrap.dedent(text))
    return path


def assert_study_refused(path: Path, fragments: tuple[str, ...] | list[str]) -> None:
    """Loading the study at `path` fails before any work with a message naming the file and each fragment."""
    with pytest.raises(InputError) as info:
        load_study(path)
    message = str(info.value)
    assert str(path) in message
    for fragment in fragments:
        assert fragment in message, (fragment, message)


@pytest.fixture(scope="session")
def small_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real GraspCube dataset of a few demos, collected once per session by the scripted expert."""
    from tasks.datasets import dataset_path, make_dataset

    root = tmp_path_factory.mktemp("dataset")
    path = dataset_path(TASK, 0, root)
    path.parent.mkdir(parents=True)
    make_dataset(TASK, DATASET_DEMOS, 0, path)
    return path


def results_with_dataset(results_dir: Path, dataset: Path) -> Path:
    """A fresh results dir whose dataset cache already holds the small dataset (so nothing collects 500)."""
    from tasks.datasets import dataset_path

    target = dataset_path(TASK, 0, results_dir)
    target.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(dataset, target)
    shutil.copyfile(integrity.digest_path(dataset), integrity.digest_path(target))
    return results_dir


def store_uri(results_dir: Path) -> str:
    return default_tracking_uri(results_dir)


@pytest.fixture(scope="session")
def smoke_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, subprocess.CompletedProcess]:
    """The shipped `smoke` study run once per session, exactly as a user runs it: (its results dir, the
    finished `benchmark run` process)."""
    results = tmp_path_factory.mktemp("smoke")
    cmd = [sys.executable, "-m", "benchmark", "run", "smoke", "--workers", "2", "--results-dir", str(results)]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    return results, done
