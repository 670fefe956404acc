"""Action losses: the paper's pose loss when the action has a quaternion part, else plain MSE.

Pose loss (paper Eq. 6): w_x ||x - x'||^2 + w_q theta^2 + w_c (c - c')^2 per sample, averaged over the
batch. Positions and openings are compared in the normalised coordinates the network predicts (so the
weights do not depend on the task's units); theta is the rotation angle in radians between the unit
quaternions q and q', computed as 2 atan2(||vec(q^-1 q')||, |w(q^-1 q')|): q and -q give theta = 0, and
the gradient is finite at theta = 0 (arccos of a dot product has an infinite slope there). Action parts of
other kinds (scalar, vector) add their squared error with weight 1.

Every loss here also gives its gradient by hand (`with_grad`: a few vectorised operations, no autograd
graph; the training loop's `Problem.loss_grad`): the same numbers as autograd's backward of the loss to
float rounding (tests/baselines/test_loss_grad.py), with autograd's subgradients at the singular points.
"""

from __future__ import annotations

import torch

from tasks.layout import Layout


def quaternion_dims(layout: Layout) -> list[int]:
    return [i for part in layout.of_kind("quaternion") for i in range(part.start, part.stop)]


def quaternion_columns(layout: Layout) -> slice | torch.Tensor:
    """The columns of `layout`'s quaternion parts (at least one), for x[:, columns].unflatten(-1, (-1, 4)):
    a slice (a view) when the parts are adjacent, else their indices."""
    dims = quaternion_dims(layout)
    return slice(dims[0], dims[-1] + 1) if dims == list(range(dims[0], dims[-1] + 1)) else torch.tensor(dims)


def squared_error_with_grad(output: torch.Tensor, target: torch.Tensor, per_row: float,
                             mask: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """((output * mask - target) ** 2).sum(-1).mean() / per_row (no mask: 1) and its gradient with respect
    to `output` [B, D], by hand."""
    error = output * mask - target if mask is not None else output - target
    flat = error.reshape(-1)
    value = torch.dot(flat, flat) / (len(output) * per_row)
    grad = error * (2 / (len(output) * per_row))
    return value, grad if mask is None else grad.mul_(mask)


def quaternion_angle(q1: torch.Tensor, q2: torch.Tensor) -> torch.Tensor:
    """Rotation angle in [0, pi] between unit quaternions (w-x-y-z) [..., 4]; q ~ -q."""
    w1, v1 = q1[..., :1], q1[..., 1:]
    w2, v2 = q2[..., :1], q2[..., 1:]
    # relative rotation conj(q1) * q2 = (w1 w2 + v1.v2, w1 v2 - w2 v1 - v1 x v2)
    w = w1[..., 0] * w2[..., 0] + (v1 * v2).sum(-1)
    vec = w1 * v2 - w2 * v1 - torch.linalg.cross(v1, v2)
    return 2 * torch.atan2(torch.linalg.vector_norm(vec, dim=-1), w.abs())


# conj(q1) * q2 is linear in q1: R(q2) q1, R's entries q2's own (w-x-y-z) at these places with these signs
_RELATIVE_INDEX = torch.tensor([0, 1, 2, 3, 1, 0, 3, 2, 2, 3, 0, 1, 3, 2, 1, 0])
_RELATIVE_SIGNS = torch.tensor([1., 1, 1, 1, 1, -1, -1, 1, 1, 1, -1, -1, 1, -1, 1, -1])


def quaternion_angle_with_grad(q1: torch.Tensor, q2: torch.Tensor,
                               weight: float) -> tuple[torch.Tensor, torch.Tensor]:
    """`quaternion_angle(q1, q2)` [...] and the gradient of sum(weight * theta^2) with respect to q1 [..., 4],
    by hand, as autograd takes it: zero where ||vec|| = 0 (the norm's), where w = 0 (|w|'s) and where both
    are (atan2's at (0, 0): a zero quaternion)."""
    relative = torch.index_select(q2, -1, _RELATIVE_INDEX).mul_(_RELATIVE_SIGNS).unflatten(-1, (4, 4))
    rel = (relative @ q1.unsqueeze(-1)).squeeze(-1)  # conj(q1) * q2: (w, vec)
    w, vec = rel[..., 0], rel[..., 1:]
    n, a = torch.linalg.vector_norm(vec, dim=-1), w.abs()
    theta = 2 * torch.atan2(n, a)
    # d(weight theta^2) = 4 weight theta d atan2(n, a), d atan2 = (a dn - n da) / (n^2 + a^2)
    radius = torch.linalg.vecdot(rel, rel)
    slope = torch.where(radius > 0, theta * (4 * weight) / radius, 0.0)
    along = (slope * a / n).masked_fill_(n == 0, 0.0)
    grad_rel = torch.cat([(slope * n * w.sign()).neg_().unsqueeze(-1), along.unsqueeze(-1) * vec], dim=-1)
    return theta, (grad_rel.unsqueeze(-2) @ relative).squeeze(-2)


class ActionLoss:
    """Loss between predicted and target actions, both [B, act_dim] in the policy's output coordinates
    (non-quaternion dims normalised, quaternion dims raw; predictions' quaternions already unit)."""

    def __init__(self, layout: Layout, position_weight: float = 10.0, rotation_weight: float = 1.0,
                 opening_weight: float = 10.0):
        self.quaternions = [p.slice for p in layout.of_kind("quaternion")]
        self.pose = bool(self.quaternions)
        weights = torch.ones(layout.dim)
        if self.pose:
            for part in layout.parts:
                if part.kind == "position":
                    weights[part.slice] = position_weight
                elif part.kind == "opening":
                    weights[part.slice] = opening_weight
                elif part.kind == "quaternion":
                    weights[part.slice] = 0.0  # counted through theta below
        self.weights = weights
        self.rotation_weight = rotation_weight
        self.dim = layout.dim
        self._quaternion_columns = quaternion_columns(layout) if self.pose else None

    def __call__(self, predicted: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        squared = (predicted - target) ** 2
        if not self.pose:
            return squared.mean()
        per_sample = (squared * self.weights).sum(-1)
        for part in self.quaternions:
            theta = quaternion_angle(predicted[:, part], target[:, part])
            per_sample = per_sample + self.rotation_weight * theta**2
        return per_sample.mean()

    def with_grad(self, predicted: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """`self(predicted, target)` and its gradient with respect to `predicted`, by hand (see the module
        docstring); the quaternion parts of `predicted` unit (theta's gradient is then that of the angle
        between the rotations whatever their lengths)."""
        if not self.pose:
            return squared_error_with_grad(predicted, target, self.dim)
        rows = len(predicted)
        error = predicted - target
        weighted = error * self.weights
        squared = torch.dot(weighted.reshape(-1), error.reshape(-1))
        dims = self._quaternion_columns
        theta, grad_q = quaternion_angle_with_grad(predicted[:, dims].unflatten(-1, (-1, 4)),
                                                   target[:, dims].unflatten(-1, (-1, 4)),
                                                   self.rotation_weight / rows)
        grad = weighted.mul_(2 / rows)  # zero in the quaternion dims: their weight is 0
        grad[:, dims] = grad_q.flatten(-2)
        return (squared + self.rotation_weight * torch.linalg.vecdot(theta.flatten(), theta.flatten())) / rows, grad
