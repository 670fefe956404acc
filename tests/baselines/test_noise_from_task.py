"""NoiseBC's noise from the task's own sensor noise model (issue 20 item 2)."""

from __future__ import annotations

import numpy as np
import pytest
from baselines_synthetic import pose_demos

from baselines import noise_bc
from tasks.errors import InputError
from tasks.layout import Layout
from tasks.noise import NoiseModel, SensorNoise
from tasks.registry import get_task

LAYOUT = Layout.build(("ee_pos", 3, "position"), ("ee_quat", 4, "quaternion"), ("opening", 1, "opening"),
                      ("speed", 1, "scalar"))


def test_sensor_std_is_the_std_sensor_noise_adds():
    model = NoiseModel(sensor_pos=0.002, sensor_rot=0.02, sensor_opening=0.001)
    std = model.sensor_std(LAYOUT)
    assert np.allclose(std[:3], 0.002) and std[7] == 0.001 and std[8] == 0.0
    # measured: many noisy draws of one observation with a generic orientation
    rng = np.random.default_rng(0)
    truth = np.concatenate([[0.1, 0.2, 0.3], np.array([0.8, 0.2, -0.4, 0.4]) / np.linalg.norm([0.8, 0.2, -0.4, 0.4]),
                            [0.05], [1.0]])
    sensor = SensorNoise(model, LAYOUT)
    draws = np.empty((20000, LAYOUT.dim))
    for i in range(len(draws)):
        obs = truth.copy()
        sensor.apply(obs, rng)
        draws[i] = obs
    measured = draws.std(0)
    assert np.allclose(measured[:3], std[:3], rtol=0.03) and measured[7] == pytest.approx(std[7], rel=0.03)
    assert measured[8] == 0.0
    # per quaternion component the std depends on the orientation; its mean variance over the 4 does not
    assert np.sqrt(np.mean(measured[3:7] ** 2)) == pytest.approx(std[3], rel=0.03)


def test_noise_from_task_applies_the_task_sensor_noise_in_standardised_units():
    demos = pose_demos(num_demos=4, steps=10)
    demos.task = "GraspCube"
    config = {"train_steps": 5, "hidden_sizes": [8], "batch_size": 16, "noise_from": "task"}
    result = noise_bc.METHOD.fit(demos, config, seed=0)
    applied = np.asarray(result.policy.meta["noise_std_applied"])
    sensor = get_task("GraspCube").noise.sensor_std(demos.obs_layout)
    scale = result.policy.obs_norm.scale.double().numpy()
    assert np.allclose(applied, sensor / scale)
    assert np.allclose(applied[3:7], sensor[3:7])  # quaternion components are not standardised
    assert result.metrics[noise_bc.M_NOISE_STD_MEAN] == pytest.approx(applied.mean())
    assert result.metrics[noise_bc.M_NOISE_STD_MAX] == pytest.approx(applied.max())
    # the noise's size changes what is trained: not the fixed-std policy
    fixed = noise_bc.METHOD.fit(demos, {k: v for k, v in config.items() if k != "noise_from"}, seed=0)
    assert not np.allclose(fixed.policy.net.weights[0].detach(), result.policy.net.weights[0].detach())


def test_noise_from_is_added_and_checked():
    assert "noise_from" not in noise_bc.NoiseBCConfig().identity()
    assert noise_bc.NoiseBCConfig.from_dict({"noise_from": "task"}).identity()["noise_from"] == "task"
    with pytest.raises(InputError, match="noise_from.*'noise_std', 'task'"):
        noise_bc.NoiseBCConfig.from_dict({"noise_from": "sensor"})


def test_noise_from_task_on_a_task_without_a_noise_model_is_a_clear_error():
    demos = pose_demos(num_demos=2, steps=5)
    demos.task = "not-a-task"
    with pytest.raises(InputError, match="unknown task 'not-a-task'"):
        noise_bc.METHOD.fit(demos, {"train_steps": 2, "noise_from": "task"}, seed=0)
