"""Studies on a fixed data file: [data] and --data, the file's digest in the cell id, the run's record."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from benchmark import names
from benchmark.cli import main
from benchmark.record.tracking import StudyRecord
from benchmark.study.design import load_study
from tasks.datasets import load_demos
from tasks.errors import InputError
from tasks.sources import digest
from tests.runner.conftest import MICRO, store_uri, write_study

AGENTS_ONLY = MICRO[:MICRO.index('[[experiment]]\nname = "local_lipschitz"')].replace(
    'methods = ["bc", "ccil"]', 'methods = ["bc"]').replace("video_trials = 1", "video_trials = 0")
DATA = '\n[data]\nsource = "ccil_pickle"\npath = "{path}"\npath_env = "CORE_TEST_DATA"\nwhere = "a test file"\n'


def reference_pickle(path, demos, scale=1.0):
    """The small expert dataset in CCIL's reference format (as many observations as actions)."""
    trajs = [{"observations": demos.obs[demos.demo_index == k] * scale, "actions": demos.actions[demos.demo_index == k]}
             for k in range(demos.num_demos)]
    path.write_bytes(pickle.dumps(trajs))
    return path


def study_with_data(directory, path, text=AGENTS_ONLY):
    return write_study(directory, text.replace("[protocol]", DATA.format(path=path) + "\n[protocol]"), "data.toml")


def test_file_digest_and_source_are_in_the_cell_id(tmp_path, small_dataset):
    demos = load_demos(small_dataset)
    a = reference_pickle(tmp_path / "a.pkl", demos)
    expert_ids = [c.cell_id for c in load_study(write_study(tmp_path, AGENTS_ONLY, "expert.toml")).cells]
    on_a = load_study(study_with_data(tmp_path, a))
    assert [c.data["sha256"] for c in on_a.cells] == [digest(a)] and on_a.datasets() == []
    assert [c.cell_id for c in on_a.cells] != expert_ids
    moved = tmp_path / "moved.pkl"
    moved.write_bytes(a.read_bytes())
    assert [c.cell_id for c in load_study(on_a.path, data_path=str(moved)).cells] == [c.cell_id for c in on_a.cells]
    b = reference_pickle(tmp_path / "b.pkl", demos, scale=1.01)
    assert [c.cell_id for c in load_study(on_a.path, data_path=str(b)).cells] != [c.cell_id for c in on_a.cells]


def test_bad_data_is_refused_when_the_study_loads(tmp_path, small_dataset, monkeypatch):
    monkeypatch.delenv("CORE_TEST_DATA", raising=False)
    missing = study_with_data(tmp_path, "")
    with pytest.raises(InputError, match=r"data: no ccil_pickle file given \(a test file\); give --data PATH or "
                                         r"\$CORE_TEST_DATA or data.path"):
        load_study(missing)
    with pytest.raises(InputError, match=r"absent.pkl: no such file"):
        load_study(missing, data_path=str(tmp_path / "absent.pkl"))
    demos = load_demos(small_dataset)
    wide = tmp_path / "wide.pkl"
    wide.write_bytes(pickle.dumps([{"observations": np.zeros((4, demos.obs.shape[1] + 2)),
                                    "actions": np.zeros((4, demos.actions.shape[1]))}]))
    monkeypatch.setenv("CORE_TEST_DATA", str(wide))
    with pytest.raises(InputError, match=r"wide.pkl: trajectory 0: observations have shape \(4, 17\); task GraspCube"):
        load_study(missing)
    monkeypatch.delenv("CORE_TEST_DATA")  # the variable wins over the file's path
    few = reference_pickle(tmp_path / "few.pkl", demos)
    with pytest.raises(InputError, match=r"num_demos.*7 demos of GraspCube: its dataset holds 6"):
        load_study(study_with_data(tmp_path, few, AGENTS_ONLY.replace("num_demos = [3]", "num_demos = [7]")))
    with pytest.raises(InputError, match="unknown field; allowed: source, path"):
        load_study(write_study(tmp_path, AGENTS_ONLY + '\n[data]\nsorce = "x"\n', "typo.toml"))


def test_a_study_on_a_file_records_its_source_and_a_swapped_file_reruns(tmp_path, small_dataset):
    path = reference_pickle(tmp_path / "ref.pkl", load_demos(small_dataset))
    study = study_with_data(tmp_path, path)
    results = tmp_path / "results"
    assert main(["run", str(study), "--workers", "1", "--results-dir", str(results)]) == 0
    (run,) = StudyRecord(store_uri(results), "micro", create=False).cell_runs()
    tags = run.data.tags
    assert tags[names.T_STATUS] == names.STATUS_FINISHED and tags[names.T_DATA_SOURCE] == "ccil_pickle"
    assert tags[names.T_DATASET_SHA256] == digest(path) and tags[names.T_DATA_PATH] == str(path)
    assert not (results / "datasets").exists()  # nothing collected: the file is the data
    reference_pickle(path, load_demos(small_dataset), scale=1.01)
    from benchmark.planning.plan import dry_run

    plan = dry_run(load_study(study), workers=1, results_dir=results)
    assert len(plan.todo) == 1 and plan.todo[0].cell_id != run.data.tags[names.T_CELL_ID]


def test_train_on_a_file_from_the_command_line(tmp_path, small_dataset, capsys):
    path = reference_pickle(tmp_path / "ref.pkl", load_demos(small_dataset))
    out = tmp_path / "bc.pt"
    args = ["train", "GraspCube", "--method", "bc", "--data-source", "ccil_pickle", "--data", str(path),
            "--set", "train_steps=5", "--set", "hidden_sizes=8", "--out", str(out)]
    assert main([*args, "--num-demos", "7"]) == 2  # bad input: one line, nothing written
    assert "--num-demos 7: must be in 1..6" in capsys.readouterr().err and not out.exists()
    assert main([*args, "--num-demos", "2"]) == 0
    assert '"source": "ccil_pickle"' in capsys.readouterr().out and out.is_file()


def test_a_file_with_a_nan_is_refused_before_any_worker_starts(tmp_path, small_dataset, capsys):
    """A NaN in the data file: `run --dry-run` and `run` each say so in one line naming the file (exit 2);
    the run writes nothing (no store, so no worker ever ran a cell)."""
    demos = load_demos(small_dataset)
    demos.obs[4, 1] = np.nan
    path = reference_pickle(tmp_path / "nan.pkl", demos)
    study = study_with_data(tmp_path, path)
    results = tmp_path / "results"
    for args in (["--dry-run"], ["--workers", "1"]):
        assert main(["run", str(study), *args, "--results-dir", str(results)]) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and f"dataset {path}: trajectory 0: observations hold 1 " \
            "non-finite value(s) (NaN or inf), the first at step 4" in err, err
    assert not results.exists()
