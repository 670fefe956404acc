"""BC ensemble: `members` BC policies trained on the same demos from different seeds; the policy acts
with their mean action (quaternion parts renormalised to unit length).

An ensemble averages out the members' independent fitting errors off the demonstrated states (the
spread of their predictions is the usual uncertainty estimate), at `members` times BC's compute: its
`train_steps` are per member. Member i trains with seed `derive_seed("bc_ensemble", seed, i)`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from baselines.config import PolicyConfig, Rule, hp
from baselines.files import (
    ModelFileCheck,
    mlp_from_tensors,
    mlp_shapes,
    normalizer_shapes,
    read_model_file,
    write_model_file,
)
from baselines.method import FitResult, Method
from baselines.mlp_policy import MLPPolicy, fit_policy, unit_quaternions
from baselines.normalization import Normalizer
from tasks.layout import Layout
from tasks.seeding import derive_seed

if TYPE_CHECKING:
    from tasks.demos import Demos

NAME = "bc_ensemble"
KIND = "bc_ensemble_policy"  # the model file's kind (baselines.files)
P_MEMBERS = "members"


@dataclass
class EnsembleConfig(PolicyConfig):
    """BC ensemble: BC's policy hyperparameters (per member) and the number of members."""

    method = NAME

    members: int = hp(3, "BC policies in the ensemble, each trained for train_steps from its own seed", check=Rule(lambda v: 1 <= v <= 64, "an integer in 1..64"))


class EnsemblePolicy:
    """The members' mean action (implements tasks.policy.Policy); saved as one model file."""

    def __init__(self, members: list[MLPPolicy], meta: dict[str, Any]):
        self.members = members
        self.meta = meta
        self.obs_layout: Layout = members[0].obs_layout
        self.act_layout: Layout = members[0].act_layout

    def reset(self, num_envs: int, seed: int | None = None) -> None:
        """Stateless: nothing to reset."""

    def act(self, observations: np.ndarray, env_ids: np.ndarray | None = None) -> np.ndarray:
        mean = np.mean([m.act(observations, env_ids) for m in self.members], axis=0)
        return unit_quaternions(torch.as_tensor(mean), self.act_layout).numpy().astype(np.float32)

    def save(self, path: str | Path) -> Path:
        # The members share their normalisers (fitted on the same rows): stored once.
        first = self.members[0]
        tensors = first.obs_norm.state_dict("obs_norm") | first.act_norm.state_dict("act_norm")
        for i, member in enumerate(self.members):
            tensors |= {f"m{i}.w{j}": w for j, w in enumerate(member.net.weights)}
            tensors |= {f"m{i}.b{j}": b for j, b in enumerate(member.net.biases)}
        meta = dict(self.meta, obs_layout=self.obs_layout.to_json(), act_layout=self.act_layout.to_json(),
                    net_sizes=first.net.sizes, members=len(self.members), action_head=first.action_head)
        return write_model_file(path, KIND, tensors, meta)

    @classmethod
    def load(cls, path: str | Path) -> EnsemblePolicy:
        """The ensemble saved in `path`; InputError (one line) for any file that is not exactly one."""
        tensors, meta = read_model_file(path, KIND)
        check = ModelFileCheck(path, KIND)
        obs_layout, act_layout = check.layout(meta, "obs_layout"), check.layout(meta, "act_layout")
        sizes = check.net_sizes(meta, obs_layout.dim, act_layout.dim)
        count = check.meta(meta, "members", int, "the number of members (an integer >= 1)")
        head = check.meta(meta, "action_head", str, "'linear' or 'tanh'")
        shapes = normalizer_shapes("obs_norm", obs_layout.dim) | normalizer_shapes("act_norm", act_layout.dim)
        for i in range(count):
            shapes |= {f"m{i}.{k[len('net.'):]}": v for k, v in mlp_shapes(sizes).items()}
        check.tensors(tensors, shapes)
        for prefix in ("obs_norm", "act_norm"):
            check.normalizer(tensors, prefix)
        obs_norm = Normalizer.from_state_dict(tensors, "obs_norm")
        act_norm = Normalizer.from_state_dict(tensors, "act_norm")
        own = {k: v for k, v in meta.items() if k not in ("obs_layout", "act_layout", "net_sizes", "members",
                                                          "action_head")}
        members = []
        for i in range(count):
            net = mlp_from_tensors(sizes, {f"net.{k[len(f'm{i}.'):]}": v for k, v in tensors.items()
                                           if k.startswith(f"m{i}.")})
            members.append(MLPPolicy(net, obs_norm, act_norm, obs_layout, act_layout, own, head))
        return cls(members, own)


def fit(demos: Demos, config: EnsembleConfig, seed: int, *, stages: dict[str, Any]) -> FitResult:
    meta = METHOD.meta(demos, config, seed)
    # each member's own meta names it, so that its loss curve is its own (train_loss/bc_ensemble_member_0_policy)
    members = [fit_policy(demos.obs, demos.actions, demos.obs_layout, demos.act_layout, config,
                          derive_seed(NAME, seed, i), dict(meta, method=f"{NAME} member {i}"))
               for i in range(config.members)]
    policy = EnsemblePolicy(members, meta)
    # How much the members disagree on the demonstrated states: mean over rows of the per-dim std.
    predictions = np.stack([m.act(demos.obs) for m in members])
    return FitResult(policy, metrics={M_SPREAD: float(predictions.std(axis=0).mean())})


def load_policy(task: Any, path: Path) -> EnsemblePolicy:
    """A policy factory for `evaluate --policy ccil_bench_ensemble.ensemble:load_policy --policy-file PATH`."""
    policy = EnsemblePolicy.load(path)
    if policy.obs_layout.dim != task.obs_layout.dim:
        from tasks.errors import InputError

        raise InputError(f"{path}: an ensemble for {policy.obs_layout.dim}-dim observations, task "
                         f"{task.name} has {task.obs_layout.dim}")
    return policy


M_SPREAD = "ensemble_spread"  # the record's name of the members' disagreement on the demos
METHOD = Method(NAME, 3, EnsembleConfig, fit, doc=__doc__.splitlines()[0], metrics=(M_SPREAD,),
                summary=(P_MEMBERS,))
