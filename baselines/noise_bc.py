"""NoiseBC: behavior cloning with zero-mean Gaussian noise on the standardised observations of a fraction
of each minibatch (the reference added uniform [0, 1e-4) noise, biased and too small to matter)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from baselines.config import PolicyConfig, hp
from baselines.method import FitResult, Method
from baselines.mlp_policy import fit_policy

if TYPE_CHECKING:
    from tasks.demos import Demos


@dataclass
class NoiseBCConfig(PolicyConfig):
    """Behavior cloning with observation noise."""

    method = "noise_bc"

    noise_std: float = hp(0.1, "std of the Gaussian noise added to standardised observations")
    noise_fraction: float = hp(0.5, "fraction of each minibatch that gets noise")

    def validate(self) -> None:
        super().validate()
        self._check("noise_std", 0 <= self.noise_std < math.inf, "a finite number >= 0")
        self._check("noise_fraction", 0 <= self.noise_fraction <= 1, "a number in [0, 1]")


def fit(demos: Demos, config: NoiseBCConfig, seed: int, *, stages: dict[str, Any]) -> FitResult:
    policy = fit_policy(demos.obs, demos.actions, demos.obs_layout, demos.act_layout, config, seed,
                        METHOD.meta(demos, config, seed), noise_std=config.noise_std,
                        noise_fraction=config.noise_fraction)
    return FitResult(policy)


# The record's name of its one distinguishing hyperparameter (the config field's name).
P_NOISE_STD = "noise_std"
METHOD = Method("noise_bc", 2, NoiseBCConfig, fit, doc=__doc__, summary=(P_NOISE_STD,), order=1)
