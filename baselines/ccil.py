"""CCIL (Algorithm 1 of the paper): learn a locally Lipschitz dynamics model, generate corrective labels,
keep those with a small error bound, and train the BC policy on expert transitions plus kept labels.

Sharing: the dynamics model is CCIL's one stage (`DYNAMICS_STAGE`, see `baselines.method.Stage`): it
depends only on `config.dynamics_key()` (plus the data and the seed), so a runner trains it once
(`train_dynamics`) and passes it to `fit(..., stages={"dynamics": model})` for every quantile / selection /
generator cell.

Diagnostics (`FitResult.diagnostics`, saved as ccil_diagnostics.npz), one row per generated label:
`local_lipschitz` (||J_f|| at the expert point), `label_distance`, `label_bound`, `label_cluster`
(0 = low-error cluster, 1 = high), `label_selected` (bool), `source_state` [n, obs_dim] (the expert state
the label aims at), `label_state` [n, obs_dim] (s_G), `demo_index`, `time_index` (of the source state);
scalars `dynamics_train_mse`, `lipschitz_constraint` (inf = unconstrained). All distances, coefficients
and bounds are in the dynamics model's standardised coordinates (dynamics.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from baselines.config import WIDTHS, PolicyConfig, at_least, finite, hp, one_of, positive, unit_interval
from baselines.dynamics import DynamicsModel, SoftLipschitz, fit_dynamics
from baselines.labels import GENERATORS, Labels, backtrack, backward_euler, disturbed_action
from baselines.method import FitResult, Method, Stage, StageAnalysis, check_demos
from baselines.mlp_policy import fit_policy
from baselines.selection import SELECTIONS, select
from baselines.training import STREAM_LABELS, generator
from tasks.errors import InputError

if TYPE_CHECKING:
    from tasks.demos import Demos

# The record's names of CCIL's own metrics and distinguishing hyperparameters (`METHOD.metrics` and
# `METHOD.summary`; the params are the config fields' names, logged as they are).
M_NUM_LABELS = "num_labels"
M_NUM_LABELS_SELECTED = "num_labels_selected"
M_DYNAMICS_TRAIN_MSE = "dynamics_train_mse"
M_LOCAL_L_MEAN = "local_lipschitz_mean"
M_LOCAL_L_P2_5 = "local_lipschitz_p2_5"
M_LOCAL_L_P97_5 = "local_lipschitz_p97_5"
METRICS = (M_NUM_LABELS, M_NUM_LABELS_SELECTED, M_DYNAMICS_TRAIN_MSE, M_LOCAL_L_MEAN, M_LOCAL_L_P2_5,
           M_LOCAL_L_P97_5)

P_LIPSCHITZ = "lipschitz"
P_QUANTILE = "quantile"
P_LABEL_SELECTION = "label_selection"
P_GENERATOR = "generator"
SUMMARY = (P_LIPSCHITZ, P_QUANTILE, P_LABEL_SELECTION, P_GENERATOR)

_DYNAMICS_FIELDS = ("lipschitz", "dynamics_hidden_sizes", "dynamics_steps", "dynamics_batch_size",
                    "dynamics_lr", "dynamics_weight_decay", "dynamics_epochs", "soft_lipschitz",
                    "soft_lipschitz_weight", "soft_lipschitz_eps", "soft_lipschitz_samples", "state_scale_floor")


@dataclass
class CCILConfig(PolicyConfig):
    """CCIL: the policy hyperparameters of BC plus the dynamics model's, the generator's and the filter's."""

    method = "ccil"

    lipschitz: float = hp(math.inf, "K, Lipschitz bound of the whole dynamics network in standardised "
                                    "coordinates (each of its n layers capped at K^(1/n)); inf = unconstrained",
                                    short="K", check=positive(" (unconstrained)"))
    dynamics_hidden_sizes: tuple[int, ...] = hp((512, 512), "dynamics MLP hidden layer widths (ReLU)", check=WIDTHS)
    dynamics_steps: int = hp(3000, "dynamics model gradient steps", check=at_least(1))
    dynamics_epochs: int = hp(0, "dynamics epochs instead of dynamics_steps when > 0 (shuffled passes in full "
                                 "minibatches without replacement, the CCIL reference's fit_model); 0 = steps",
                              added=True, check=at_least(0, " (0: dynamics_steps)"))
    soft_lipschitz: float = hp(math.inf, "K of the soft sampled Lipschitz penalty on the dynamics model (the "
                                         "reference's soft_sampling constraint; standardised coordinates, as "
                                         "`lipschitz`); inf = no penalty", added=True, check=positive(" (no penalty)"))
    soft_lipschitz_weight: float = hp(5e-4, "weight of the soft Lipschitz penalty in the dynamics loss", added=True, check=finite(">="))
    soft_lipschitz_eps: float = hp(3e-4, "soft Lipschitz penalty: std of the sampled input perturbations",
                                   added=True, check=finite(">"))
    soft_lipschitz_samples: int = hp(5, "soft Lipschitz penalty: perturbations per training row", added=True, check=at_least(1))
    state_scale_floor: float = hp(0.0, "floor on the dynamics model's state standardisation scale, in each "
                                       "observation dim's own units (m; a quaternion component's): a dim whose "
                                       "data barely varies (an upright gear's quaternion w, std 5e-5) no longer "
                                       "dominates the label distances and bounds; 0 = the data's std",
                                  added=True, check=finite(">="))
    dynamics_batch_size: int = hp(512, "dynamics minibatch size", check=at_least(1))
    dynamics_lr: float = hp(1e-3, "dynamics Adam learning rate", check=finite(">"))
    dynamics_weight_decay: float = hp(1e-5, "dynamics Adam weight decay", check=finite(">="))
    generator: str = hp("backtrack", f"label generator, one of {list(GENERATORS)}", short="gen", check=one_of(GENERATORS))
    label_selection: str = hp("quantile", f"which labels to keep, one of {list(SELECTIONS)}: quantile keeps "
                                          "the floor(q*n) smallest bounds, low/high one 2-means cluster, all all, "
                                          "absolute by label_epsilon, raw_quantile the scores (raw units) up to "
                                          "their q-quantile (the reference's label_err_quantile)",
                                        short="sel", check=one_of(SELECTIONS))
    quantile: float = hp(0.8, "q in [0, 1] for label_selection = quantile (0: no labels, i.e. BC) or raw_quantile",
                         short="q", check=unit_interval())
    action_noise: float = hp(0.1, "disturbed_action, backward_euler: noise std in standardised action units", check=finite(">="))
    labels_per_transition: int = hp(1, "disturbed_action, backward_euler: labels generated per expert transition", check=at_least(1))
    euler_iterations: int = hp(50, "backward_euler: fixed-point iterations at most (1 without noise: backtrack)",
                               added=True, check=at_least(1))
    euler_tolerance: float = hp(math.inf, "backward_euler: drop labels whose residual ||s_G + f(s_G, a_G) - s*|| "
                                          "(standardised) exceeds this; inf = keep all", added=True, check=positive(" (keep every label)"))
    label_epsilon: float = hp(math.inf, "label_selection = absolute: keep labels with ||s_G - s*|| < epsilon in "
                                        "observation units (the reference's epsilon)", added=True, check=positive())
    normalize_with_labels: bool = hp(False, "policy normalisation statistics from every training row, labels "
                                            "included (d3rlpy's scalers, fitted on the dataset the policy trains "
                                            "on), instead of the expert rows only", added=True)

    def policy_steps(self, rows: int, expert_rows: int | None = None) -> int:
        """`rows` expert rows: with train_epochs an upper bound, every generated label kept (one label set
        each); with expert_epochs exact (labels add no steps)."""
        return super().policy_steps(rows * (1 + self.labels_per_transition) if self.train_epochs else rows,
                                    rows if expert_rows is None else expert_rows)

    def soft(self) -> SoftLipschitz:
        return SoftLipschitz(self.soft_lipschitz, self.soft_lipschitz_weight, self.soft_lipschitz_eps,
                             self.soft_lipschitz_samples)

    def dynamics_steps_on(self, rows: int) -> int:
        """The dynamics model's optimizer steps on `rows` transitions."""
        from baselines.training import schedule_steps

        return schedule_steps(rows, self.dynamics_batch_size, self.dynamics_steps, self.dynamics_epochs)

    def dynamics_cost_steps(self, rows: int) -> int:
        """The dynamics model's training as steps of one batch pass (the soft penalty adds a pass of
        `soft_lipschitz_samples` batches a step)."""
        return self.dynamics_steps_on(rows) * (1 + (self.soft_lipschitz_samples if self.soft().active else 0))

    def dynamics_key(self) -> dict[str, Any]:
        """The hyperparameters the dynamics model depends on (JSON-able; the data and seed come on top; the
        `added` ones only where they differ from their default, see baselines.config)."""
        identity = self.identity()
        return {name: identity[name] for name in _DYNAMICS_FIELDS if name in identity}


