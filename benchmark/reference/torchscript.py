"""A TorchScript policy file, such as d3rlpy's `save_policy("policy.pt")` writes (the CCIL authors' BC:
`python -m benchmark.reference bc`), evaluated by the harness: the installed policy `d3rlpy_torchscript` (entry
points `ccil_bench.policies`), `factory(task, path)`.

The file's module maps float32 observations [B, obs_dim] to actions [B, act_dim] in the env's units: d3rlpy traces
its observation scaler, the network and the reverse of its action scaler into one program, so nothing is scaled
here. A TorchScript archive is a program that torch runs when it loads and calls it: the file must be one the user
made or trusts, as with any policy plugin they choose (`module:factory`). The factory refuses a file that is not a
TorchScript archive (a zip with the serialized code), and a module whose output does not fit the task's actions,
before any episode runs.
"""

from __future__ import annotations

import hashlib
import warnings
import zipfile
from pathlib import Path

import numpy as np

from tasks.errors import InputError
from tasks.family import TaskSpec


def _is_torchscript(path: Path) -> bool:
    """A TorchScript archive is a zip whose one top folder holds the program's source (`<name>/code/...`) beside
    its constants; a `torch.save` checkpoint is a zip too, without the code."""
    if not zipfile.is_zipfile(path):
        return False
    with zipfile.ZipFile(path) as archive:
        names = archive.namelist()
    return any("/code/" in n for n in names) and any(n.endswith("/constants.pkl") for n in names)


class TorchScriptPolicy:
    """The Policy interface (`tasks.policy.Policy`) around a loaded TorchScript module; stateless and
    deterministic. `version` is the file's SHA-256 (its first 16 hex digits)."""

    def __init__(self, module: object, act_dim: int, version: str):
        self.module = module
        self.act_dim = act_dim
        self.version = version

    def reset(self, num_envs: int, seed: int | None = None) -> None:
        pass

    def act(self, observations: np.ndarray, env_ids: np.ndarray) -> np.ndarray:
        import torch

        with torch.no_grad():
            actions = self.module(torch.as_tensor(np.asarray(observations, dtype=np.float32)))
        return actions.numpy().astype(np.float32, copy=False).reshape(len(observations), self.act_dim)


def factory(task: TaskSpec, path: Path | None = None) -> TorchScriptPolicy:
    """The policy in the TorchScript file `path` for `task` (InputError naming the file if it is none, or if its
    module's output for a batch of two observations is not [2, act_dim])."""
    import torch

    if path is None:
        raise InputError("d3rlpy_torchscript: needs its file (--policy-file PATH, a TorchScript policy.pt)")
    path = Path(path)
    if not path.is_file() or not _is_torchscript(path):
        raise InputError(f"policy file {path}: not a TorchScript archive (torch.jit.save, e.g. d3rlpy's save_policy "
                         "'policy.pt'); allowed: a TorchScript file you made")
    try:
        with warnings.catch_warnings():  # torch 2.13 deprecates TorchScript, d3rlpy 1.1.1's format; it still loads
            warnings.filterwarnings("ignore", category=DeprecationWarning, message=".*torch.jit")
            module = torch.jit.load(str(path), map_location="cpu")
    except Exception as exc:  # a damaged archive: bad input
        raise InputError(f"policy file {path}: torch.jit.load failed ({type(exc).__name__}: "
                         f"{' '.join(str(exc).split())[:200]})") from None
    module.eval()
    obs_dim, act_dim = task.obs_layout.dim, task.act_layout.dim
    try:
        with torch.no_grad():
            probe = module(torch.zeros(2, obs_dim))
        shape = tuple(probe.shape)
    except Exception as exc:
        raise InputError(f"policy file {path}: its module does not take observations [B, {obs_dim}] of {task.name} "
                         f"({type(exc).__name__}: {' '.join(str(exc).split())[:200]})") from None
    if shape != (2, act_dim):
        raise InputError(f"policy file {path}: its module maps observations [2, {obs_dim}] to {list(shape)}; "
                         f"{task.name} needs actions [2, {act_dim}]")
    return TorchScriptPolicy(module, act_dim, hashlib.sha256(path.read_bytes()).hexdigest()[:16])
