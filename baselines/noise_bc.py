"""NoiseBC: behavior cloning with zero-mean Gaussian noise on the standardised observations of a fraction
of each minibatch (the reference added uniform [0, 1e-4) noise, biased and too small to matter; `noise_kind
= "uniform"` with noise_std 1e-4 is that, for a comparison with its numbers: uniform on [0, noise_std)).

The noise's size: `noise_std` in standardised units on every dimension (the default, 0.1), or with
`noise_from = "task"` the task's own sensor noise as its noise model declares it (DART's idea: train on
the perturbations the robot will see), per dimension: `NoiseModel.sensor_std` in observation units
divided by the data's std of that dimension (the policy's standardisation; quaternion components are
not standardised, so theirs stays as it is). The applied stds are recorded: the policy file's
`noise_std_applied` and the run's `noise_std_applied_mean` / `_max` metrics."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from baselines.config import PolicyConfig, finite, hp, one_of, unit_interval
from baselines.method import FitResult, Method
from baselines.mlp_policy import fit_policy
from tasks.errors import InputError

if TYPE_CHECKING:
    from tasks.demos import Demos


NOISE_FROM = ("noise_std", "task")
NOISE_KINDS = ("gaussian", "uniform")


@dataclass
class NoiseBCConfig(PolicyConfig):
    """Behavior cloning with observation noise."""

    method = "noise_bc"

    noise_std: float = hp(0.1, "std of the Gaussian noise added to standardised observations", short="sigma", check=finite(">="))
    noise_fraction: float = hp(0.5, "fraction of each minibatch that gets noise", check=unit_interval())
    noise_from: str = hp("noise_std", "where the noise's std comes from: 'noise_std' (that number, standardised "
                                      "units) or 'task' (the task's sensor noise model, per dimension, divided by "
                                      "the data's std; noise_std unused)", added=True, check=one_of(NOISE_FROM))
    noise_kind: str = hp("gaussian", "the noise's law: 'gaussian' (zero mean, std noise_std) or 'uniform' (on "
                                     "[0, noise_std): the CCIL reference's NoiseBC, e.g. noise_std 1e-4)", added=True,
                         check=one_of(NOISE_KINDS))

    @classmethod
    def unused(cls, values: Mapping[str, Any]) -> frozenset[str]:
        return frozenset({"noise_std"}) if values.get("noise_from") == "task" else frozenset()



def task_sensor_std(demos: Demos) -> np.ndarray:
    """The sensor-noise std of every observation dimension of `demos`' task (observation units)."""
    from tasks.registry import get_task

    task = get_task(str(getattr(demos, "task", None)))
    noise = getattr(task, "noise", None)
    if noise is None or not hasattr(noise, "sensor_std"):
        raise InputError(f"noise_bc: noise_from = 'task', but task {task.name!r} declares no sensor noise model; "
                         "use noise_from = 'noise_std'")
    return noise.sensor_std(demos.obs_layout)


def fit(demos: Demos, config: NoiseBCConfig, seed: int, *, stages: dict[str, Any]) -> FitResult:
    noise_std = task_sensor_std(demos) if config.noise_from == "task" else config.noise_std
    policy = fit_policy(demos.obs, demos.actions, demos.obs_layout, demos.act_layout, config, seed,
                        METHOD.meta(demos, config, seed), noise_std=noise_std,
                        noise_fraction=config.noise_fraction, demo_index=demos.demo_index,
                        noise_in_obs_units=config.noise_from == "task", noise_kind=config.noise_kind)
    metrics = {}
    if config.noise_from == "task":
        applied = np.asarray(policy.meta["noise_std_applied"])
        metrics = {M_NOISE_STD_MEAN: float(applied.mean()), M_NOISE_STD_MAX: float(applied.max())}
    return FitResult(policy, metrics)


# The record's names of its distinguishing hyperparameters (the config fields' names) and its metrics.
P_NOISE_STD = "noise_std"
P_NOISE_FROM = "noise_from"
M_NOISE_STD_MEAN = "noise_std_applied_mean"  # noise_from = "task": the per-dim stds (standardised units)
M_NOISE_STD_MAX = "noise_std_applied_max"
METHOD = Method("noise_bc", 4, NoiseBCConfig, fit, doc=__doc__, summary=(P_NOISE_STD, P_NOISE_FROM),
                metrics=(M_NOISE_STD_MEAN, M_NOISE_STD_MAX), order=1, label="NoiseBC", color="tab:orange")