def train_dynamics(demos: Demos, config: CCILConfig | dict[str, Any] | None, seed: int) -> DynamicsModel:
    """The dynamics model a CCIL cell with this config and seed uses."""
    if not isinstance(config, CCILConfig):
        config = CCILConfig.from_dict(config)
    check_demos(demos)
    meta = {"key": config.dynamics_key(), "seed": int(seed), "task": getattr(demos, "task", None),
            "num_demos": int(demos.num_demos), "dataset_sha256": getattr(demos, "sha256", None)}
    return fit_dynamics(demos.obs, demos.actions, demos.next_obs, demos.obs_layout, demos.act_layout,
                        hidden_sizes=config.dynamics_hidden_sizes, lipschitz=config.lipschitz,
                        steps=config.dynamics_steps, batch_size=config.dynamics_batch_size, lr=config.dynamics_lr,
                        weight_decay=config.dynamics_weight_decay, seed=seed, meta=meta,
                        epochs=config.dynamics_epochs, soft=config.soft(),
                        state_scale_floor=config.state_scale_floor)


def generate_labels(model: DynamicsModel, demos: Demos, config: CCILConfig, seed: int) -> Labels:
    if config.generator == "backtrack":
        return backtrack(model, demos)
    if config.generator == "backward_euler":
        return backward_euler(model, demos, config.action_noise, config.labels_per_transition,
                              config.euler_iterations, config.euler_tolerance, generator(seed, STREAM_LABELS))
    return disturbed_action(model, demos, config.action_noise, config.labels_per_transition,
                            generator(seed, STREAM_LABELS))


