"""The losses' gradients by hand (`with_grad`, `MLPPolicy.head_with_backward`, `Problem.loss_grad`) are
autograd's to float rounding, with autograd's subgradients at the singular points, and a network trained on
them trains as one trained by autograd's backward of the same loss."""

import math

import pytest
import torch

from baselines.losses import ActionLoss, quaternion_dims, squared_error_with_grad
from baselines.mlp_policy import MLPPolicy, unit_quaternions, unit_quaternions_with_backward
from baselines.networks import MLP
from baselines.normalization import Normalizer
from baselines.stacked import Problem, grouped, train_network
from baselines.training import generator
from tasks.layout import Layout

POSE = Layout.build(("pos", 3, "position"), ("quat", 4, "quaternion"), ("opening", 1, "opening"))
# two quaternion parts, not adjacent (gathered, not a view), and a part of another kind
TWO_ARMS = Layout.build(("quat_a", 4, "quaternion"), ("pos", 3, "position"), ("quat_b", 4, "quaternion"),
                        ("extra", 2, "vector"))
FLAT = Layout.build(("u", 5, "vector"))


def _policy(layout: Layout, head: str, dtype=torch.float32) -> MLPPolicy:
    mask = torch.ones(layout.dim, dtype=dtype)
    # a constant action dim (a position or a vector one: quaternion dims are never masked)
    mask[next(i for i in range(layout.dim) if i not in quaternion_dims(layout))] = 0.0
    act_norm = Normalizer(torch.zeros(layout.dim), torch.ones(layout.dim), mask)
    policy = MLPPolicy(MLP([3, 4, layout.dim], generator(0, 0)), Normalizer.identity(3), act_norm,
                       Layout.build(("o", 3, "vector")), layout, {}, head)
    return policy


