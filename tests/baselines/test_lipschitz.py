"""The Lipschitz cap in the network's own (standardised) coordinates, and the closed-form Jacobian."""

import math

import pytest
import torch

from baselines.networks import MLP, jacobian, jacobian_spectral_norm
from baselines.training import train


def _steep_mlp(lipschitz: float, steps: int = 300) -> MLP:
    """An MLP trained towards y = 20 x, a function steeper than every finite K tested."""
    g = torch.Generator().manual_seed(0)
    x = torch.randn(2000, 5, generator=g)
    y = 20 * x[:, :3]
    mlp = MLP([5, 64, 64, 3], torch.Generator().manual_seed(1), lipschitz=lipschitz)
    mlp.train()
    train(mlp.parameters(), lambda i: ((mlp(x[i]) - y[i]) ** 2).mean(), len(x), steps=steps, batch_size=256,
          lr=3e-3, weight_decay=0.0, batches=torch.Generator().manual_seed(2), what="test",
          after_step=mlp.project)
    mlp.freeze()
    return mlp


def _largest_ratio(mlp: MLP, pairs: int = 20000) -> float:
    g = torch.Generator().manual_seed(3)
    x1 = torch.randn(pairs, 5, generator=g) * 2
    x2 = x1 + torch.randn(pairs, 5, generator=g) * torch.rand(pairs, 1, generator=g)
    with torch.no_grad():
        ratio = (mlp(x1) - mlp(x2)).norm(dim=1) / (x1 - x2).norm(dim=1)
    return ratio.max().item()


@pytest.mark.parametrize("k", [0.5, 2.0, 8.0])
def test_capped_network_is_k_lipschitz(k):
    mlp = _steep_mlp(k)
    assert math.prod(mlp.layer_spectral_norms()) <= k * (1 + 1e-5)
    assert _largest_ratio(mlp) <= k * (1 + 1e-5)
    # the cap binds (the target needs slope 20): the network uses most of what it is allowed
    assert math.prod(mlp.layer_spectral_norms()) > 0.5 * k


def test_unconstrained_network_exceeds_the_caps():
    mlp = _steep_mlp(math.inf)
    assert _largest_ratio(mlp) > 10


def test_closed_form_jacobian_matches_finite_differences():
    mlp = MLP([6, 32, 32, 4], torch.Generator().manual_seed(0)).double()
    mlp.eval()
    x = torch.randn(50, 6, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    mask = torch.tensor([1.0, 0.0, 1.0, 1.0], dtype=torch.float64)
    eps = 1e-6
    numeric = torch.stack([(mlp(x + eps * e) - mlp(x - eps * e)) * mask / (2 * eps)
                           for e in torch.eye(6, dtype=torch.float64)], dim=2)
    assert torch.allclose(jacobian(mlp, x, mask), numeric, atol=1e-6)
    expected = torch.linalg.matrix_norm(numeric, ord=2)
    assert torch.allclose(jacobian_spectral_norm(mlp, x, mask, chunk=16).double(), expected, rtol=1e-5)


def test_spectral_norm_from_the_input_side_when_the_input_is_narrow():
    mlp = MLP([3, 32, 32, 10], torch.Generator().manual_seed(0))  # d_in 3 < d_out 10
    mlp.eval()
    x = torch.randn(40, 3, generator=torch.Generator().manual_seed(1))
    expected = torch.linalg.matrix_norm(jacobian(mlp, x), ord=2)
    assert torch.allclose(jacobian_spectral_norm(mlp, x), expected, rtol=1e-4)
