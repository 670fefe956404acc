"""CCIL's label geometry per observation dimension and the floor on the dynamics state scale (issue 20
item 3)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from baselines_synthetic import linear_demos, linear_system

from baselines import ccil
from baselines.label_geometry import dominant_tiny_spread, label_geometry
from baselines.labels import Labels
from baselines.normalization import Normalizer

CONFIG = {"dynamics_steps": 20, "dynamics_hidden_sizes": [16]}


def _tiny_first_dim(demos, factor=1e-4):
    obs, nxt = demos.obs.copy(), demos.next_obs.copy()
    obs[:, 0] *= factor
    nxt[:, 0] *= factor
    return replace(demos, obs=obs, next_obs=nxt)


def _labels(demos, step):
    """Labels one raw `step` away from every expert state in every dim (the geometry reads only states)."""
    n = len(demos.obs)
    zeros = np.zeros(n)
    return Labels(demos.obs + step, demos.actions, demos.obs.copy(), zeros, zeros, zeros, demos.demo_index,
                  demos.time_index)


def test_shares_are_the_squared_standardised_steps_and_the_tiny_spread_dim_is_flagged():
    demos = _tiny_first_dim(linear_demos(linear_system(), num_demos=5, steps=10))
    model = ccil.train_dynamics(demos, CONFIG, 0)
    rows = label_geometry(model, _labels(demos, 0.01))
    std = demos.obs.astype(np.float64).std(0)
    expected = (1 / std ** 2) / (1 / std ** 2).sum()
    assert [r.name for r in rows] == [f"state[{i}]" for i in range(4)]
    assert np.allclose([r.std for r in rows], std, rtol=1e-5)
    assert np.allclose([r.share for r in rows], expected, rtol=1e-4) and rows[0].share > 0.99
    assert np.allclose([r.median_step_raw for r in rows], 0.01, rtol=1e-3)
    assert rows[0].median_step == pytest.approx(0.01 / std[0], rel=1e-3)
    assert [r.flagged for r in rows] == [True, False, False, False]


def test_a_dominant_dim_is_flagged_only_with_a_tiny_spread_among_its_kind():
    kinds = ["position"] * 3 + ["quaternion"] * 4
    std = np.array([0.04, 0.02, 0.02, 5e-5, 0.006, 0.006, 0.005])
    assert list(dominant_tiny_spread(np.array([0, 0, 0, .52, .1, .1, .28]), std, kinds)) == [0, 0, 0, 1, 0, 0, 0]
    # dominant but not tiny (the quaternion's x), tiny but not dominant: not flagged
    assert not dominant_tiny_spread(np.array([0, 0, 0, .1, .6, .1, .2]), std, kinds).any()
    assert not dominant_tiny_spread(np.array([.9, 0, 0, .02, .04, .02, .02]), std, kinds).any()


def test_state_scale_floor_floors_the_dynamics_state_scale_and_is_a_new_product():
    demos = _tiny_first_dim(linear_demos(linear_system(), num_demos=5, steps=10))
    plain = ccil.train_dynamics(demos, CONFIG, 0)
    floored = ccil.train_dynamics(demos, {**CONFIG, "state_scale_floor": 0.5}, 0)
    std = demos.obs.astype(np.float64).std(0)
    assert std[0] < 0.5 < std[1:].min()
    assert floored.state_norm.scale[0].item() == pytest.approx(0.5)
    assert np.array_equal(floored.state_norm.scale[1:].numpy(), plain.state_norm.scale[1:].numpy())
    assert plain.state_norm.scale[0].item() == pytest.approx(std[0], rel=1e-5)
    # the tiny dim no longer dominates the labels' geometry
    share = label_geometry(floored, _labels(demos, 0.01))[0].share
    assert share == pytest.approx(4 / (4 + (1 / std[1:] ** 2).sum()), rel=1e-4) and share < 0.9
    # a new option: absent from the dynamics key (and cell ids) at its default, part of it when set
    assert "state_scale_floor" not in ccil.CCILConfig().dynamics_key()
    assert ccil.CCILConfig.from_dict({"state_scale_floor": 0.05}).dynamics_key()["state_scale_floor"] == 0.05


def test_normalizer_floor_leaves_constant_dims_and_zero_floor_alone():
    data = np.array([[1.0, 5.0, 0.0], [1.0, 5.001, 2.0], [1.0, 4.999, 4.0]])
    base = Normalizer.fit(data)
    floored = Normalizer.fit(data, floor=0.1)
    assert floored.scale[0].item() == 1.0 and floored.mask[0].item() == 0.0  # constant: scale 1 as before
    assert floored.scale[1].item() == pytest.approx(0.1)
    assert floored.scale[2].item() == base.scale[2].item()
    assert np.array_equal(Normalizer.fit(data, floor=0.0).scale.numpy(), base.scale.numpy())
