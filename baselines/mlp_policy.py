"""The trained policy of every method here: observations -> MLP -> actions, and its training.

Coordinates: observations are standardised (normalization.py); the network predicts the non-quaternion
action dims standardised and each quaternion part raw, renormalised to unit length at the output (a
constant action dim is fixed to its mean). With `action_head = "tanh"` the non-quaternion action dims are
instead min-max scaled to [-1, 1] over the data and the network's output there goes through tanh, so the
policy never leaves the demonstrated range (the CCIL reference's and d3rlpy's head; on bounded actions
such as Hopper's, which the expert often saturates, it matters: see baselines/README.md). The loss
(losses.py) is taken in these output coordinates.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from baselines.config import ACTION_HEADS, PolicyConfig
from baselines.files import mlp_from_tensors, mlp_shapes, normalizer_shapes, read_mlp_model, write_mlp_model
from baselines.losses import ActionLoss, quaternion_columns, quaternion_dims
from baselines.networks import MLP
from baselines.normalization import Normalizer
from baselines.stacked import Problem, train_network
from baselines.training import STREAM_HOLDOUT, STREAM_POLICY_BATCHES, STREAM_POLICY_INIT, generator
from tasks.errors import InputError
from tasks.layout import Layout

KIND = "policy"

Backward = Callable[[torch.Tensor], torch.Tensor]


def unit_quaternions(x: torch.Tensor, layout: Layout) -> torch.Tensor:
    """x with every quaternion part of `layout` scaled to unit length (out of place: autograd-safe)."""
    parts = layout.of_kind("quaternion")
    if not parts:
        return x
    scale = torch.ones_like(x)
    for part in parts:
        norm = torch.linalg.vector_norm(x[..., part.slice], dim=-1, keepdim=True).clamp(min=1e-12)
        scale = torch.cat([scale[..., :part.start], (1 / norm).expand_as(x[..., part.slice]),
                           scale[..., part.stop:]], dim=-1)
    return x * scale


def unit_quaternions_with_backward(x: torch.Tensor, layout: Layout) -> tuple[torch.Tensor, Backward]:
    """`unit_quaternions(x, layout)` [B, D] and its backward by hand (a gradient with respect to the result ->
    one with respect to x, as autograd's: no gradient through a norm below the clamp at 1e-12; in place)."""
    parts = layout.of_kind("quaternion")
    if not parts:
        return x, lambda grad: grad
    dims = quaternion_columns(layout)
    raw = x[:, dims].unflatten(-1, (-1, 4))
    norm = torch.linalg.vector_norm(raw, dim=-1, keepdim=True)
    inverse = norm.clamp(min=1e-12).reciprocal_()
    unit = raw * inverse
    out = x.clone()
    out[:, dims] = unit.flatten(-2)

    def backward(grad: torch.Tensor) -> torch.Tensor:
        grad_unit = grad[:, dims].unflatten(-1, (-1, 4))
        # d(u / max(|u|, 1e-12)) = (d - unit (unit . d)) / |u| above the clamp, d / 1e-12 below it
        along = torch.linalg.vecdot(grad_unit, unit).unsqueeze_(-1).masked_fill_(norm < 1e-12, 0.0)
        grad[:, dims] = (grad_unit - unit * along).mul_(inverse).flatten(-2)
        return grad

    return out, backward


class MLPPolicy:
    """A deterministic, stateless policy (implements tasks.policy.Policy)."""

    def __init__(self, net: MLP, obs_norm: Normalizer, act_norm: Normalizer, obs_layout: Layout,
                 act_layout: Layout, meta: dict[str, Any], action_head: str = "linear"):
        self.net, self.obs_norm, self.act_norm = net, obs_norm, act_norm
        self.obs_layout, self.act_layout = obs_layout, act_layout
        self.meta = meta  # method, method_version, config, task, num_demos, seed, ...
        self.action_head = action_head
        squashed = torch.ones(act_layout.dim, dtype=torch.bool)
        squashed[quaternion_dims(act_layout)] = False
        self._squashed = squashed if action_head == "tanh" else None

    def output(self, obs_normalized: torch.Tensor) -> torch.Tensor:
        """Predictions in output coordinates (what the loss compares)."""
        return self.head(self.net(obs_normalized))

    def head(self, y: torch.Tensor) -> torch.Tensor:
        """The network's raw output `y` in output coordinates."""
        if self._squashed is not None:
            y = torch.where(self._squashed, torch.tanh(y), y)
        return unit_quaternions(y * self.act_norm.mask, self.act_layout)

    def head_with_backward(self, y: torch.Tensor) -> tuple[torch.Tensor, Backward]:
        """`head(y)` and its backward by hand (a gradient with respect to the head's output -> one with
        respect to y, as autograd's)."""
        if self._squashed is not None:
            squashed = torch.tanh(y)
            slope = torch.where(self._squashed, 1 - squashed * squashed, 1.0).mul_(self.act_norm.mask)
            y = torch.where(self._squashed, squashed, y)
        else:
            slope = self.act_norm.mask
        out, unit_backward = unit_quaternions_with_backward(y * self.act_norm.mask, self.act_layout)
        return out, lambda grad: unit_backward(grad).mul_(slope)

    def reset(self, num_envs: int, seed: int | None = None) -> None:
        """Stateless: nothing to reset."""

    @torch.no_grad()
    def act(self, observations: np.ndarray, env_ids: np.ndarray | None = None) -> np.ndarray:
        obs = torch.as_tensor(np.asarray(observations, dtype=np.float32))
        if obs.ndim != 2 or obs.shape[1] != self.obs_layout.dim:
            raise ValueError(f"observations of shape {tuple(obs.shape)}; expected [b, {self.obs_layout.dim}]")
        actions = self.act_norm.denormalize(self.output(self.obs_norm.normalize(obs)))
        return unit_quaternions(actions, self.act_layout).numpy().astype(np.float32)

    def save(self, path: str | Path) -> Path:
        tensors = self.obs_norm.state_dict("obs_norm") | self.act_norm.state_dict("act_norm")
        return write_mlp_model(path, KIND, self.net, tensors, self.meta, self.obs_layout, self.act_layout,
                               action_head=self.action_head)

    @classmethod
    def load(cls, path: str | Path) -> MLPPolicy:
        """The policy saved in `path`; InputError (one line) for any file that is not exactly one."""
        tensors, meta, check, obs_layout, act_layout = read_mlp_model(path, KIND)
        sizes = check.net_sizes(meta, obs_layout.dim, act_layout.dim)
        check.tensors(tensors, mlp_shapes(sizes) | normalizer_shapes("obs_norm", obs_layout.dim)
                      | normalizer_shapes("act_norm", act_layout.dim))
        for prefix in ("obs_norm", "act_norm"):
            check.normalizer(tensors, prefix)
        # What callers read from it (evaluate checks the task it was trained on).
        check.meta(meta, "method", str, "a method name")
        check.meta(meta, "task", (str, type(None)), "a task name or null")
        check.meta(meta, "task_version", (int, type(None)), "an integer or null")
        net = mlp_from_tensors(sizes, tensors)
        action_head = meta.get("action_head", "linear")  # files written before the option: linear
        if action_head not in ACTION_HEADS:
            raise check.error(f"metadata 'action_head' is {action_head!r}; expected one of {list(ACTION_HEADS)}")
        meta = {k: v for k, v in meta.items() if k not in ("obs_layout", "act_layout", "net_sizes", "action_head")}
        return cls(net, Normalizer.from_state_dict(tensors, "obs_norm"),
                   Normalizer.from_state_dict(tensors, "act_norm"), obs_layout, act_layout, meta, action_head)


def fit_policy(obs: np.ndarray, actions: np.ndarray, obs_layout: Layout, act_layout: Layout,
               config: PolicyConfig, seed: int, meta: dict[str, Any], *, stats_from: int | None = None,
               noise_std: float | np.ndarray = 0.0, noise_fraction: float = 0.0,
               demo_index: np.ndarray | None = None, noise_in_obs_units: bool = False,
               num_expert: int | None = None, noise_kind: str = "gaussian") -> MLPPolicy:
    """Train an MLPPolicy on (obs, actions) rows, equally weighted.

    `stats_from`: normalisation statistics from the first `stats_from` rows only (CCIL: the expert rows,
    so that with no labels its policy is BC's bit for bit). `noise_std`: Gaussian noise of this standard
    deviation is added to the standardised observations of the first round(noise_fraction * batch) rows
    of each minibatch (NoiseBC); with `noise_in_obs_units`, `noise_std` is one std per observation dim in
    observation units, divided here by the data's std (obs_norm.scale) into the standardised units the noise
    is added in (recorded as meta["noise_std_applied"]); `noise_kind` "uniform": noise drawn from [0, noise_std)
    instead (the CCIL reference's NoiseBC, `CustomBC.py`: non-negative, on its standardised observations). `demo_index`: the demo of every row (a label: its source state's), for
    `config.holdout_fraction` > 0: the rows of the held-out demos (`held_out_rows`) are left out of training
    and their expert rows' loss (no noise) is passed to the loss curves (`baselines.training.train`); the
    expert rows are the first `num_expert` (default: `stats_from`, else all), the rest labels.
    """
    n = stats_from if stats_from is not None else len(obs)
    expert_rows = num_expert if num_expert is not None else n
    held_obs = held_actions = None
    if config.holdout_fraction > 0:
        if demo_index is None:
            raise ValueError("fit_policy: holdout_fraction > 0 needs the demo_index of every row")
        held = held_out_rows(np.asarray(demo_index), config.holdout_fraction, seed)
        expert = np.arange(len(obs)) < (num_expert if num_expert is not None else n)
        held_obs, held_actions = obs[held & expert], actions[held & expert]
        meta = dict(meta, held_out_demos=sorted(int(d) for d in np.unique(np.asarray(demo_index)[held])))
        n = int((~held[:n]).sum())  # the statistics' rows that remain (they come first)
        expert_rows = int((~held & expert).sum())
        obs, actions = obs[~held], actions[~held]
    # Quaternion parts are unit-norm already; standardising a nearly constant one (an upright gear: std
    # 4e-5) turned a 1-degree tilt into -4 sigma and a tipped gear into -4000 (BC's outputs went wild).
    obs_norm = Normalizer.fit(obs[:n], skip=quaternion_dims(obs_layout))
    act_norm = Normalizer.fit(actions[:n], skip=quaternion_dims(act_layout),
                              by="range" if config.action_head == "tanh" else "std")
    obs_t = obs_norm.normalize(torch.as_tensor(obs, dtype=torch.float32))
    target = unit_quaternions(act_norm.normalize(torch.as_tensor(actions, dtype=torch.float32)), act_layout)
    net = MLP([obs_layout.dim, *config.hidden_sizes, act_layout.dim], generator(seed, STREAM_POLICY_INIT))
    policy = MLPPolicy(net, obs_norm, act_norm, obs_layout, act_layout, meta, config.action_head)
    loss_fn = ActionLoss(act_layout, config.position_weight, config.rotation_weight, config.opening_weight)
    batches = generator(seed, STREAM_POLICY_BATCHES)
    num_noisy = round(noise_fraction * config.batch_size) if np.any(np.asarray(noise_std) > 0) else 0
    if noise_in_obs_units:  # one std per dim: into standardised units (a dim left unscaled keeps its own)
        applied = np.asarray(noise_std, dtype=np.float64) / obs_norm.scale.double().numpy()
        policy.meta = dict(policy.meta, noise_std_applied=[float(v) for v in applied])
        noise_std = torch.as_tensor(applied, dtype=torch.float32)

    def inputs(indices: torch.Tensor) -> torch.Tensor:
        x = obs_t.index_select(0, indices)  # the rows of x[indices], faster than indexing
        if num_noisy:
            draw = torch.rand if noise_kind == "uniform" else torch.randn
            noise = draw(num_noisy, x.shape[1], generator=batches) * noise_std
            x = torch.cat([x[:num_noisy] + noise, x[num_noisy:]])
        return x

    def loss(output: torch.Tensor, indices: torch.Tensor) -> torch.Tensor:
        return loss_fn(policy.head(output), target.index_select(0, indices))

    def loss_grad(output: torch.Tensor, indices: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        predicted, backward = policy.head_with_backward(output)
        value, grad = loss_fn.with_grad(predicted, target.index_select(0, indices))
        return value, backward(grad)

    held_out = None
    if held_obs is not None:
        held_x = obs_norm.normalize(torch.as_tensor(held_obs, dtype=torch.float32))
        held_target = unit_quaternions(act_norm.normalize(torch.as_tensor(held_actions, dtype=torch.float32)),
                                       act_layout)

        @torch.no_grad()
        def held_out() -> float:
            return float(loss_fn(policy.output(held_x), held_target))

    net.train()
    train_network(Problem(net, inputs, loss, len(obs), steps=config.policy_steps(len(obs), expert_rows),
                          batch_size=config.batch_size, lr=config.lr, weight_decay=config.weight_decay,
                          batches=batches, what=f"{meta.get('method', '')} policy", epochs=config.train_epochs,
                          held_out=held_out, loss_grad=loss_grad))
    net.eval()
    return policy


def held_out_rows(demo_index: np.ndarray, fraction: float, seed: int) -> np.ndarray:
    """Which rows belong to the held-out demos: round(fraction x demos) whole demos (at least 1, at most
    all but 1), drawn without replacement from the training seed's own stream (STREAM_HOLDOUT)."""
    demos = np.unique(demo_index)
    if len(demos) < 2:
        raise InputError(f"holdout_fraction = {fraction}: needs at least 2 demos to hold one out "
                         f"(the data has {len(demos)})")
    count = min(len(demos) - 1, max(1, round(fraction * len(demos))))
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), STREAM_HOLDOUT]))
    return np.isin(demo_index, rng.choice(demos, size=count, replace=False))
