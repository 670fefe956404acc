"""Behavior cloning: an MLP regressing the expert's actions from its observations."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from baselines.config import PolicyConfig
from baselines.method import FitResult, Method
from baselines.mlp_policy import fit_policy

if TYPE_CHECKING:
    from tasks.demos import Demos


@dataclass
class BCConfig(PolicyConfig):
    """Behavior cloning (the policy hyperparameters every method shares)."""

    method = "bc"


def fit(demos: Demos, config: BCConfig, seed: int, *, stages: dict[str, Any]) -> FitResult:
    policy = fit_policy(demos.obs, demos.actions, demos.obs_layout, demos.act_layout, config, seed,
                        METHOD.meta(demos, config, seed), demo_index=demos.demo_index)
    return FitResult(policy)


METHOD = Method("bc", 4, BCConfig, fit, doc=__doc__, order=0, label="BC", color="0.3")
