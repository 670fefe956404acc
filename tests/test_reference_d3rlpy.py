"""The CCIL authors' BC as a measuring instrument: the harness's `d3rlpy_torchscript` policy (a TorchScript file,
benchmark.reference.torchscript) everywhere, on a small module the test scripts itself; and their BC trained by
their code (`python -m benchmark.reference bc`) where a checkout ($CCIL_AUTHORS_CHECKOUT) and a Python with d3rlpy
1.1.1 ($CCIL_D3RLPY_PYTHON, `tox -e d3rlpy`) are named (those tests skip without them)."""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch

from benchmark.cli import main
from benchmark.reference import authors
from benchmark.reference.torchscript import TorchScriptPolicy
from benchmark.study import policy_factory
from tasks.errors import InputError
from tasks.registry import get_task

TASK = "Hopper-v5"  # obs 11, actions 3
NAME = "d3rlpy_torchscript"
REPO = Path(__file__).resolve().parents[1]


class Scaled(torch.nn.Module):
    """What d3rlpy's save_policy traces, in small: standardise, a linear layer, tanh, back to the action range."""

    def __init__(self) -> None:
        super().__init__()
        torch.manual_seed(0)
        self.fc = torch.nn.Linear(11, 3)
        self.mean, self.std = torch.linspace(-1, 1, 11), torch.linspace(0.5, 2, 11)
        self.low, self.high = torch.tensor([0.2, 0.3, 0.4]), torch.tensor([0.6, 0.7, 0.8])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = torch.tanh(self.fc((x - self.mean) / self.std))
        return self.low + (y + 1) / 2 * (self.high - self.low)


@pytest.fixture()
def scripted(tmp_path: Path) -> tuple[Path, torch.nn.Module]:
    module = Scaled().eval()
    path = tmp_path / "policy.pt"
    torch.jit.script(module).save(str(path))
    return path, module


