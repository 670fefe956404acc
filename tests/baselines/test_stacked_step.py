"""The stacked engine's own step (its backward and its Adam) gives the bits of autograd and torch.optim.Adam."""

import math

import pytest
import torch

from baselines.networks import MLP
from baselines.stacked import Problem, _Adam, train_network
from baselines.training import generator, train


@pytest.mark.parametrize("weight_decay", [0.0, 1e-2])
def test_the_stack_adam_is_torch_adam_bit_for_bit(weight_decay):
    g = torch.Generator().manual_seed(0)
    param = torch.randn(1000, generator=g)
    reference = torch.nn.Parameter(param.clone())
    optimizer = torch.optim.Adam([reference], lr=3e-3, weight_decay=weight_decay)
    grad, moments = torch.empty(1000), torch.zeros(2000)
    adam = _Adam(param, grad, moments[:1000], moments[1000:], lr=3e-3, weight_decay=weight_decay)
    for step in range(30):
        # gradients of very different sizes (Adam's sqrt and eps matter for the small ones)
        g_step = torch.randn(1000, generator=g) * 10.0 ** torch.randint(-9, 2, (1000,), generator=g)
        reference.grad = g_step.clone()
        optimizer.step()
        grad.copy_(g_step)
        adam.step()
        assert torch.equal(param, reference.detach()), step
    state = optimizer.state[reference]
    assert torch.equal(moments[:1000], state["exp_avg"]) and torch.equal(moments[1000:], state["exp_avg_sq"])


@pytest.mark.parametrize("sizes, lipschitz, weight_decay", [([6, 32, 32, 4], math.inf, 0.0),
                                                            ([6, 24, 24, 24, 5], 3.0, 1e-3)])
def test_the_stack_trains_as_autograd_and_torch_adam_do(sizes, lipschitz, weight_decay):
    """`baselines.training.train` (autograd through F.linear, torch.optim.Adam) against the stack."""
    x, y = torch.randn(300, sizes[0], generator=generator(0, 0)), torch.randn(300, sizes[-1], generator=generator(0, 1))
    reference, stacked = (MLP(sizes, generator(0, 2), lipschitz=lipschitz) for _ in range(2))
    train(reference.parameters(), lambda i: ((reference(x[i]) - y[i]) ** 2).mean(), 300, steps=40, batch_size=64,
          lr=1e-2, weight_decay=weight_decay, batches=generator(0, 3), what="reference",
          after_step=reference.project)
    train_network(Problem(stacked, x.__getitem__, lambda out, i: ((out - y[i]) ** 2).mean(), 300, steps=40,
                          batch_size=64, lr=1e-2, weight_decay=weight_decay, batches=generator(0, 3), what="stack",
                          project=math.isfinite(lipschitz)))
    for a, b in zip(reference.parameters(), stacked.parameters(), strict=True):
        assert torch.equal(a, b)
    assert not torch.equal(reference.weights[0], MLP(sizes, generator(0, 2), lipschitz=lipschitz).weights[0])
