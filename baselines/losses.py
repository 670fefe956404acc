"""Action losses: the paper's pose loss when the action has a quaternion part, else plain MSE.

Pose loss (paper Eq. 6): w_x ||x - x'||^2 + w_q theta^2 + w_c (c - c')^2 per sample, averaged over the
batch. Positions and openings are compared in the normalised coordinates the network predicts (so the
weights do not depend on the task's units); theta is the rotation angle in radians between the unit
quaternions q and q', computed as 2 atan2(||vec(q^-1 q')||, |w(q^-1 q')|): q and -q give theta = 0, and
the gradient is finite at theta = 0 (arccos of a dot product has an infinite slope there). Action parts of
other kinds (scalar, vector) add their squared error with weight 1.
"""

from __future__ import annotations

import torch

from tasks.layout import Layout


def quaternion_angle(q1: torch.Tensor, q2: torch.Tensor) -> torch.Tensor:
    """Rotation angle in [0, pi] between unit quaternions (w-x-y-z) [..., 4]; q ~ -q."""
    w1, v1 = q1[..., :1], q1[..., 1:]
    w2, v2 = q2[..., :1], q2[..., 1:]
    # relative rotation conj(q1) * q2 = (w1 w2 + v1.v2, w1 v2 - w2 v1 - v1 x v2)
    w = w1[..., 0] * w2[..., 0] + (v1 * v2).sum(-1)
    vec = w1 * v2 - w2 * v1 - torch.linalg.cross(v1, v2)
    return 2 * torch.atan2(torch.linalg.vector_norm(vec, dim=-1), w.abs())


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

    def __call__(self, predicted: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        squared = (predicted - target) ** 2
        if not self.pose:
            return squared.mean()
        per_sample = (squared * self.weights).sum(-1)
        for part in self.quaternions:
            theta = quaternion_angle(predicted[:, part], target[:, part])
            per_sample = per_sample + self.rotation_weight * theta**2
        return per_sample.mean()