def test_the_installed_policy_loads_a_torchscript_file_and_acts_as_its_module(scripted: tuple) -> None:
    path, module = scripted
    policy, identity = policy_factory.load(NAME, get_task(TASK), path)
    assert isinstance(policy, TorchScriptPolicy)
    obs = np.random.default_rng(0).normal(size=(5, 11)).astype(np.float32)
    policy.reset(5, seed=0)
    actions = policy.act(obs, np.arange(5))
    assert actions.dtype == np.float32 and actions.shape == (5, 3)
    with torch.no_grad():
        want = module(torch.as_tensor(obs)).numpy()
    np.testing.assert_array_equal(actions, want)
    assert identity["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert identity["policy_version"] == identity["sha256"][:16]


def test_evaluate_names_it_by_its_entry_point(scripted: tuple, tmp_path: Path) -> None:
    path, _ = scripted
    eval_file = tmp_path / "eval.json"
    assert main(["evaluate", TASK, "--policy", NAME, "--policy-file", str(path), "--episodes", "1", "--seed", "1",
                 "--eval-file", str(eval_file)]) == 0
    info = json.loads(eval_file.read_text())
    assert info["policy"]["name"] == NAME and info["policy"]["module"] == "benchmark.reference.torchscript"
    assert len(info["per_episode"]) == 1 and info["per_episode"][0]["sum_reward"] > 0


def test_returns_reads_eval_files_and_prints_the_authors_statistic(tmp_path: Path,
                                                                   capsys: pytest.CaptureFixture) -> None:
    from benchmark.reference.__main__ import main as reference

    files = []
    for k, mean in enumerate((1000.0, 2000.0, 2600.0)):
        files.append(tmp_path / f"seed{k}.json")
        files[-1].write_text(json.dumps({"aggregated": {"avg_sum_reward": mean, "n_episodes": 100}}))
    assert reference(["returns", *map(str, files)]) == 0
    out = capsys.readouterr().out
    assert "mean return 2600.0 over 100 episodes" in out
    assert out.strip().splitlines()[-1] == "3 agents: mean 1866.7 +- 660.0 (np.std, ddof 0) (ddof 1: 808.3)"
    files[1].write_text(json.dumps({"aggregated": {"pc_success": 0.0}}))  # a success-scored file: no return
    assert reference(["returns", *map(str, files)]) == 2
    assert capsys.readouterr().err.startswith(f"error: eval file {files[1]}: no aggregated avg_sum_reward")


def test_a_file_that_is_no_torchscript_archive_is_refused(tmp_path: Path, scripted: tuple,
                                                          capsys: pytest.CaptureFixture) -> None:
    checkpoint = tmp_path / "state.pt"  # a zip too (torch.save), but data without code
    torch.save(Scaled().state_dict(), checkpoint)
    text = tmp_path / "notes.pt"
    text.write_text("not a model\n")
    for path in (checkpoint, text):
        with pytest.raises(InputError, match=f"policy file {path}: not a TorchScript archive"):
            policy_factory.load(NAME, get_task(TASK), path)
    assert main(["evaluate", TASK, "--policy", NAME, "--policy-file", str(checkpoint), "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert "not a TorchScript archive" in err and len(err.strip().splitlines()) == 1
    with pytest.raises(InputError, match=r"observations \[2, 17\] to \[2, 3\]; HalfCheetah-v5 needs actions \[2, 6\]"
                                         r"|does not take observations"):
        policy_factory.load(NAME, get_task("HalfCheetah-v5"), scripted[0])
    with pytest.raises(InputError, match="needs its file"):
        policy_factory.load(NAME, get_task(TASK))


CHECKOUT = os.environ.get(authors.CHECKOUT_ENV, "")
D3RLPY_PYTHON = os.environ.get(authors.D3RLPY_PYTHON_ENV, "")
needs_d3rlpy = pytest.mark.skipif(
    not (CHECKOUT and D3RLPY_PYTHON),
    reason=f"their BC needs a checkout of personalrobotics/CCIL (${authors.CHECKOUT_ENV}, at a pinned commit) and a "
           f"Python with d3rlpy 1.1.1 (${authors.D3RLPY_PYTHON_ENV}, e.g. .tox/d3rlpy/bin/python)")


def _data(path: Path) -> Path:
    """25 trajectories of Hopper's sizes; actions in [0.2, 0.8], away from the env's [-1, 1], so an output that
    skipped d3rlpy's action scaler would show."""
    rng = np.random.default_rng(0)
    data = [{"observations": rng.normal(size=(30, 11)).astype(np.float32),
             "actions": rng.uniform(0.2, 0.8, (30, 3)).astype(np.float32)} for _ in range(25)]
    path.write_bytes(pickle.dumps(data))
    return path


def _their_bc(data: Path, out: Path, seed: int) -> Path:
    done = subprocess.run([D3RLPY_PYTHON, "-m", "benchmark.reference", "bc", "--checkout", CHECKOUT, "--data",
                           str(data), "--seed", str(seed), "--epochs", "2", "--out", str(out)], cwd=REPO,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    made = json.loads(next(out.glob("seed*/*/policy/naive/made.json")).read_text())
    assert made["d3rlpy"] == "1.1.1" and made["seed"] == seed and made["checkout_commit"] in authors.PINNED
    return Path(made["policy"])


@needs_d3rlpy
def test_their_bc_trains_by_their_code_and_its_policy_acts_in_the_harness(tmp_path: Path) -> None:
    data = _data(tmp_path / "d.pkl")
    first, again = (_their_bc(data, tmp_path / name, seed=3) for name in ("a", "b"))
    obs = np.random.default_rng(1).normal(size=(64, 11)).astype(np.float32)
    actions = [policy_factory.load(NAME, get_task(TASK), p)[0].act(obs, np.arange(64)) for p in (first, again)]
    np.testing.assert_array_equal(actions[0], actions[1])  # the seed on the command line decides the policy
    # d3rlpy's min-max action scaler is inside the file: the tanh head's (-1, 1) lands in the data's range
    assert (actions[0] >= 0.2 - 1e-6).all() and (actions[0] <= 0.8 + 1e-6).all()
    assert np.ptp(actions[0], axis=0).min() > 0


def test_bc_refuses_a_directory_that_is_no_checkout(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from benchmark.reference.__main__ import main as reference

    assert reference(["bc", "--checkout", str(tmp_path), "--data", str(_data(tmp_path / "d.pkl")), "--seed", "0",
                      "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --checkout") and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


POLICY_STUDY = """
name = "their_files"
eval_seed = 1

[[experiment]]
name = "files"
tasks = ["Hopper-v5"]
eval_episodes = 2
policies = [
{entries}
]
"""


def _entry(path: Path, sha256: str | None = None) -> str:
    digest = sha256 or hashlib.sha256(path.read_bytes()).hexdigest()
    return f'  {{ policy = "{NAME}", file = "{path}", sha256 = "{digest}" }},'


def test_a_study_evaluates_policy_files_as_cells_named_by_their_hashes(tmp_path: Path) -> None:
    """Each file of a study's `policies` is a policy cell whose id holds the file's SHA-256 (not its path): two
    files, two cells, each evaluated on the protocol as `evaluate` does, and the export's ids check without the
    files; a file that is missing or not the declared one is refused before any work, naming the field."""
    from benchmark.record.tracking import StudyRecord, default_tracking_uri
    from benchmark.record.transfer import export_study, read_export
    from benchmark.running.invocation import run_study
    from benchmark.study.design import load_study
    from benchmark.study.protocol import evaluate

    files = []
    for seed in (0, 1):
        torch.manual_seed(seed)
        path = tmp_path / f"seed{seed}" / "policy.pt"
        path.parent.mkdir()
        torch.jit.script(torch.nn.Sequential(torch.nn.Linear(11, 3), torch.nn.Tanh()).eval()).save(str(path))
        files.append(path)
    study_file = tmp_path / "study.toml"
    study_file.write_text(POLICY_STUDY.format(entries="\n".join(_entry(f) for f in files)))
    study = load_study(study_file)
    assert len({c.cell_id for c in study.cells}) == 2 and {c.method for c in study.cells} == {NAME}
    moved = tmp_path / "moved.pt"
    moved.write_bytes(files[0].read_bytes())
    elsewhere = tmp_path / "elsewhere.toml"
    elsewhere.write_text(POLICY_STUDY.format(entries=_entry(moved)))
    assert load_study(elsewhere).cells[0].cell_id == study.cells[0].cell_id  # the file's bytes, not its path

    results = tmp_path / "results"
    assert run_study(study, results_dir=results, workers=0).ok
    runs = StudyRecord(default_tracking_uri(results), "their_files", create=False).finished_cells()
    for cell, path in zip(study.cells, files, strict=True):
        direct = evaluate(policy_factory.load(NAME, get_task(TASK), path)[0], TASK, 1, episodes=2)
        assert runs[cell.cell_id].data.metrics["mean_return"] == pytest.approx(float(np.mean(direct.returns)))
    out = export_study("their_files", default_tracking_uri(results), tmp_path / "export")
    for f in files:
        f.unlink()
    _, cells, _ = read_export(out)  # every cell id recomputed from its configuration: no file needed
    assert sorted(c.cell_id for c in cells) == sorted(c.cell_id for c in study.cells)

    bad = tmp_path / "bad.toml"
    bad.write_text(POLICY_STUDY.format(entries=_entry(moved, "0" * 64)))
    with pytest.raises(InputError, match=r"experiment 'files'\.policies\[0\]\.sha256: .* not the declared"):
        load_study(bad)
    moved.unlink()
    with pytest.raises(InputError, match=r"policies\[0\]\.file.*no such file"):
        load_study(elsewhere)
