"""Training length tooling (issue 20 item 1): held-out demos, their loss along the curve, the per-cell
final-loss and "flattened" metrics."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch
from baselines_synthetic import linear_demos, linear_system

from baselines import bc, ccil, noise_bc
from baselines.mlp_policy import held_out_rows
from baselines.training import observe
from benchmark import names
from benchmark.study.progress import LossCurves, curve_metrics, tail_improvement
from tasks.errors import InputError

SMALL = {"train_steps": 60, "hidden_sizes": [16], "batch_size": 32}


def _subset(demos, keep_demos):
    rows = np.isin(demos.demo_index, keep_demos)
    return replace(demos, obs=demos.obs[rows], next_obs=demos.next_obs[rows], actions=demos.actions[rows],
                   demo_index=demos.demo_index[rows], time_index=demos.time_index[rows], num_demos=len(keep_demos))


def test_held_out_rows_are_whole_demos_drawn_from_the_seed():
    demo_index = np.repeat(np.arange(10), 7)
    held = held_out_rows(demo_index, 0.3, seed=0)
    held_demos = np.unique(demo_index[held])
    assert len(held_demos) == 3
    assert np.array_equal(held, np.isin(demo_index, held_demos))  # every row of a held demo, none other
    assert np.array_equal(held, held_out_rows(demo_index, 0.3, seed=0))
    assert any(not np.array_equal(held, held_out_rows(demo_index, 0.3, seed=s)) for s in range(1, 5))
    assert held_out_rows(demo_index, 0.01, seed=0).any()  # at least one demo
    assert not held_out_rows(demo_index, 0.99, seed=0).all()  # never all of them
    with pytest.raises(InputError, match="at least 2 demos"):
        held_out_rows(np.zeros(5, dtype=np.int64), 0.5, seed=0)


def test_holdout_fraction_is_added_so_existing_cell_ids_stay():
    assert "holdout_fraction" not in bc.BCConfig().identity()
    assert bc.BCConfig.from_dict({"holdout_fraction": 0}).identity() == bc.BCConfig().identity()
    assert bc.BCConfig.from_dict({"holdout_fraction": 0.2}).identity()["holdout_fraction"] == 0.2
    with pytest.raises(InputError, match="holdout_fraction"):
        bc.BCConfig.from_dict({"holdout_fraction": 1.0})


@pytest.mark.parametrize("method", [bc.METHOD, noise_bc.METHOD])
def test_holdout_trains_on_the_other_demos_exactly_and_records_their_loss(method):
    demos = linear_demos(linear_system(), num_demos=8, steps=10)
    config = {**SMALL, "holdout_fraction": 0.25}
    curves = LossCurves()
    with observe(curves):
        held = method.fit(demos, config, seed=3).policy
    kept = sorted(set(range(8)) - set(held.meta["held_out_demos"]))
    assert len(held.meta["held_out_demos"]) == 2
    alone = method.fit(_subset(demos, kept), SMALL, seed=3).policy
    for a, b in zip(held.net.parameters(), alone.net.parameters(), strict=True):
        assert torch.equal(a, b)  # trained on exactly the kept demos' rows, with their statistics
    key = names.heldout_metric(f"{method.name} policy")
    assert [step for step, _ in curves.curves[key]][-1] == 60
    # its last point is the held-out demos' loss of the final policy
    rows = np.isin(demos.demo_index, held.meta["held_out_demos"])
    x = held.obs_norm.normalize(torch.as_tensor(demos.obs[rows]))
    target = held.act_norm.normalize(torch.as_tensor(demos.actions[rows]))
    with torch.no_grad():
        expected = float(((held.output(x) - target) ** 2).mean())
    assert curves.curves[key][-1][1] == pytest.approx(expected, rel=1e-5)
    metrics = curve_metrics(curves.curves)
    assert metrics[names.M_FINAL_HELDOUT_LOSS] == curves.curves[key][-1][1]
    assert metrics[names.M_FINAL_TRAIN_LOSS] == curves.curves[names.loss_metric(f"{method.name} policy")][-1][1]


def test_ccil_holdout_drops_the_labels_of_held_out_demos():
    demos = linear_demos(linear_system(), num_demos=6, steps=10)
    config = {**SMALL, "holdout_fraction": 0.34, "dynamics_steps": 30, "dynamics_hidden_sizes": [16],
              "label_selection": "all"}
    held = ccil.METHOD.fit(demos, config, seed=1).policy
    kept = sorted(set(range(6)) - set(held.meta["held_out_demos"]))
    model = ccil.train_dynamics(demos, config, 1)
    labels = ccil.generate_labels(model, demos, ccil.CCILConfig.from_dict(config), 1)
    from baselines.mlp_policy import fit_policy

    keep_labels = np.isin(labels.demo_index, kept)
    sub = _subset(demos, kept)
    alone = fit_policy(np.concatenate([sub.obs, labels.states[keep_labels]]),
                       np.concatenate([sub.actions, labels.actions[keep_labels]]), demos.obs_layout,
                       demos.act_layout, ccil.CCILConfig.from_dict({**config, "holdout_fraction": 0}), 1, {},
                       stats_from=len(sub.obs))
    for a, b in zip(held.net.parameters(), alone.net.parameters(), strict=True):
        assert torch.equal(a, b)


def _curve(values):
    return [(10 * (i + 1), v) for i, v in enumerate(values)]


def test_flattened_rule_on_known_curves():
    flat = _curve([1.0] * 50 + [0.5] * 50)
    falling = _curve(list(np.linspace(1.0, 0.2, 100)))
    assert tail_improvement(flat) == 0.0
    assert tail_improvement(falling) == pytest.approx((np.mean(np.linspace(1, .2, 100)[70:80])
                                                       - np.mean(np.linspace(1, .2, 100)[90:])) /
                                                      np.mean(np.linspace(1, .2, 100)[70:80]))
    train, held = names.loss_metric("bc policy"), names.heldout_metric("bc policy")
    assert curve_metrics({train: flat})[names.M_LOSS_FLATTENED] == 1.0
    assert curve_metrics({train: falling})[names.M_LOSS_FLATTENED] == 0.0
    # the held-out curve decides where there is one; the last loop (the policy's) is the one judged
    both = curve_metrics({names.loss_metric("dynamics model"): flat, train: flat, held: falling})
    assert both[names.M_LOSS_FLATTENED] == 0.0 and both[names.M_FINAL_HELDOUT_LOSS] == falling[-1][1]
    assert both[names.M_FINAL_TRAIN_LOSS] == flat[-1][1]
    assert names.M_LOSS_FLATTENED not in curve_metrics({train: _curve([1.0] * 5)})  # too short to judge
    assert curve_metrics({}) == {}


def test_ccil_held_out_loss_is_on_expert_rows_only_even_with_label_statistics():
    demos = linear_demos(linear_system(), num_demos=6, steps=10)
    config = {**SMALL, "holdout_fraction": 0.34, "dynamics_steps": 30, "dynamics_hidden_sizes": [16],
              "label_selection": "all", "normalize_with_labels": True}
    curves = LossCurves()
    with observe(curves):
        policy = ccil.METHOD.fit(demos, config, seed=1).policy
    rows = np.isin(demos.demo_index, policy.meta["held_out_demos"])
    x = policy.obs_norm.normalize(torch.as_tensor(demos.obs[rows]))
    target = policy.act_norm.normalize(torch.as_tensor(demos.actions[rows]))
    with torch.no_grad():
        expected = float(((policy.output(x) - target) ** 2).mean())
    assert curves.curves[names.heldout_metric("ccil policy")][-1][1] == pytest.approx(expected, rel=1e-5)
