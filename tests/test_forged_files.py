"""Policy and model files that are not exactly what this project writes are refused: one line naming the
file and the problem, exit 2, nothing unpickled, no advice to load unsafely. Real files, real torch."""

from __future__ import annotations

import io
import json
import os
from pathlib import Path

import pytest
import torch

from baselines.dynamics import DynamicsModel
from baselines.files import FORMAT, FORMAT_VERSION
from baselines.mlp_policy import MLPPolicy
from baselines.networks import MLP
from baselines.normalization import Normalizer
from baselines.policy_file import load_policy
from benchmark.cli import main
from tasks.errors import InputError
from tasks.registry import get_task

TASK = get_task("GraspCube")


def real_policy(path: Path) -> Path:
    """A policy file as the project writes it (untrained weights: loading is what is under test)."""
    obs, act = TASK.obs_layout, TASK.act_layout
    net = MLP([obs.dim, 8, act.dim], torch.Generator().manual_seed(0))
    meta = {"method": "bc", "method_version": 1, "config": {}, "seed": 0, "task": TASK.name,
            "task_version": TASK.version, "num_demos": 1, "dataset_sha256": None}
    return MLPPolicy(net, Normalizer.identity(obs.dim), Normalizer.identity(act.dim), obs, act, meta).save(path)


def real_dynamics(path: Path) -> Path:
    obs, act = TASK.obs_layout, TASK.act_layout
    net = MLP([obs.dim + act.dim, 8, obs.dim], torch.Generator().manual_seed(0))
    norms = [Normalizer.identity(d) for d in (obs.dim, act.dim, obs.dim)]
    meta = {"lipschitz": float("inf"), "train_mse": 0.5, "key": {"lipschitz": "inf"}, "seed": 0,
            "task": TASK.name, "num_demos": 1, "dataset_sha256": None}
    return DynamicsModel(net, *norms, obs, act, meta).save(path)


def payload(path: Path) -> dict:
    return torch.load(path, weights_only=True)


def resave(payload: dict, path: Path) -> Path:
    torch.save(payload, path)
    return path


class Payload:
    """A pickled object that would run a command if it were ever unpickled."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def _edit_meta(p: dict, **changes) -> dict:
    meta = json.loads(p["meta"])
    for key, value in changes.items():
        if value is None:
            meta.pop(key)
        else:
            meta[key] = value
    return {**p, "meta": json.dumps(meta)}


def _edit_tensor(p: dict, name: str, value: torch.Tensor | None) -> dict:
    tensors = dict(p["tensors"])
    if value is None:
        tensors.pop(name)
    else:
        tensors[name] = value
    return {**p, "tensors": tensors}


# name -> (how to forge it from a real policy's payload, a phrase the one-line error must contain)
FORGERIES = {
    "random_bytes": (None, "not a torch zip archive"),
    "no_net_sizes": (lambda p: _edit_meta(p, net_sizes=None), "'net_sizes'"),
    "meta_not_json": (lambda p: {**p, "meta": "{not json"}, "metadata is not a JSON object"),
    "wrong_shape": (lambda p: _edit_tensor(p, "net.w0", torch.zeros(8, TASK.obs_layout.dim + 1)), "has shape [8, "),
    "missing_tensor": (lambda p: _edit_tensor(p, "obs_norm.scale", None), "missing tensors ['obs_norm.scale']"),
    "extra_tensor": (lambda p: _edit_tensor(p, "net.w9", torch.zeros(2)), "unexpected tensors ['net.w9']"),
    "int_tensor": (lambda p: _edit_tensor(p, "net.b0", torch.zeros(8, dtype=torch.int64)), "float32"),
    "nan_weights": (lambda p: _edit_tensor(p, "net.b0", torch.full((8,), float("nan"))), "NaN"),
    "zero_scale": (lambda p: _edit_tensor(p, "act_norm.scale", torch.zeros(TASK.act_layout.dim)), "<= 0"),
    "bad_layout": (lambda p: _edit_meta(p, obs_layout='[["x", 3, "spin"]]'), "not a layout"),
    "sizes_vs_layout": (lambda p: _edit_meta(p, net_sizes=[TASK.obs_layout.dim + 1, 8, TASK.act_layout.dim]), "does not match its layouts"),
    "task_not_str": (lambda p: _edit_meta(p, task=7), "'task'"),
    "extra_payload_key": (lambda p: {**p, "extra": 1}, "payload keys"),
    "wrong_kind": (lambda p: {**p, "kind": "dynamics"}, "not a 'policy'"),
    "future_format": (lambda p: {**p, "format_version": FORMAT_VERSION + 1}, "format version"),
    "not_ours": (lambda p: {"state_dict": p["tensors"]}, "no ccil_bench.model payload"),
}


@pytest.mark.parametrize("name", sorted(FORGERIES))
def test_forged_policy_refused_in_one_line(name, tmp_path, capsys):
    forge, needle = FORGERIES[name]
    good = real_policy(tmp_path / "good.pt")
    path = tmp_path / f"{name}.pt"
    if forge is None:
        path.write_bytes(os.urandom(4096))
    else:
        resave(forge(payload(good)), path)
    assert main(["evaluate", "GraspCube", "--policy", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(path) in err and needle in err, err
    assert "weights_only" not in err and "Traceback" not in err


def test_pickle_payload_never_runs(tmp_path, capsys):
    marker = tmp_path / "pwned"
    for path, obj in ((tmp_path / "object.pt", Payload(marker)),
                      (tmp_path / "wrapped.pt", {"format": FORMAT, "tensors": {}, "meta": Payload(marker)})):
        torch.save(obj, path)
        assert main(["evaluate", "GraspCube", "--policy", str(path)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and str(path) in err and "refused without being loaded" in err, err
        assert "weights_only" not in err
    assert not marker.exists()


def test_real_files_load_and_forged_dynamics_refused(tmp_path):
    policy = load_policy(real_policy(tmp_path / "p.pt"))
    assert policy.meta["task"] == TASK.name and policy.obs_layout == TASK.obs_layout
    model = DynamicsModel.load(real_dynamics(tmp_path / "d.pt"))
    assert model.lipschitz == float("inf")
    p = payload(tmp_path / "d.pt")
    for forged, needle in ((_edit_meta(p, lipschitz=-1), "'lipschitz'"), (_edit_meta(p, train_mse="x"), "'train_mse'"),
                           (_edit_tensor(p, "delta_norm.mask", torch.full((TASK.obs_layout.dim,), 0.5)), "mask")):
        with pytest.raises(InputError, match=needle):
            DynamicsModel.load(resave(forged, tmp_path / "forged.pt"))
    # A policy file is not a dynamics model, and the other way round.
    with pytest.raises(InputError, match="not a 'dynamics'"):
        DynamicsModel.load(tmp_path / "p.pt")


def test_same_model_same_bytes_whatever_the_file_name(tmp_path):
    """torch names a zip's inner folder after the file written; the bytes must not carry it (or a pid)."""
    a = real_dynamics(tmp_path / "a.pt").read_bytes()
    b = real_dynamics(tmp_path / f"other-name.pt.{os.getpid()}.partial").read_bytes()
    assert a == b
    assert real_policy(tmp_path / "x.pt").read_bytes() == real_policy(tmp_path / "y.pt").read_bytes()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary file left
    assert io.BytesIO(a).read(4) == b"PK\x03\x04"
