"""`evaluate --policy module:factory`: a policy from elsewhere (here one's own torch module) evaluated on the
protocol, recorded with what identifies it; bad factories are one-line errors before any work."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
import torch

from benchmark.cli import main
from benchmark.study import policy_factory
from benchmark.study.protocol import evaluate
from tasks.errors import InputError
from tasks.registry import get_task
from tests import torch_policies

TASK = "GraspCube"

EXT = "tests.torch_policies"  # not this project's code or file format: a plain torch module, a state_dict


@pytest.fixture()
def external(tmp_path: Path) -> tuple[Path, Path]:
    checkpoint = tmp_path / "hold.pt"
    torch.save(torch_policies.hold_still_net(get_task(TASK)).state_dict(), checkpoint)
    return Path(torch_policies.__file__), checkpoint


def test_evaluate_a_torch_policy_by_its_factory(external: tuple[Path, Path], tmp_path: Path) -> None:
    module, checkpoint = external
    eval_file = tmp_path / "eval.json"
    code = main(["evaluate", TASK, "--policy", f"{EXT}:from_checkpoint", "--policy-file", str(checkpoint),
                 "--eval-file", str(eval_file)])
    assert code == 0
    info = json.loads(eval_file.read_text())
    policy = info["policy"]
    assert policy["kind"] == "factory" and policy["name"] == f"{EXT}:from_checkpoint"
    assert (policy["module"], policy["factory"]) == (EXT, "from_checkpoint")
    assert policy["sha256"] == hashlib.sha256(checkpoint.read_bytes()).hexdigest()
    assert policy["path"] == str(checkpoint.resolve())
    assert policy["module_sha256"] == hashlib.sha256(module.read_bytes()).hexdigest()
    assert info["aggregated"]["n_episodes"] == 48 and info["task"] == TASK
    assert policy["policy_version"] == torch_policies.from_checkpoint(get_task(TASK), checkpoint).version
    # the protocol's own rows for the same module: the factory path adds nothing and loses nothing
    direct = evaluate(torch_policies.from_checkpoint(get_task(TASK), checkpoint), TASK, 0)
    assert [(e["ic"], e["trial"], e["success"], e["steps"]) for e in info["per_episode"]] == \
        [(t.ic, t.trial, bool(t.success), t.steps) for t in direct.trials]


@pytest.mark.parametrize(("spec", "message"), [
    ("no_such_module_xyz:make", "module no_such_module_xyz does not import (ModuleNotFoundError"),
    (f"{EXT}:missing", f"module {EXT} has no function 'missing'"),
    (f"{EXT}:not_a_policy", "returned a str, which has no reset"),
    (f"{EXT}:from_checkpoint", "the factory failed for task GraspCube"),  # no checkpoint given
])
def test_a_bad_factory_is_one_line(external: tuple[Path, Path], spec: str, message: str) -> None:
    with pytest.raises(InputError, match=message.replace("(", r"\(")):
        policy_factory.load(spec, get_task(TASK))


def test_a_factory_file_must_exist(external: tuple[Path, Path], tmp_path: Path, capsys) -> None:
    assert main(["evaluate", TASK, "--policy", f"{EXT}:from_checkpoint", "--policy-file",
                 str(tmp_path / "missing.pt")]) == 2
    assert "missing.pt: no such file" in capsys.readouterr().err
