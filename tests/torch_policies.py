"""Policies from elsewhere for the tests: plain torch code, not this project's method or file format, named
`tests.torch_policies:<factory>` on the command line and in study files (spawned workers import it so)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import torch

OBS, ACT = ("ee_pos", "ee_quat", "opening"), ("target_pos", "target_quat", "target_opening")


class TorchPolicy:
    """The Policy interface around a linear torch module; `version` is its weights' digest."""

    def __init__(self, net: torch.nn.Linear):
        self.net = net.eval()
        blob = b"".join(t.detach().numpy().tobytes() for t in net.state_dict().values())
        self.version = hashlib.sha256(blob).hexdigest()[:16]

    def reset(self, num_envs: int, seed: int | None = None) -> None:
        pass

    @torch.no_grad()
    def act(self, observations: np.ndarray, env_ids: np.ndarray) -> np.ndarray:
        return self.net(torch.as_tensor(observations, dtype=torch.float32)).numpy().astype(np.float32)


def hold_still_net(task) -> torch.nn.Linear:
    """A module that targets the pose the hand is in: weights that copy the hand's pose and opening."""
    net = torch.nn.Linear(task.obs_layout.dim, task.act_layout.dim)
    with torch.no_grad():
        net.weight.zero_()
        net.bias.zero_()
        for o, a in zip(OBS, ACT, strict=True):
            src, dst = task.obs_layout[o].slice, task.act_layout[a].slice
            net.weight[dst, src] = torch.eye(dst.stop - dst.start)
    return net


def hold_still(task) -> TorchPolicy:
    return TorchPolicy(hold_still_net(task))


def from_checkpoint(task, path: Path) -> TorchPolicy:
    """A state_dict checkpoint (torch's own format, read without unpickling objects)."""
    net = torch.nn.Linear(task.obs_layout.dim, task.act_layout.dim)
    net.load_state_dict(torch.load(path, weights_only=True))
    return TorchPolicy(net)


def not_a_policy(task) -> str:
    return "a string"
