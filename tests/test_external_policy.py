"""`evaluate --policy module:factory`: a policy from elsewhere (here one's own torch module) evaluated on the
protocol, recorded with what identifies it; bad factories are one-line errors before any work."""

from __future__ import annotations

import hashlib
import json
import textwrap
from pathlib import Path

import pytest
import torch

from benchmark.cli import main
from benchmark.study import policy_factory
from benchmark.study.protocol import evaluate
from tasks.errors import InputError
from tasks.registry import get_task

TASK = "GraspCube"

# Not this project's code or file format: a plain torch module and a state_dict checkpoint.
MODULE = '''
import numpy as np
import torch

OBS, ACT = ("ee_pos", "ee_quat", "opening"), ("target_pos", "target_quat", "target_opening")


class Linear(torch.nn.Module):
    """actions = W obs + b"""

    def __init__(self, obs_dim, act_dim):
        super().__init__()
        self.layer = torch.nn.Linear(obs_dim, act_dim)

    def forward(self, x):
        return self.layer(x)


class TorchPolicy:
    """The Policy interface around a torch module."""

    def __init__(self, net):
        self.net = net.eval()

    def reset(self, num_envs, seed=None):
        pass

    @torch.no_grad()
    def act(self, observations, env_ids):
        return self.net(torch.as_tensor(observations, dtype=torch.float32)).numpy().astype(np.float32)


def hold_still(task):
    """A module that targets the pose it is in (weights that copy the hand's pose and opening)."""
    net = Linear(task.obs_layout.dim, task.act_layout.dim)
    with torch.no_grad():
        net.layer.weight.zero_()
        net.layer.bias.zero_()
        for o, a in zip(OBS, ACT):
            src, dst = task.obs_layout[o].slice, task.act_layout[a].slice
            net.layer.weight[dst, src] = torch.eye(dst.stop - dst.start)
    return net


def from_checkpoint(task, path):
    net = Linear(task.obs_layout.dim, task.act_layout.dim)
    net.load_state_dict(torch.load(path, weights_only=True))
    return TorchPolicy(net)


def not_a_policy(task):
    return "a string"
'''


@pytest.fixture()
def external(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> tuple[Path, Path]:
    module = tmp_path / "ext_policy.py"
    module.write_text(textwrap.dedent(MODULE))
    monkeypatch.syspath_prepend(str(tmp_path))
    import ext_policy

    checkpoint = tmp_path / "hold.pt"
    torch.save(ext_policy.hold_still(get_task(TASK)).state_dict(), checkpoint)
    return module, checkpoint


def test_evaluate_a_torch_policy_by_its_factory(external: tuple[Path, Path], tmp_path: Path) -> None:
    module, checkpoint = external
    eval_file = tmp_path / "eval.json"
    code = main(["evaluate", TASK, "--policy", "ext_policy:from_checkpoint", "--policy-file", str(checkpoint),
                 "--eval-file", str(eval_file)])
    assert code == 0
    info = json.loads(eval_file.read_text())
    policy = info["policy"]
    assert policy["kind"] == "factory" and policy["name"] == "ext_policy:from_checkpoint"
    assert (policy["module"], policy["factory"]) == ("ext_policy", "from_checkpoint")
    assert policy["sha256"] == hashlib.sha256(checkpoint.read_bytes()).hexdigest()
    assert policy["path"] == str(checkpoint.resolve())
    assert policy["module_sha256"] == hashlib.sha256(module.read_bytes()).hexdigest()
    assert info["aggregated"]["n_episodes"] == 48 and info["task"] == TASK
    # the protocol's own rows for the same module: the factory path adds nothing and loses nothing
    import ext_policy

    direct = evaluate(ext_policy.from_checkpoint(get_task(TASK), checkpoint), TASK, 0)
    assert [(e["ic"], e["trial"], e["success"], e["steps"]) for e in info["per_episode"]] == \
        [(t.ic, t.trial, bool(t.success), t.steps) for t in direct.trials]


@pytest.mark.parametrize(("spec", "message"), [
    ("no_such_module_xyz:make", "module no_such_module_xyz does not import (ModuleNotFoundError"),
    ("ext_policy:missing", "module ext_policy has no function 'missing'"),
    ("ext_policy:not_a_policy", "returned a str, which has no reset"),
    ("ext_policy:from_checkpoint", "the factory failed for task GraspCube"),  # no checkpoint given
])
def test_a_bad_factory_is_one_line(external: tuple[Path, Path], spec: str, message: str) -> None:
    with pytest.raises(InputError, match=message.replace("(", r"\(")):
        policy_factory.load(spec, get_task(TASK))


def test_a_factory_file_must_exist(external: tuple[Path, Path], tmp_path: Path, capsys) -> None:
    assert main(["evaluate", TASK, "--policy", "ext_policy:from_checkpoint", "--policy-file",
                 str(tmp_path / "missing.pt")]) == 2
    assert "missing.pt: no such file" in capsys.readouterr().err
