"""The example plugin package (examples/ccil_bench_ensemble, installed beside the harness as tox does): its
method and data source are found by entry points in the driver and in spawned pool workers, and a tiny
study with them runs end to end: train, evaluate, record, report (with the plugin's figure, its method in a
colour of its own). No line of the harness names them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from benchmark import names
from benchmark.record.tracking import StudyRecord
from benchmark.study.design import load_study
from tasks.errors import InputError
from tests.runner.conftest import store_uri, write_study

PLUGIN = "examples/ccil_bench_ensemble"

try:
    from ccil_bench_ensemble import ensemble, figures, npz_source
except ImportError:  # the test environment must have it (tox installs it): say how, do not skip
    pytest.fail(f"the example plugin is not installed: pip install -e {PLUGIN}", pytrace=False)

STUDY = """
name = "plugin"
description = "the example plugin: a BC ensemble beside BC, on demos from an .npz file"
data_seed = 0
eval_seed = 0

[data]
source = "npz"
path = "{path}"

[protocol]
video_trials = 0

[hyperparameters.bc]
train_steps = 30
hidden_sizes = [16]
[hyperparameters.bc_ensemble]
train_steps = 30
hidden_sizes = [16]
members = 2

[[experiment]]
name = "ensemble"
tasks = ["GraspCube"]
methods = ["bc", "bc_ensemble"]
num_demos = [3]
seeds = [0]
"""


def npz_demos(dataset: Path, out: Path) -> Path:
    """The project's expert demos written in the plugin's format (what another tool would hand over)."""
    from tasks.datasets import load_demos

    demos = load_demos(dataset)
    cut = [np.flatnonzero(demos.demo_index == k) for k in range(demos.num_demos)]
    return npz_source.write(out, [demos.obs[i] for i in cut], [demos.actions[i] for i in cut],
                            [demos.next_obs[i] for i in cut])


def test_the_plugin_s_entries_are_registered_by_their_package():
    from baselines.registry import METHODS, get_method, shipped_method_names
    from reports.figures import FIGURES
    from reports.general_figures import method_color
    from tasks.sources import SOURCES, file_source

    assert get_method("bc_ensemble") is ensemble.METHOD and file_source("npz") is npz_source.SOURCE
    assert FIGURES["ensemble_spread"] is figures.FIGURE and "ensemble_spread" not in FIGURES.shipped()
    assert list(FIGURES)[-1] == "ensemble_spread"  # after the paper's eight, numbered 9 where drawn
    shipped_colors = {method_color(m) for m in shipped_method_names()}
    assert method_color("bc_ensemble") not in shipped_colors and len(shipped_colors) == 3
    assert "bc_ensemble" not in shipped_method_names()  # not the harness's own: the golden record skips it
    assert "ccil-bench-ensemble" in METHODS.describe("bc_ensemble")
    assert "npz" in SOURCES


def test_a_tiny_study_with_the_plugin_end_to_end(tmp_path: Path, small_dataset: Path):
    """Through the Python API (the command line's `run --report` is the smoke study's test)."""
    import benchmark

    data = npz_demos(small_dataset, tmp_path / "demos.npz")
    study_file = write_study(tmp_path, STUDY.format(path=data), "plugin.toml")
    study = load_study(study_file)
    assert {c.method for c in study.cells} == {"bc", "bc_ensemble"}
    assert all(c.data["source"] == "npz" for c in study.cells)
    results = tmp_path / "results"
    # spawned pool workers resolve the plugin's method and source by name, as the driver does
    summary = benchmark.run_study(study_file, results_dir=results, workers=2)
    assert summary.ok
    runs = StudyRecord(store_uri(results), "plugin", create=False).finished_cells()
    assert sorted(runs) == sorted(c.cell_id for c in study.cells)
    by_method = {r.data.params[names.P_METHOD]: r for r in runs.values()}
    ens = by_method["bc_ensemble"]
    assert ens.data.params[ensemble.P_MEMBERS] == "2" and ens.data.tags[names.T_DATA_SOURCE] == "npz"
    assert ens.data.metrics[ensemble.M_SPREAD] > 0  # two members from two seeds disagree somewhat
    assert ens.data.metrics[names.M_N_TRIALS] == 48

    record = benchmark.read_record("plugin", results_dir=results)
    assert sorted(record.agents[names.P_METHOD]) == ["bc", "bc_ensemble"]
    assert record.trials.groupby(names.T_CELL_ID).size().eq(48).all()
    pdf = benchmark.build_report("plugin", results_dir=results)
    from pypdf import PdfReader

    report = " ".join(page.extract_text() for page in PdfReader(pdf).pages)
    assert "bc_ensemble" in report and "BC" in report  # the plugin's agents are in the report's tables
    assert "9. Ensemble spread against success" in report  # the plugin's figure, drawn
    assert (pdf.with_name(pdf.stem + "_figures") / "ensemble_spread.png").is_file()

    # the record's policy file is the plugin's own format, evaluated again through its factory
    from mlflow.tracking import MlflowClient

    policy = Path(MlflowClient(store_uri(results)).download_artifacts(ens.info.run_id, names.A_POLICY,
                                                                      str(tmp_path)))
    again = benchmark.evaluate("ccil_bench_ensemble.ensemble:load_policy", "GraspCube", policy_file=policy)
    assert again.n_success == ens.data.metrics[names.M_N_SUCCESS]  # the same 48 trials


def test_a_bad_npz_is_one_line(tmp_path: Path):
    from tasks.registry import get_task
    from tasks.sources import resolve

    bad = tmp_path / "bad.npz"
    np.savez(bad, observations=np.zeros((4, 15), np.float32), actions=np.zeros((4, 8), np.float32))
    with pytest.raises(InputError, match="bad.npz: no episode_index array"):
        resolve("npz", str(bad), get_task("GraspCube"))
    np.savez(bad, observations=np.zeros((4, 15)), actions=np.array([object()] * 4), episode_index=np.zeros(4))
    with pytest.raises(InputError, match="bad.npz: not a readable .npz of numeric arrays"):
        resolve("npz", str(bad), get_task("GraspCube"))


@pytest.mark.slow
@pytest.mark.xdist_group("ray")  # one Ray user at a time (tests/conftest.py)
def test_ray_workers_resolve_the_plugin_by_name(tmp_path: Path, small_dataset: Path):
    ray = pytest.importorskip("ray")
    from benchmark.execution.executor import make_executor
    from benchmark.running.invocation import run_study

    data = npz_demos(small_dataset, tmp_path / "demos.npz")
    study = load_study(write_study(tmp_path, STUDY.format(path=data), "plugin.toml"))
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="WARNING")
    try:
        summary = run_study(study, results_dir=tmp_path / "results", executor=make_executor("ray", workers=2))
    finally:
        ray.shutdown()
    assert summary.ok and len(summary.finished_now) == len(study.cells)
    runs = StudyRecord(store_uri(tmp_path / "results"), "plugin", create=False).finished_cells()
    assert {r.data.params[names.P_METHOD] for r in runs.values()} == {"bc", "bc_ensemble"}