def _singular_rows(layout: Layout, dtype, tiny: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    """Raw outputs and targets whose quaternion parts sit at the loss's singular and near-singular points (the
    first 6 exactly: a zero gradient), and with `tiny` one below the unit normalisation's clamp (its huge
    gradient, 1e12 times the rotation's, compared in float64 only)."""
    cases = []  # (raw quaternion, target quaternion)
    half = torch.tensor([0.5, 0.5, 0.5, 0.5], dtype=dtype)
    east = torch.tensor([1.0, 0.0, 0.0, 0.0], dtype=dtype)
    north = torch.tensor([0.0, 1.0, 0.0, 0.0], dtype=dtype)
    cases += [(half, half), (east * 3, east), (half * 0.25, -half),  # q2 = q1, q2 = -q1 (vec exactly 0)
              (east, north), (half, torch.tensor([0.5, -0.5, 0.5, -0.5], dtype=dtype)),  # w = 0 (theta = pi)
              (torch.zeros(4, dtype=dtype), half),  # a zero quaternion (atan2 at (0, 0))
              (half + 1e-4 * torch.tensor([1.0, -2.0, 0.5, 0.0], dtype=dtype), half),  # near q2 = q1
              (east + 1e-4 * north, -east),  # near q2 = -q1
              (torch.tensor([1e-4, 1.0, 0.3, -0.2], dtype=dtype), east)]  # near w = 0
    if tiny:
        cases.append((torch.tensor([1e-13, 2e-13, 0.0, 0.0], dtype=dtype), east))
    g = torch.Generator().manual_seed(5)
    raw = torch.randn(len(cases), layout.dim, generator=g, dtype=dtype)
    target = torch.randn(len(cases), layout.dim, generator=g, dtype=dtype)
    for part in layout.of_kind("quaternion"):
        for row, (q, t) in enumerate(cases):
            raw[row, part.slice], target[row, part.slice] = q, t
    return raw, target


def _both(layout: Layout, head: str, raw: torch.Tensor, target: torch.Tensor):
    """(value, gradient w.r.t. the raw output) by autograd through `head` and ActionLoss, and by hand."""
    policy, loss = _policy(layout, head, raw.dtype), ActionLoss(layout, 10.0, 1.5, 7.0)
    target = unit_quaternions(target, layout)
    leaf = raw.clone().requires_grad_()
    value = loss(policy.head(leaf), target)
    value.backward()
    predicted, backward = policy.head_with_backward(raw)
    assert torch.equal(predicted, policy.head(raw).detach()) or torch.allclose(predicted, policy.head(raw).detach(),
                                                                               rtol=1e-6, atol=1e-7)
    hand_value, hand_grad = loss.with_grad(predicted, target)
    return (value.detach(), leaf.grad), (hand_value, backward(hand_grad))


LAYOUTS = pytest.mark.parametrize("layout", [POSE, TWO_ARMS, FLAT], ids=["pose", "two quaternions", "no quaternion"])
HEADS = pytest.mark.parametrize("head", ["linear", "tanh"])


@LAYOUTS
@HEADS
def test_the_policy_loss_gradient_by_hand_is_autograds(layout, head):
    g = torch.Generator().manual_seed(1)
    singular_raw, singular_target = _singular_rows(layout, torch.float32)
    raw = torch.cat([torch.randn(64, layout.dim, generator=g) * 2, singular_raw])
    target = torch.cat([torch.randn(64, layout.dim, generator=g), singular_target])
    (value, grad), (hand_value, hand_grad) = _both(layout, head, raw, target)
    assert torch.allclose(hand_value, value, rtol=1e-6)
    scale = grad.abs().max()
    assert scale > 0 and torch.isfinite(hand_grad).all()
    # float32 rounding: relative 1e-5 of the gradient's size (a near-singular row's tiny gradient points
    # along its rounding error, in either computation)
    assert torch.allclose(hand_grad, grad, rtol=1e-5, atol=1e-5 * float(scale))


@LAYOUTS
@HEADS
def test_the_policy_loss_gradient_by_hand_takes_autograds_subgradients(layout, head):
    """In float64 the formulas are autograd's to 1e-10, and at the singular points exactly its choices."""
    g = torch.Generator().manual_seed(2)
    singular_raw, singular_target = _singular_rows(layout, torch.float64, tiny=True)
    raw = torch.cat([torch.randn(32, layout.dim, generator=g, dtype=torch.float64), singular_raw])
    target = torch.cat([torch.randn(32, layout.dim, generator=g, dtype=torch.float64), singular_target])
    (value, grad), (hand_value, hand_grad) = _both(layout, head, raw, target)
    assert torch.allclose(hand_value, value, rtol=1e-12)
    assert torch.allclose(hand_grad, grad, rtol=1e-10, atol=1e-12)
    if layout.of_kind("quaternion"):
        dims = quaternion_dims(layout)
        exact = slice(32, 32 + 6)  # q2 = q1, q2 = -q1, w = 0, the zero quaternion
        assert torch.equal(grad[exact][:, dims], torch.zeros_like(grad[exact][:, dims]))
        assert torch.equal(hand_grad[exact][:, dims].abs(), grad[exact][:, dims].abs())


@pytest.mark.parametrize("layout", [POSE, TWO_ARMS], ids=["pose", "two quaternions"])
def test_the_unit_normalisation_backward_by_hand_is_autograds_through_its_clamp(layout):
    """With any upstream gradient (the pose loss's is orthogonal to the quaternion: it cannot tell)."""
    g = torch.Generator().manual_seed(4)
    x = torch.randn(40, layout.dim, generator=g, dtype=torch.float64)
    for part in layout.of_kind("quaternion"):
        x[:3, part.slice] = torch.tensor([[0.0, 0, 0, 0], [1e-13, -2e-13, 0, 0], [1e-12, 0, 0, 0]])
    upstream = torch.randn(40, layout.dim, generator=g, dtype=torch.float64)
    leaf = x.clone().requires_grad_()
    (unit_quaternions(leaf, layout) * upstream).sum().backward()
    out, backward = unit_quaternions_with_backward(x, layout)
    assert torch.allclose(out, unit_quaternions(x, layout), rtol=1e-14, atol=0)
    assert torch.allclose(backward(upstream.clone()), leaf.grad, rtol=1e-10, atol=0)


def test_the_masked_mse_gradient_by_hand_is_autograds():
    g = torch.Generator().manual_seed(3)
    output, target = torch.randn(50, 6, generator=g), torch.randn(50, 6, generator=g)
    mask = torch.tensor([1.0, 1, 0, 1, 1, 0])
    target = target * mask
    leaf = output.clone().requires_grad_()
    value = ((leaf * mask - target) ** 2).sum(-1).mean() / 4.0
    value.backward()
    hand_value, hand_grad = squared_error_with_grad(output, target, 4.0, mask)
    assert torch.allclose(hand_value, value.detach(), rtol=1e-6)
    assert torch.allclose(hand_grad, leaf.grad, rtol=1e-5, atol=1e-8)
    assert torch.equal(hand_grad[:, 2], torch.zeros(50))


def _policy_problem(seed: int, by_hand: bool, layout: Layout = POSE, head: str = "tanh") -> Problem:
    """A policy's training as fit_policy poses it (its head, ActionLoss), with or without the hand gradient."""
    x = torch.randn(300, 6, generator=generator(seed, 0))
    target = unit_quaternions(torch.randn(300, layout.dim, generator=generator(seed, 1)), layout)
    policy = _policy(layout, head)
    policy.net = MLP([6, 32, 32, layout.dim], generator(seed, 2))
    loss_fn = ActionLoss(layout, 10.0, 1.0, 10.0)

    def loss_grad(output, i):
        predicted, backward = policy.head_with_backward(output)
        value, grad = loss_fn.with_grad(predicted, target.index_select(0, i))
        return value, backward(grad)

    return Problem(policy.net, lambda i: x.index_select(0, i),
                   lambda output, i: loss_fn(policy.head(output), target.index_select(0, i)), 300, steps=40,
                   batch_size=64, lr=1e-2, weight_decay=1e-4, batches=generator(seed, 3), what="policy",
                   loss_grad=loss_grad if by_hand else None)


@pytest.mark.parametrize("layout, head", [(POSE, "tanh"), (POSE, "linear"), (FLAT, "tanh")],
                         ids=["pose tanh", "pose linear", "no quaternion tanh"])
def test_a_policy_trained_on_the_hand_gradient_trains_as_by_autograd(layout, head):
    reference, hand = _policy_problem(0, False, layout, head), _policy_problem(0, True, layout, head)
    train_network(reference)
    train_network(hand)
    for a, b in zip(reference.net.parameters(), hand.net.parameters(), strict=True):
        assert torch.allclose(a, b, rtol=1e-5, atol=1e-6)
    untrained = MLP([6, 32, 32, layout.dim], generator(0, 2))
    assert not torch.allclose(hand.net.weights[0], untrained.weights[0], rtol=1e-5, atol=1e-6)


def test_members_with_and_without_a_hand_gradient_in_one_stack_have_their_bits_alone():
    alone = {(seed, by_hand): _policy_problem(seed, by_hand) for seed in (0, 1) for by_hand in (False, True)}
    for problem in alone.values():
        train_network(problem)
    together = {key: _policy_problem(*key) for key in alone}
    with grouped() as group:
        for problem in together.values():
            group.start(lambda problem=problem: train_network(problem))
    assert group.stacks == [4]
    for key in alone:
        assert all(torch.equal(a, b) for a, b in zip(alone[key].net.parameters(), together[key].net.parameters(),
                                                     strict=True)), key
    # the two paths are other operations: the same training, not the same bits
    assert not all(torch.equal(a, b) for a, b in zip(alone[0, False].net.parameters(),
                                                     alone[0, True].net.parameters(), strict=True))


def test_a_hand_gradient_member_whose_loss_is_not_finite_fails_alone():
    broken = _policy_problem(0, True)
    calls = []
    hand = broken.loss_grad

    def nan_at_5(output, i):
        calls.append(1)
        value, grad = hand(output, i)
        return (value * math.nan, grad) if len(calls) == 5 else (value, grad)

    broken.loss_grad = nan_at_5
    other, alone = _policy_problem(1, True), _policy_problem(1, True)
    train_network(alone)
    errors = []

    def member(problem):
        try:
            train_network(problem)
        except Exception as exc:  # noqa: BLE001
            errors.append(str(exc))

    with grouped() as group:
        group.start(lambda: member(broken))
        group.start(lambda: member(other))
    assert len(errors) == 1 and "loss became nan at step 5 of 40" in errors[0]
    assert all(torch.equal(a, b) for a, b in zip(alone.net.parameters(), other.net.parameters(), strict=True))


def test_a_hand_gradient_of_several_passes_is_one_per_pass():
    """A loss on two passes of the network (the minibatch and 2 x its rows moved) by hand, one gradient per
    pass, trains as autograd's backward of the same loss."""
    x, y = torch.randn(200, 5, generator=generator(0, 0)), torch.randn(200, 3, generator=generator(0, 1))
    shift = torch.randn(5, generator=generator(0, 4))

    def problem(by_hand: bool) -> Problem:
        def loss(outputs, i):
            output, moved = outputs
            return ((output - y[i]) ** 2).sum(-1).mean() + 0.5 * (moved ** 2).sum(-1).mean()

        def loss_grad(outputs, i):
            (first, grad_first), (second, grad_second) = (squared_error_with_grad(outputs[0], y[i], 1.0),
                                                          squared_error_with_grad(outputs[1], 0 * outputs[1], 2.0))
            return first + second, (grad_first, grad_second)

        return Problem(MLP([5, 16, 3], generator(0, 2)), lambda i: (x[i], torch.cat([x[i], x[i]]) + shift), loss,
                       200, steps=30, batch_size=32, lr=1e-2, weight_decay=0.0, batches=generator(0, 3),
                       what="two passes", extra_passes=(2,), loss_grad=loss_grad if by_hand else None)

    reference, hand = problem(False), problem(True)
    train_network(reference)
    train_network(hand)
    assert all(torch.allclose(a, b, rtol=1e-5, atol=1e-6)
               for a, b in zip(reference.net.parameters(), hand.net.parameters(), strict=True))
    assert not torch.allclose(hand.net.weights[0], MLP([5, 16, 3], generator(0, 2)).weights[0], atol=1e-3)