def dynamics_diagnostics(model: DynamicsModel, demos: Demos) -> dict[str, np.ndarray]:
    """What a dynamics-only cell records: ||J_f|| per expert transition and the training error."""
    local = model.local_lipschitz(torch.as_tensor(demos.obs, dtype=torch.float32),
                                  torch.as_tensor(demos.actions, dtype=torch.float32))
    return {"local_lipschitz": local.numpy(), "dynamics_train_mse": np.asarray(model.train_mse),
            "lipschitz_constraint": np.asarray(model.lipschitz)}


def analyse_dynamics(model: DynamicsModel, demos: Demos) -> StageAnalysis:
    """A dynamics-only cell's record: `dynamics_diagnostics` and their summary metrics."""
    diagnostics = dynamics_diagnostics(model, demos)
    local = np.asarray(diagnostics["local_lipschitz"], dtype=np.float64)
    return StageAnalysis(summary_metrics(local, float(np.asarray(diagnostics["dynamics_train_mse"]))), diagnostics)


def summary_metrics(local_lipschitz: np.ndarray, train_mse: float) -> dict[str, float]:
    return {M_DYNAMICS_TRAIN_MSE: float(train_mse), M_LOCAL_L_MEAN: float(np.mean(local_lipschitz)),
            M_LOCAL_L_P2_5: float(np.percentile(local_lipschitz, 2.5)),
            M_LOCAL_L_P97_5: float(np.percentile(local_lipschitz, 97.5))}


