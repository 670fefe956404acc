"""CCIL's learned dynamics: residual s' = s + f(s, a), f an MLP, optionally K-Lipschitz.

Coordinates (one system for K, Jacobians, label distances, error bounds and cluster features): f's input
is (s, a) standardised (state by the states' mean/std, action by the actions'); its output is the delta
s' - s standardised by the deltas' mean/std (a delta dim that never varies is fixed to its mean, masked).
K bounds f in exactly these coordinates (networks.py), and the local Lipschitz coefficient of a label is
||J_f||_2 w.r.t. these inputs, so bound = ||J_f|| * distance is in f's output units when the distance is
measured in the same standardised input coordinates.

Two Lipschitz constraints, usable together: the hard cap `lipschitz` (networks.py: every layer's spectral
norm capped, the paper's Eq. 3) and the soft sampled penalty (`SoftLipschitz`, the CCIL reference's
`soft_sampling` constraint): for each training row z and `samples` draws xi ~ N(0, I), z' = z + eps * xi,
the loss gains weight * mean(relu(||f(z') - f(z)|| - K ||z' - z||)), i.e. it penalises sampled difference
quotients above K near the data. Here z, z' and f are the standardised coordinates above, so K means
what the cap's K means. (The reference computes the same quotient in mixed units, the normalised output
at z against the raw next state at z', and compares with K times ||xi|| instead of ||z' - z||; with its
weight 5e-4 the term is small either way.)
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from baselines.files import mlp_from_tensors, mlp_shapes, normalizer_shapes, read_mlp_model, write_mlp_model
from baselines.losses import squared_error_with_grad
from baselines.networks import MLP, forward_and_jacobian_norm, jacobian, jacobian_spectral_norm
from baselines.normalization import Normalizer
from baselines.numerics import single_threaded
from baselines.stacked import Problem, train_network
from baselines.training import (
    STREAM_DYNAMICS_BATCHES,
    STREAM_DYNAMICS_INIT,
    STREAM_DYNAMICS_PENALTY,
    generator,
)
from tasks.layout import Layout

KIND = "dynamics"


@dataclass(frozen=True)
class SoftLipschitz:
    """The soft sampled Lipschitz penalty (see the module docstring); `bound` = inf: none."""

    bound: float = math.inf
    weight: float = 5e-4
    eps: float = 3e-4
    samples: int = 5

    @property
    def active(self) -> bool:
        return math.isfinite(self.bound) and self.weight > 0

    def penalty(self, f: Callable[[torch.Tensor], torch.Tensor], z: torch.Tensor, rng: torch.Generator) -> torch.Tensor:
        """weight * mean over rows and draws of relu(||f(z + eps xi) - f(z)|| - bound * ||eps xi||)."""
        moved, step = self.draw(z, rng)
        return self.of_outputs(f(moved), f(z), step)

    def draw(self, z: torch.Tensor, rng: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        """The penalty's moved inputs z + eps xi (each row of z `samples` times, in order) and its steps eps xi."""
        step = torch.randn((len(z) * self.samples, z.shape[1]), generator=rng) * self.eps
        return z.repeat_interleave(self.samples, dim=0) + step, step

    def of_outputs(self, moved: torch.Tensor, still: torch.Tensor, step: torch.Tensor) -> torch.Tensor:
        """The penalty from f's outputs on `draw`'s moved inputs and on z itself (f(z), one row per row of z:
        the unmoved outputs are f(z)'s rows repeated, not a pass of their own)."""
        rise = torch.linalg.vector_norm(moved - still.repeat_interleave(self.samples, dim=0), dim=-1)
        return self.weight * torch.relu(rise - self.bound * torch.linalg.vector_norm(step, dim=-1)).mean()


