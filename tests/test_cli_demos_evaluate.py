"""`python -m benchmark demos` and `evaluate`: outputs and bad input."""

import hashlib
import json
import os
import select
import signal
import subprocess
import sys
import time

import pytest

from benchmark.cli import main
from benchmark.record.tracking import git_commit
from tasks.registry import get_task


def test_demos_writes_file_and_refuses_existing(tmp_path, capsys):
    out = tmp_path / "d.hdf5"
    assert main(["demos", "GraspCube", "--num", "2", "--seed", "1", "--out", str(out)]) == 0
    first = out.read_bytes()
    assert "kept 2 of" in capsys.readouterr().out
    assert main(["demos", "GraspCube", "--num", "2", "--seed", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --out") and "exists" in err and "\n" not in err
    assert main(["demos", "GraspCube", "--num", "2", "--seed", "1", "--out", str(out), "--overwrite"]) == 0
    assert out.read_bytes() == first


@pytest.mark.parametrize("argv, needle", [
    (["demos", "NoSuchTask"], "known tasks: GraspCube"),
    (["demos", "GraspCube", "--num", "0"], "--num 0"),
    (["demos", "GraspCube", "--num", "-3"], "--num -3"),
    (["demos", "GraspCube", "--seed", "-1"], "--seed -1"),
    (["demos", "GraspCube", "--out", "/nonexistent-dir/x.hdf5"], "does not exist"),
    (["evaluate", "NoSuchTask", "--policy", "expert"], "known tasks"),
    (["evaluate", "GraspCube", "--policy", "/nonexistent/policy.pt"], "no such file"),
])
def test_bad_input_one_line_exit_2(argv, needle, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and needle in err


def test_unwritable_out(tmp_path, capsys):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if os.access(locked, os.W_OK):
            pytest.skip("running as a user who can write anywhere (root)")
        assert main(["demos", "GraspCube", "--num", "1", "--out", str(locked / "x.hdf5")]) == 2
        assert "not writable" in capsys.readouterr().err
    finally:
        locked.chmod(0o700)


def test_unwritable_out_as_file_parent(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["demos", "GraspCube", "--num", "1", "--out", str(blocker / "x.hdf5")]) == 2
    assert "error: --out" in capsys.readouterr().err


def test_interrupted_demos_leave_no_file(tmp_path):
    out = tmp_path / "big.hdf5"
    # Ctrl-C's default disposition in the child: a test run started in the background by a script
    # inherits SIGINT ignored (as the shell sets it), and Python then keeps ignoring it
    proc = subprocess.Popen([sys.executable, "-m", "benchmark", "demos", "GraspCube", "--num", "400",
                             "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            cwd=os.getcwd(), preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    # Interrupt only once collection is under way (the progress bar is drawn): a fixed sleep raced the
    # child's imports on a loaded machine, and the signal then killed it before its handler existed.
    seen, deadline = b"", time.monotonic() + 120
    while b"demos" not in seen and time.monotonic() < deadline and proc.poll() is None:
        if select.select([proc.stderr], [], [], 1.0)[0]:
            seen += os.read(proc.stderr.fileno(), 4096)
    assert b"demos" in seen, seen
    proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert not out.exists()
    assert not list(tmp_path.iterdir())  # no temporary file left either


def test_evaluate_json_identical_twice(capsys):
    assert main(["evaluate", "GraspCoin", "--policy", "expert", "--seed", "2", "--json"]) == 0
    first = capsys.readouterr().out
    assert main(["evaluate", "GraspCoin", "--policy", "expert", "--seed", "2", "--json"]) == 0
    assert capsys.readouterr().out == first
    result = json.loads(first)
    assert set(result) >= {"task", "task_version", "policy", "seed", "n_trials", "n_success", "success_rate",
                           "per_ic", "trials"}
    assert result["n_trials"] == 48 and len(result["per_ic"]) == 16 and len(result["trials"]) == 48
    assert set(result["trials"][0]) == {"ic", "trial", "success", "steps"}
    assert result["policy"] == "expert" and result["success_rate"] >= 0.8


def test_evaluate_trained_policy_file_and_task_mismatch(tmp_path, capsys):
    from tasks.datasets import dataset_path, make_dataset

    cache = dataset_path("GraspCube", 0, tmp_path)
    cache.parent.mkdir(parents=True)
    make_dataset("GraspCube", 2, 0, cache)  # a small stand-in for the cached default-size dataset
    policy = tmp_path / "bc.pt"
    assert main(["train", "GraspCube", "--method", "bc", "--num-demos", "2", "--set", "train_steps=5",
                 "--results-dir", str(tmp_path), "--out", str(policy)]) == 0
    capsys.readouterr()
    assert main(["evaluate", "GraspCube", "--policy", str(policy), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["policy"] == str(policy) and result["n_trials"] == 48
    # the eval file beside the policy: LeRobot's eval_info.json layout plus the record's provenance
    info = json.loads((tmp_path / "bc.seed0.eval_info.json").read_text())
    assert len(info["per_episode"]) == 48 and info["aggregated"]["n_success"] == result["n_success"]
    assert info["aggregated"]["pc_success"] == 100 * result["success_rate"]
    assert info["aggregated"]["success_ci_low"] <= result["success_rate"] <= info["aggregated"]["success_ci_high"]
    assert info["policy"]["sha256"] == hashlib.sha256(policy.read_bytes()).hexdigest()
    assert info["git_commit"] == git_commit() and info["task_version"] == get_task("GraspCube").version
    assert main(["evaluate", "GraspCube", "--policy", str(policy), "--eval-file", str(tmp_path / "bc.pt")]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert main(["evaluate", "GraspCoin", "--policy", str(policy)]) == 2
    assert "trained on GraspCube" in capsys.readouterr().err


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("ccil-bench 0.") and git_commit()[:12] in out