def raw_error(model: DynamicsModel, labels: Labels) -> np.ndarray:
    """The CCIL reference's label score (branch `label-filtering`, `gen_aug_label.py::label_error`) per label: the
    coefficient of the step s + f in raw units at the expert point (`DynamicsModel.raw_step_lipschitz`) times
    ||(s_G, a_G) - (s*, a*)|| in raw units."""
    source = np.concatenate([labels.source_states, labels.source_actions], axis=1).astype(np.float64)
    label = np.concatenate([labels.states, labels.actions], axis=1).astype(np.float64)
    local = model.raw_step_lipschitz(torch.as_tensor(labels.source_states, dtype=torch.float32),
                                     torch.as_tensor(labels.source_actions, dtype=torch.float32)).numpy()
    return local * np.linalg.norm(label - source, axis=1)


def fit(demos: Demos, config: CCILConfig, seed: int, *, stages: dict[str, Any]) -> FitResult:
    dynamics = stages.get(DYNAMICS)
    if dynamics is None:
        dynamics = train_dynamics(demos, config, seed)
    elif dynamics.meta.get("key") != config.dynamics_key():
        raise InputError(f"ccil: the dynamics model passed was trained with {dynamics.meta.get('key')}, "
                         f"but the config asks for {config.dynamics_key()}")
    labels = generate_labels(dynamics, demos, config, seed)
    state_distance = np.linalg.norm(labels.states.astype(np.float64) - labels.source_states.astype(np.float64), axis=1)
    raw = raw_error(dynamics, labels) if config.label_selection == "raw_quantile" else None
    selected, clusters = select(config.label_selection, config.quantile, labels.local_lipschitz,
                                labels.distance, labels.bound, state_distance, config.label_epsilon, raw)
    obs = np.concatenate([demos.obs, labels.states[selected]])
    actions = np.concatenate([demos.actions, labels.actions[selected]])
    policy = fit_policy(obs, actions, demos.obs_layout, demos.act_layout, config, seed,
                        METHOD.meta(demos, config, seed),
                        stats_from=None if config.normalize_with_labels else len(demos.obs),
                        demo_index=np.concatenate([demos.demo_index, labels.demo_index[selected]]),
                        num_expert=len(demos.obs))
    metrics = {M_NUM_LABELS: float(len(labels)), M_NUM_LABELS_SELECTED: float(selected.sum())}
    metrics |= summary_metrics(labels.local_lipschitz, dynamics.train_mse)
    diagnostics = {
        "local_lipschitz": labels.local_lipschitz, "label_distance": labels.distance,
        "label_bound": labels.bound, "label_cluster": clusters, "label_selected": selected,
        "source_state": labels.source_states, "label_state": labels.states,
        "demo_index": labels.demo_index, "time_index": labels.time_index,
        "dynamics_train_mse": np.asarray(dynamics.train_mse), "lipschitz_constraint": np.asarray(dynamics.lipschitz),
    }
    return FitResult(policy, metrics, diagnostics)


DYNAMICS = "dynamics"
DYNAMICS_STAGE = Stage(
    name=DYNAMICS, key=lambda config: config.dynamics_key(), run=train_dynamics,
    save=lambda model, path: model.save(path), load=DynamicsModel.load,
    cost_steps=lambda config, rows: config.dynamics_cost_steps(rows), analyse=analyse_dynamics)
LABEL_SECONDS_PER_DEMO = 0.05  # labels, Jacobian bounds, selection (measured on the project's 2-core machine)
METHOD = Method("ccil", 4, CCILConfig, fit, doc=__doc__.splitlines()[0], stages=(DYNAMICS_STAGE,),
                seconds_per_demo=LABEL_SECONDS_PER_DEMO, needs_next_obs=True, metrics=METRICS,
                summary=SUMMARY, order=2, label="CCIL", color="tab:blue")