class DynamicsModel:
    """A trained, frozen dynamics model."""

    def __init__(self, net: MLP, state_norm: Normalizer, action_norm: Normalizer, delta_norm: Normalizer,
                 obs_layout: Layout, act_layout: Layout, meta: dict[str, Any]):
        self.net, self.state_norm, self.action_norm, self.delta_norm = net, state_norm, action_norm, delta_norm
        self.obs_layout, self.act_layout = obs_layout, act_layout
        self.meta = meta  # lipschitz, train_mse, key (the hyperparameters), seed, task, num_demos

    @property
    def lipschitz(self) -> float:
        return float(self.meta["lipschitz"])

    @property
    def train_mse(self) -> float:
        return float(self.meta["train_mse"])

    def inputs(self, states: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """(s, a) in the standardised coordinates f sees."""
        return torch.cat([self.state_norm.normalize(states), self.action_norm.normalize(actions)], dim=-1)

    def _f(self, z: torch.Tensor) -> torch.Tensor:
        return self.net(z) * self.delta_norm.mask

    @torch.no_grad()
    def predict_delta(self, states: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """s' - s in physical units."""
        return self.delta_norm.denormalize(self._f(self.inputs(states, actions)))

    @torch.no_grad()
    def local_lipschitz(self, states: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """||J_f(s, a)||_2 per row, in the standardised coordinates."""
        return jacobian_spectral_norm(self.net, self.inputs(states, actions), self.delta_norm.mask)

    @torch.no_grad()
    def raw_step_lipschitz(self, states: torch.Tensor, actions: torch.Tensor, chunk: int = 512) -> torch.Tensor:
        """||J||_2 per row of the whole step s' = s + f(s, a) in the data's own units (raw s and a in, raw s'
        out): the coefficient the CCIL reference's `label-filtering` branch scores labels with (its
        `local_lipschitz_coeff` differentiates its `predict`, s + f, by raw inputs), not f's in the standardised
        coordinates (`local_lipschitz`)."""
        obs_dim = states.shape[1]
        in_scale = torch.cat([self.state_norm.scale, self.action_norm.scale]).double()
        out_scale = (self.delta_norm.scale * self.delta_norm.mask).double()
        identity = torch.eye(obs_dim, obs_dim + actions.shape[1], dtype=torch.float64)
        norms = []
        for s, a in zip(torch.split(states, chunk), torch.split(actions, chunk), strict=True):
            jac = jacobian(self.net, self.inputs(s, a), self.delta_norm.mask).double()
            step = identity + out_scale[None, :, None] * jac / in_scale[None, None, :]
            with single_threaded():  # LAPACK: reproducible at a fixed thread count only
                norms.append(torch.linalg.eigvalsh(step @ step.transpose(1, 2))[:, -1].clamp(min=0).sqrt())
        return torch.cat(norms) if norms else torch.zeros(0, dtype=torch.float64)

    @torch.no_grad()
    def predict_delta_and_local_lipschitz(self, states: torch.Tensor,
                                          actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Both at once (one forward pass gives the delta and the ReLU pattern of the Jacobian)."""
        out, local = forward_and_jacobian_norm(self.net, self.inputs(states, actions), self.delta_norm.mask)
        return self.delta_norm.denormalize(out), local

    @torch.no_grad()
    def mse(self, states: torch.Tensor, actions: torch.Tensor, next_states: torch.Tensor) -> float:
        """Mean squared error of the standardised delta over the dims that vary."""
        target = self.delta_norm.normalize(next_states - states) * self.delta_norm.mask
        err = (self._f(self.inputs(states, actions)) - target) ** 2
        return float(err.sum() / (len(states) * self.delta_norm.mask.sum().clamp(min=1)))

    def save(self, path: str | Path) -> Path:
        tensors: dict[str, torch.Tensor] = {}
        for name in ("state_norm", "action_norm", "delta_norm"):
            tensors |= getattr(self, name).state_dict(name)
        meta = dict(self.meta)
        if math.isinf(meta["lipschitz"]):
            meta["lipschitz"] = "inf"  # strict JSON
        return write_mlp_model(path, KIND, self.net, tensors, meta, self.obs_layout, self.act_layout)

    @classmethod
    def load(cls, path: str | Path) -> DynamicsModel:
        """The model saved in `path`; InputError (one line) for any file that is not exactly one."""
        tensors, meta, check, obs_layout, act_layout = read_mlp_model(path, KIND)
        sizes = check.net_sizes(meta, obs_layout.dim + act_layout.dim, obs_layout.dim)
        norms = {"state_norm": obs_layout.dim, "action_norm": act_layout.dim, "delta_norm": obs_layout.dim}
        shapes = mlp_shapes(sizes)
        for prefix, dim in norms.items():
            shapes |= normalizer_shapes(prefix, dim)
        check.tensors(tensors, shapes)
        for prefix in norms:
            check.normalizer(tensors, prefix)
        lipschitz = check.number(meta, "lipschitz", low=0, inf_ok=True)
        if lipschitz == 0:
            raise check.error("metadata 'lipschitz' is 0; expected a number > 0 or \"inf\"")
        check.number(meta, "train_mse", low=0)
        check.meta(meta, "key", dict, "the table of dynamics hyperparameters")
        net = mlp_from_tensors(sizes, tensors)
        meta = {k: v for k, v in meta.items() if k not in ("obs_layout", "act_layout", "net_sizes")}
        meta["lipschitz"] = lipschitz
        return cls(net, *(Normalizer.from_state_dict(tensors, n) for n in norms), obs_layout, act_layout, meta)


def fit_dynamics(obs: np.ndarray, actions: np.ndarray, next_obs: np.ndarray, obs_layout: Layout,
                 act_layout: Layout, *, hidden_sizes: tuple[int, ...], lipschitz: float, steps: int,
                 batch_size: int, lr: float, weight_decay: float, seed: int, meta: dict[str, Any],
                 epochs: int = 0, soft: SoftLipschitz | None = None, state_scale_floor: float = 0.0) -> DynamicsModel:
    """Train f on the transitions (MSE on the standardised delta, plus the soft penalty if `soft` is
    active), then freeze its Lipschitz cap. `epochs` > 0: that many epochs instead of `steps`.
    `state_scale_floor` > 0: the floor of the state standardisation's scale (`Normalizer.fit`'s `floor`)."""
    s = torch.as_tensor(obs, dtype=torch.float32)
    a = torch.as_tensor(actions, dtype=torch.float32)
    s_next = torch.as_tensor(next_obs, dtype=torch.float32)
    delta_norm = Normalizer.fit(next_obs.astype(np.float64) - obs.astype(np.float64))
    net = MLP([obs_layout.dim + act_layout.dim, *hidden_sizes, obs_layout.dim],
              generator(seed, STREAM_DYNAMICS_INIT), lipschitz=lipschitz)
    model = DynamicsModel(net, Normalizer.fit(obs, floor=state_scale_floor), Normalizer.fit(actions), delta_norm,
                          obs_layout, act_layout,
                          dict(meta, lipschitz=float(lipschitz)))
    z = model.inputs(s, a)
    target = delta_norm.normalize(s_next - s) * delta_norm.mask
    denominator = float(delta_norm.mask.sum().clamp(min=1))

    soft = soft if soft is not None and soft.active else None
    penalty_rng = generator(seed, STREAM_DYNAMICS_PENALTY) if soft is not None else None

    def mse(output: torch.Tensor, indices: torch.Tensor) -> torch.Tensor:
        return ((output * delta_norm.mask - target.index_select(0, indices)) ** 2).sum(-1).mean() / denominator

    def mse_grad(output: torch.Tensor, indices: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return squared_error_with_grad(output, target.index_select(0, indices), denominator, delta_norm.mask)

    loss_grad = None
    if soft is None:
        inputs, loss, extra_passes, loss_grad = (lambda indices: z.index_select(0, indices)), mse, (), mse_grad
    else:  # the network's other pass: on the penalty's moved rows (its unmoved ones are the batch's outputs)
        steps_drawn: list[torch.Tensor] = []

        def inputs(indices: torch.Tensor) -> tuple[torch.Tensor, ...]:
            rows = z.index_select(0, indices)
            moved, step = soft.draw(rows, penalty_rng)
            steps_drawn[:] = [step]
            return rows, moved

        def loss(outputs: tuple[torch.Tensor, ...], indices: torch.Tensor) -> torch.Tensor:
            output, moved = outputs
            return mse(output, indices) + soft.of_outputs(moved * delta_norm.mask, output * delta_norm.mask,
                                                          steps_drawn[0])

        extra_passes = (soft.samples,)

    net.train()
    train_network(Problem(net, inputs, loss, len(s), steps=steps, batch_size=batch_size, lr=lr,
                          weight_decay=weight_decay, batches=generator(seed, STREAM_DYNAMICS_BATCHES),
                          what="dynamics model", epochs=epochs, project=True, extra_passes=extra_passes,
                          loss_grad=loss_grad))
    net.freeze()
    model.meta["train_mse"] = model.mse(s, a, s_next)
    return model
