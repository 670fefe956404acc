"""`python -m benchmark train` and `diagnose` on a small real GraspCube dataset."""

import json

import numpy as np
import pytest

from baselines.policy_file import load_policy
from benchmark.cli import main
from tasks.datasets import dataset_path, load_demos, make_dataset


@pytest.fixture(scope="module")
def results_dir(tmp_path_factory):
    """A results dir whose cached GraspCube dataset (seed 0) holds 3 demos, so nothing is collected."""
    root = tmp_path_factory.mktemp("results")
    path = dataset_path("GraspCube", 0, root)
    path.parent.mkdir(parents=True)
    make_dataset("GraspCube", 3, 0, path)
    return root


def test_train_ccil_writes_policy_and_diagnostics(results_dir, tmp_path, capsys):
    out = tmp_path / "ccil.pt"
    code = main(["train", "GraspCube", "--method", "ccil", "--num-demos", "2", "--results-dir", str(results_dir),
                 "--set", "train_steps=30", "--set", "dynamics_steps=30", "--set", "hidden_sizes=[32,32]",
                 "--set", "quantile=0.5", "--set", "lipschitz=4", "--out", str(out),
                 "--curve", str(tmp_path / "curve.csv")])
    assert code == 0
    policy = load_policy(out)
    assert policy.meta["method"] == "ccil" and policy.meta["config"]["quantile"] == 0.5
    assert policy.meta["num_demos"] == 2 and policy.meta["config"]["lipschitz"] == 4.0
    demos = load_demos(dataset_path("GraspCube", 0, results_dir), 2)
    actions = policy.act(demos.obs[:5], np.arange(5))
    assert actions.shape == (5, 8) and np.isfinite(actions).all()
    diagnostics = np.load(tmp_path / "ccil.ccil_diagnostics.npz")
    assert diagnostics["label_selected"].sum() == len(demos.obs) // 2
    printed = capsys.readouterr()
    assert "num_labels_selected" in printed.out
    # the resolved configuration first, then a progress bar per training loop (steps, ETA)
    assert '"quantile": 0.5' in printed.out.split("trained in")[0]
    assert "training dynamics model" in printed.err and "training ccil policy" in printed.err
    assert "30/30" in printed.err
    # --curve: both training loops, 30 points each (every step of a 30-step loop), steps 1..30
    rows = [line.split(",") for line in (tmp_path / "curve.csv").read_text().splitlines()[1:]]
    assert sorted({r[0] for r in rows}) == ["train_loss/ccil_policy", "train_loss/dynamics_model"]
    assert [int(r[1]) for r in rows if r[0] == "train_loss/ccil_policy"] == list(range(1, 31))
    # the same file again needs --overwrite
    assert main(["train", "GraspCube", "--method", "bc", "--num-demos", "2", "--out", str(out),
                 "--results-dir", str(results_dir)]) == 2
    assert "--overwrite" in capsys.readouterr().err


@pytest.mark.parametrize(("argv", "message"), [
    (["--method", "dagger"], "unknown method 'dagger'"),
    (["--method", "ccil", "--set", "quantile=2"], "'quantile' = 2.0"),
    (["--method", "ccil", "--set", "quantile"], "expected KEY=VALUE"),
    (["--method", "bc", "--set", "noise_std=0.1"], "unknown hyperparameter"),
    (["--method", "bc", "--num-demos", "0"], "--num-demos 0"),
    (["--method", "bc", "--seed", "-1"], "--seed -1"),
])
def test_train_bad_input_exits_2_with_one_line(argv, message, tmp_path, capsys):
    base = ["train", "GraspCube", "--num-demos", "2", "--out", str(tmp_path / "p.pt"),
            "--results-dir", str(tmp_path / "nothing")]
    assert main(base + argv) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "nothing").exists()  # failed before any work


def test_diagnose_prints_distributions_and_suggestions(results_dir, capsys):
    code = main(["diagnose", "GraspCube", "--num-demos", "2", "--results-dir", str(results_dir),
                 "--set", "dynamics_steps=30", "--json"])
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    assert report["lipschitz"] == "inf" and report["transitions"] > 0
    local = report["local_lipschitz"]
    assert local["p0"] <= local["p50"] <= local["p100"]
    assert 0 < report["suggested_lipschitz"] <= local["p100"] * 1.05
    assert 0 <= report["suggested_quantile"] <= 1
    geometry = report["label_geometry"]  # one row per observation dim, shares summing to 1
    assert [g["name"] for g in geometry][:4] == ["ee_pos[0]", "ee_pos[1]", "ee_pos[2]", "ee_quat[0]"]
    assert sum(g["share"] for g in geometry) == pytest.approx(1.0)
    assert all(g["std"] > 0 and g["median_step"] >= 0 for g in geometry)
