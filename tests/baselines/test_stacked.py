"""Networks trained together as stacks (baselines.stacked) get the bits they get alone."""

import math

import pytest
import torch
from baselines_synthetic import linear_demos, linear_system, pose_demos

from baselines.ccil import train_dynamics
from baselines.networks import MLP
from baselines.registry import get_method
from baselines.stacked import Problem, grouped, train_network
from baselines.training import TrainingError, generator

SMALL = {"train_steps": 40, "hidden_sizes": [32, 32], "batch_size": 64}


def _fit_alone(jobs):
    return {name: get_method(method).fit(demos, config, seed) for name, (method, demos, config, seed) in jobs.items()}


def _fit_grouped(jobs, max_stack=8):
    results = {}
    with grouped(max_stack) as group:
        for name, (method, demos, config, seed) in jobs.items():
            def member(name=name, method=method, demos=demos, config=config, seed=seed):
                results[name] = get_method(method).fit(demos, config, seed)
            group.start(member)
    return results, group.stacks


def _same_weights(a, b):
    return all(torch.equal(x, y) for x, y in zip(a.parameters(), b.parameters(), strict=True))


def test_a_policy_trained_in_a_group_of_other_agents_has_its_weights_alone():
    pose, linear = pose_demos(num_demos=6), linear_demos(linear_system(obs_dim=8, act_dim=8), num_demos=6)
    jobs = {
        "target": ("bc", pose, SMALL, 0),
        "other seed": ("bc", pose, SMALL, 1),
        "noise_bc": ("noise_bc", pose, SMALL | {"noise_std": 0.3}, 2),
        "tanh head": ("bc", pose, SMALL | {"action_head": "tanh"}, 0),
        "fewer demos": ("bc", pose_demos(num_demos=3), SMALL, 0),
        "other task, same shapes": ("bc", linear, SMALL, 0),
        "other schedule": ("bc", pose, SMALL | {"train_steps": 30}, 0),
    }
    alone = _fit_alone(jobs)
    together, stacks = _fit_grouped(jobs)
    assert sorted(stacks) == [1, 6]  # every same-schedule agent in one stack; the other trained alone
    for name in jobs:
        assert _same_weights(alone[name].policy.net, together[name].policy.net), name
    assert not _same_weights(together["target"].policy.net, together["other seed"].policy.net)
    # a cap on the stack size splits the group, with the same bits again
    capped, stacks = _fit_grouped(jobs, max_stack=4)
    assert sorted(stacks) == [1, 2, 4]
    assert all(_same_weights(alone[n].policy.net, capped[n].policy.net) for n in jobs)


def test_dynamics_models_with_their_own_lipschitz_caps_train_together_as_alone():
    demos = linear_demos(linear_system(), num_demos=8)
    small = {"dynamics_steps": 40, "dynamics_hidden_sizes": [32, 32], "dynamics_batch_size": 64}
    configs = {"K=2": (small | {"lipschitz": 2.0}, 0), "K=5": (small | {"lipschitz": 5.0}, 1),
               "K=inf": (small, 2), "fewer demos": (small | {"lipschitz": 2.0}, 0)}
    data = {name: linear_demos(linear_system(), num_demos=4) if name == "fewer demos" else demos for name in configs}
    alone = {name: train_dynamics(data[name], config, seed) for name, (config, seed) in configs.items()}
    together = {}
    with grouped() as group:
        for name, (config, seed) in configs.items():
            group.start(lambda name=name, config=config, seed=seed:
                        together.__setitem__(name, train_dynamics(data[name], config, seed)))
    assert group.stacks == [4]
    for name in configs:
        assert _same_weights(alone[name].net, together[name].net), name
        assert alone[name].train_mse == together[name].train_mse
    assert max(alone["K=2"].net.layer_spectral_norms()) <= 2.0 ** (1 / 3)


def _problem(seed, nan_at=None, steps=30):
    x, y = torch.randn(200, 5, generator=generator(seed, 0)), torch.randn(200, 3, generator=generator(seed, 1))
    net = MLP([5, 16, 3], generator(seed, 2))
    calls = []

    def loss(output, indices):
        calls.append(1)
        value = ((output - y[indices]) ** 2).mean()
        return value * math.nan if len(calls) == nan_at else value

    return net, Problem(net, x.__getitem__, loss, 200, steps=steps, batch_size=32, lr=1e-2, weight_decay=0.0,
                        batches=generator(seed, 3), what=f"net {seed}")


def test_a_member_whose_loss_is_not_finite_fails_alone_and_the_others_keep_their_numbers():
    net_alone, problem = _problem(1)
    train_network(problem)
    errors = {}
    nets = {}

    def member(seed, nan_at=None):
        net, problem = _problem(seed, nan_at)
        nets[seed] = net
        try:
            train_network(problem)
        except TrainingError as exc:
            errors[seed] = str(exc)

    with grouped() as group:
        group.start(lambda: member(0, nan_at=5))
        group.start(lambda: member(1))
    assert group.stacks == [2]
    assert list(errors) == [0] and "at step 5 of 30" in errors[0]
    assert _same_weights(net_alone, nets[1])
    with pytest.raises(TrainingError, match="net 0: the training loss became nan at step 5"):
        train_network(_problem(0, nan_at=5)[1])
