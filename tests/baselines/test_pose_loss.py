import math

import torch

from baselines.losses import ActionLoss, quaternion_angle
from tasks.layout import Layout

POSE = Layout.build(("target_pos", 3, "position"), ("target_quat", 4, "quaternion"), ("target_opening", 1, "opening"))


def _quat(axis, angle):
    axis = torch.tensor(axis, dtype=torch.float64)
    axis = axis / axis.norm()
    return torch.cat([torch.tensor([math.cos(angle / 2)], dtype=torch.float64), axis * math.sin(angle / 2)])


def test_angle_is_zero_for_q_and_minus_q():
    q = _quat([1, 2, 3], 0.7)
    assert quaternion_angle(q, -q).item() < 1e-6
    assert quaternion_angle(q, q).item() < 1e-6


def test_quarter_turn_is_pi_over_2_and_loss_pi_squared_over_4():
    q1 = _quat([0, 0, 1], 0.3)
    q2 = _quat([0, 0, 1], 0.3 + math.pi / 2)
    assert abs(quaternion_angle(q1, q2).item() - math.pi / 2) < 1e-9
    loss = ActionLoss(POSE, position_weight=10, rotation_weight=1, opening_weight=10)
    a1 = torch.cat([torch.zeros(3, dtype=torch.float64), q1, torch.zeros(1, dtype=torch.float64)])[None]
    a2 = torch.cat([torch.zeros(3, dtype=torch.float64), q2, torch.zeros(1, dtype=torch.float64)])[None]
    assert abs(loss(a1, a2).item() - math.pi**2 / 4) < 1e-9


def test_angle_matches_arccos_form_for_random_rotations():
    g = torch.Generator().manual_seed(0)
    q1 = torch.nn.functional.normalize(torch.randn(100, 4, generator=g, dtype=torch.float64), dim=1)
    q2 = torch.nn.functional.normalize(torch.randn(100, 4, generator=g, dtype=torch.float64), dim=1)
    reference = 2 * torch.arccos((q1 * q2).sum(1).abs().clamp(max=1))
    assert torch.allclose(quaternion_angle(q1, q2), reference, atol=1e-9)


def test_gradient_is_finite_at_zero_angle():
    q = _quat([1, 0, 0], 0.4).float()[None]
    pred = q.clone().requires_grad_(True)
    theta = quaternion_angle(pred, q)
    (theta**2).sum().backward()
    assert torch.isfinite(pred.grad).all()


def test_weights_apply_per_part_and_plain_mse_without_quaternion():
    loss = ActionLoss(POSE, position_weight=10, rotation_weight=1, opening_weight=10)
    q = _quat([0, 0, 1], 0.0).float()
    target = torch.cat([torch.zeros(3), q, torch.zeros(1)])[None]
    pred = target.clone()
    pred[0, 0] = 0.5  # position error 0.5 -> 10 * 0.25
    pred[0, 7] = 0.2  # opening error 0.2 -> 10 * 0.04
    assert abs(loss(pred, target).item() - (2.5 + 0.4)) < 1e-6
    flat = ActionLoss(Layout.build(("u", 3, "vector")))
    assert not flat.pose
    assert abs(flat(torch.tensor([[1.0, 2.0, 3.0]]), torch.zeros(1, 3)).item() - 14 / 3) < 1e-6
