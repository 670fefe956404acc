"""CCIL on a known linear system s' = s + A s + B a: labels, bounds, selection, diagnostics."""

import math
from fractions import Fraction

import numpy as np
import pytest
import torch
from baselines_synthetic import linear_demos, linear_system, pose_demos
from scipy.stats import spearmanr

from baselines import ccil
from baselines.labels import backtrack, disturbed_action
from baselines.selection import select_quantile, two_means

SMALL = {"dynamics_hidden_sizes": [64, 64], "dynamics_steps": 1500, "hidden_sizes": [32, 32], "train_steps": 200}


@pytest.fixture(scope="module")
def system_and_model():
    system = linear_system()
    demos = linear_demos(system)
    model = ccil.train_dynamics(demos, SMALL, seed=0)
    return system, demos, model


def test_backtrack_labels_land_near_their_expert_state(system_and_model):
    system, demos, model = system_and_model
    labels = backtrack(model, demos)
    landing = system.step(labels.states.astype(np.float64), labels.actions.astype(np.float64))
    error = np.linalg.norm(landing - demos.obs, axis=1)
    step = np.linalg.norm(demos.next_obs - demos.obs, axis=1)
    # a label that just stayed at s* would miss by one step; BackTrack must do far better
    assert np.median(error) < 0.3 * np.median(step)
    assert np.array_equal(labels.actions, demos.actions)
    assert np.array_equal(labels.source_states, demos.obs)


def test_bound_ranks_labels_by_their_true_error(system_and_model):
    system, demos, model = system_and_model
    labels = backtrack(model, demos)
    landing = system.step(labels.states.astype(np.float64), labels.actions.astype(np.float64))
    error = np.linalg.norm(landing - demos.obs, axis=1)
    assert spearmanr(labels.bound, error).statistic > 0.5
    np.testing.assert_allclose(labels.bound, labels.local_lipschitz * labels.distance, rtol=1e-6)


def test_disturbed_action_labels_aim_at_the_next_state(system_and_model):
    system, demos, model = system_and_model
    labels = disturbed_action(model, demos, action_noise=0.2, per_transition=2, rng=torch.Generator().manual_seed(0))
    assert len(labels) == 2 * len(demos.obs)
    np.testing.assert_array_equal(labels.source_states, np.repeat(demos.next_obs, 2, axis=0))
    np.testing.assert_array_equal(labels.time_index, np.repeat(demos.time_index, 2) + 1)
    assert not np.allclose(labels.actions, np.repeat(demos.actions, 2, axis=0))
    landing = system.step(labels.states.astype(np.float64), labels.actions.astype(np.float64))
    error = np.linalg.norm(landing - labels.source_states, axis=1)
    step = np.linalg.norm(demos.next_obs - demos.obs, axis=1)
    assert np.median(error) < 0.3 * np.median(step)


def test_generated_states_have_unit_quaternions():
    demos = pose_demos()
    model = ccil.train_dynamics(demos, SMALL | {"dynamics_steps": 200}, seed=0)
    labels = backtrack(model, demos)
    quat = labels.states[:, demos.obs_layout["ee_quat"].slice]
    np.testing.assert_allclose(np.linalg.norm(quat, axis=1), 1.0, atol=1e-6)


@pytest.mark.parametrize("n", [1, 7, 10, 333])
@pytest.mark.parametrize("q", [0.0, 0.1, 0.3, 0.5, 0.77, 0.9, 1.0])
def test_quantile_keeps_exactly_floor_q_n_smallest(n, q):
    bounds = np.random.default_rng(n).uniform(size=n)
    mask = select_quantile(bounds, q)
    keep = math.floor(Fraction(str(q)) * n)
    assert mask.sum() == keep
    if 0 < keep < n:
        assert bounds[mask].max() <= bounds[~mask].min()


def test_quantile_ties_are_broken_by_label_order():
    mask = select_quantile(np.array([1.0, 0.5, 0.5, 0.5, 2.0]), 0.4)
    assert mask.tolist() == [False, True, True, False, False]


