"""BC / NoiseBC / CCIL policies: they learn, they save, and CCIL with q = 0 is BC."""

import numpy as np
import pytest
import torch
from baselines_synthetic import linear_demos, linear_system, pose_demos

from baselines.policy_file import load_policy
from baselines.registry import get_method
from tasks.errors import InputError
from tasks.policy import Policy


def test_bc_recovers_a_known_linear_expert():
    system = linear_system()
    demos = linear_demos(system, num_demos=40, action_noise=0.05)
    result = get_method("bc").fit(demos, {"train_steps": 1500, "hidden_sizes": [64, 64]}, seed=0)
    states = np.random.default_rng(5).normal(0, 0.8, (200, 4)).astype(np.float32)
    predicted = result.policy.act(states, np.arange(200))
    truth = system.expert(states)
    assert isinstance(result.policy, Policy)
    assert predicted.dtype == np.float32 and predicted.shape == (200, 2)
    relative = np.linalg.norm(predicted - truth) / np.linalg.norm(truth - truth.mean(0))
    assert relative < 0.15


def test_ccil_with_quantile_zero_trains_bcs_policy_bit_for_bit():
    demos = linear_demos(linear_system(), num_demos=5)
    small = {"train_steps": 100, "hidden_sizes": [32, 32]}
    bc = get_method("bc").fit(demos, small, seed=3)
    ccil = get_method("ccil").fit(demos, small | {"quantile": 0.0, "dynamics_steps": 50,
                                                  "dynamics_hidden_sizes": [16, 16]}, seed=3)
    assert ccil.metrics["num_labels_selected"] == 0
    for w_bc, w_ccil in zip(bc.policy.net.parameters(), ccil.policy.net.parameters(), strict=True):
        assert torch.equal(w_bc, w_ccil)
    # and with labels the policy differs
    ccil_all = get_method("ccil").fit(demos, small | {"quantile": 1.0, "dynamics_steps": 50,
                                                      "dynamics_hidden_sizes": [16, 16]}, seed=3)
    assert not torch.equal(bc.policy.net.weights[0], ccil_all.policy.net.weights[0])


def test_noise_changes_the_policy_and_zero_noise_is_bc():
    demos = linear_demos(linear_system(), num_demos=5)
    small = {"train_steps": 60, "hidden_sizes": [16]}
    bc = get_method("bc").fit(demos, small, seed=0).policy
    zero = get_method("noise_bc").fit(demos, small | {"noise_std": 0.0}, seed=0).policy
    noisy = get_method("noise_bc").fit(demos, small | {"noise_std": 0.5}, seed=0).policy
    assert torch.equal(bc.net.weights[0], zero.net.weights[0])
    assert not torch.equal(bc.net.weights[0], noisy.net.weights[0])


def test_pose_policy_outputs_unit_quaternions_and_round_trips_a_file(tmp_path):
    demos = pose_demos()
    result = get_method("bc").fit(demos, {"train_steps": 300, "hidden_sizes": [32, 32]}, seed=0)
    path = result.policy.save(tmp_path / "policy.pt")
    loaded = load_policy(path)
    actions = loaded.act(demos.obs, np.arange(len(demos.obs)))
    np.testing.assert_array_equal(actions, result.policy.act(demos.obs, np.arange(len(demos.obs))))
    quat = actions[:, demos.act_layout["target_quat"].slice]
    np.testing.assert_allclose(np.linalg.norm(quat, axis=1), 1.0, atol=1e-5)
    assert loaded.meta["method"] == "bc" and loaded.meta["config"]["train_steps"] == 300
    assert loaded.act_layout == demos.act_layout
    # it learned the pose: positions within a few mm of the expert's targets
    pos = demos.act_layout["target_pos"].slice
    assert np.abs(actions[:, pos] - demos.actions[:, pos]).max() < 0.01


class Evil:
    """Any object: unpickling it would run code of the file's choosing."""


def test_a_file_holding_objects_is_refused(tmp_path):
    path = tmp_path / "evil.pt"
    torch.save({"format": "ccil_bench.model", "format_version": 1, "kind": "policy", "meta": "{}",
                "tensors": {}, "x": Evil()}, path)
    with pytest.raises(InputError, match="not a ccil-bench model file"):
        load_policy(path)
    with pytest.raises(InputError, match="does not exist"):
        load_policy(tmp_path / "missing.pt")


def test_tanh_head_stays_in_the_demonstrated_range_and_round_trips(tmp_path):
    system = linear_system()
    demos = linear_demos(system, num_demos=40, action_noise=0.05)
    demos.actions = np.clip(demos.actions, -0.5, 0.5)  # a saturating expert, as Hopper's
    config = {"train_steps": 800, "hidden_sizes": [64, 64], "action_head": "tanh"}
    policy = get_method("bc").fit(demos, config, seed=0).policy
    far = np.random.default_rng(1).normal(0, 50.0, (500, 4)).astype(np.float32)  # far outside the data
    actions = policy.act(far, np.arange(500))
    low, high = demos.actions.min(0), demos.actions.max(0)
    assert (actions >= low - 1e-6).all() and (actions <= high + 1e-6).all()
    linear = get_method("bc").fit(demos, config | {"action_head": "linear"}, seed=0).policy
    assert np.abs(linear.act(far, np.arange(500))).max() > 1.0  # the linear head extrapolates
    # it still fits the expert inside the data
    states = demos.obs[:300]
    error = np.abs(policy.act(states, np.arange(300)) - demos.actions[:300]).mean()
    assert error < 0.1
    loaded = load_policy(policy.save(tmp_path / "tanh.pt"))
    assert loaded.action_head == "tanh"
    np.testing.assert_array_equal(loaded.act(far, np.arange(500)), actions)


def test_unknown_action_head_is_refused():
    with pytest.raises(InputError, match="action_head.*'sigmoid'.*linear.*tanh"):
        get_method("bc").config_cls.from_dict({"action_head": "sigmoid"})
