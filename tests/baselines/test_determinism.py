"""Same data and seed -> same weights bit for bit, with 1 or 2 torch threads."""

import pytest
import torch
from baselines_synthetic import linear_demos, linear_system

from baselines import ccil
from baselines.registry import get_method


@pytest.fixture
def restore_threads():
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


def _weights(method, demos, config, threads, seed=7):
    torch.set_num_threads(threads)
    result = get_method(method).fit(demos, config, seed=seed)
    return [p.detach().clone() for p in result.policy.net.parameters()], result


@pytest.mark.parametrize("method", ["bc", "noise_bc"])
def test_same_seed_same_policy_weights_with_1_and_2_threads(method, restore_threads):
    demos = linear_demos(linear_system(), num_demos=20)
    config = {"train_steps": 40, "batch_size": 256}  # the default 256x256 network
    one, _ = _weights(method, demos, config, threads=1)
    two, _ = _weights(method, demos, config, threads=2)
    again, _ = _weights(method, demos, config, threads=2)
    other, _ = _weights(method, demos, config, threads=2, seed=8)
    assert all(torch.equal(a, b) for a, b in zip(one, two, strict=True))
    assert all(torch.equal(a, b) for a, b in zip(two, again, strict=True))
    assert not torch.equal(one[0], other[0])


def test_same_seed_same_dynamics_and_labels_with_1_and_2_threads(restore_threads):
    demos = linear_demos(linear_system(), num_demos=20)
    config = {"dynamics_steps": 25, "lipschitz": 2.0, "train_steps": 20, "hidden_sizes": [32]}  # 2x512 dynamics
    models = []
    for threads in (1, 2):
        torch.set_num_threads(threads)
        models.append(ccil.train_dynamics(demos, config, seed=1))
    for a, b in zip(models[0].net.parameters(), models[1].net.parameters(), strict=True):
        assert torch.equal(a, b)
    (w1, r1), (w2, r2) = (_weights("ccil", demos, config | {"quantile": 0.5}, t) for t in (1, 2))
    assert all(torch.equal(a, b) for a, b in zip(w1, w2, strict=True))
    assert (r1.diagnostics["label_bound"] == r2.diagnostics["label_bound"]).all()