def test_two_means_separates_two_blobs_and_names_the_low_bound_one_0():
    rng = np.random.default_rng(0)
    local = np.concatenate([rng.normal(5, 0.1, 30), rng.normal(1, 0.1, 50)])
    dist = np.concatenate([rng.normal(2, 0.1, 30), rng.normal(0.5, 0.1, 50)])
    clusters = two_means(local, dist, local * dist)
    assert clusters.tolist() == [1] * 30 + [0] * 50
    assert np.array_equal(clusters, two_means(local, dist, local * dist))


def test_fit_diagnostics_and_metrics(system_and_model):
    _, demos, model = system_and_model
    config = ccil.CCILConfig.from_dict(SMALL | {"quantile": 0.5})
    result = ccil.METHOD.fit(demos, config, seed=0, stages={"dynamics": model})
    n = len(demos.obs)
    assert set(result.metrics) == set(ccil.METRICS)
    assert result.metrics["num_labels"] == n and result.metrics["num_labels_selected"] == n // 2
    d = result.diagnostics
    for name in ("local_lipschitz", "label_distance", "label_bound", "label_cluster", "label_selected",
                 "demo_index", "time_index"):
        assert d[name].shape == (n,), name
    assert d["source_state"].shape == d["label_state"].shape == (n, demos.obs_layout.dim)
    assert d["label_selected"].dtype == bool and set(np.unique(d["label_cluster"])) <= {0, 1}
    assert float(d["dynamics_train_mse"]) == model.train_mse
    assert math.isinf(float(d["lipschitz_constraint"]))
    low = ccil.METHOD.fit(demos, config.from_dict(SMALL | {"label_selection": "low"}), seed=0, stages={"dynamics": model})
    np.testing.assert_array_equal(low.diagnostics["label_selected"], low.diagnostics["label_cluster"] == 0)


def test_dynamics_model_saves_and_loads(system_and_model, tmp_path):
    _, demos, model = system_and_model
    model.save(tmp_path / "dyn.pt")
    loaded = type(model).load(tmp_path / "dyn.pt")
    s, a = torch.as_tensor(demos.obs), torch.as_tensor(demos.actions)
    assert torch.equal(model.predict_delta(s, a), loaded.predict_delta(s, a))
    assert loaded.meta["key"] == ccil.CCILConfig.from_dict(SMALL).dynamics_key()
    assert loaded.train_mse == model.train_mse


def test_constrained_dynamics_respects_k_in_its_coordinates():
    system = linear_system()
    demos = linear_demos(system, num_demos=5)
    for k in (0.5, 3.0):
        model = ccil.train_dynamics(demos, SMALL | {"lipschitz": k, "dynamics_steps": 300}, seed=0)
        assert math.prod(model.net.layer_spectral_norms()) <= k * (1 + 1e-5)
        local = model.local_lipschitz(torch.as_tensor(demos.obs), torch.as_tensor(demos.actions))
        assert local.max().item() <= k * (1 + 1e-5)
        assert model.lipschitz == k


def test_label_distances_are_in_standardised_units():
    """BackTrack's distance is taken where f's Jacobian is: in standardised state units. On states whose
    dims span four orders of magnitude the physical distance would rank labels by the metre-sized dim."""
    system = linear_system()
    demos = linear_demos(system, num_demos=8)
    units = np.array([100.0, 0.01, 1.0, 10.0], dtype=np.float32)  # the same system in other units
    demos.obs, demos.next_obs = demos.obs * units, demos.next_obs * units
    model = ccil.train_dynamics(demos, SMALL | {"dynamics_steps": 100}, seed=0)
    labels = backtrack(model, demos)
    scale = model.state_norm.scale.numpy()
    standardised = np.linalg.norm((labels.states - demos.obs) / scale, axis=1)
    physical = np.linalg.norm(labels.states - demos.obs, axis=1)
    np.testing.assert_allclose(labels.distance, standardised, rtol=1e-4, atol=1e-6)
    assert np.median(physical / standardised) > 5  # the two really differ on this data
    np.testing.assert_allclose(labels.bound, labels.local_lipschitz * labels.distance, rtol=1e-5)
