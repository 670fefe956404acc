"""The 16 initial conditions: fixed, distinct, inside the workspace, never a demo's start."""

import numpy as np
import pytest

from tasks.chopsticks.env import ChopstickEnv
from tasks.datasets import attempt_seed
from tasks.registry import get_task

TASKS = ["GraspCube", "GraspCoin"]


@pytest.mark.parametrize("name", TASKS)
def test_sixteen_fixed_distinct_conditions(name):
    task = get_task(name)
    ics = task.initial_conditions
    assert ics.shape[0] == 16
    xy = ics[:, :2]
    dists = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.eye(16)
    assert dists.min() > 0.02  # spread over the workspace, pairwise distinct
    # fixed: defined with the task, the same for a fresh class instance
    assert np.array_equal(type(task)().initial_conditions, ics)


@pytest.mark.parametrize("name", TASKS)
def test_trial_starts_at_its_condition_with_jitter(name):
    task = get_task(name)
    env = ChopstickEnv(task)
    starts = []
    for seed in range(3):
        _, info = env.reset(seed=seed, options={"initial_condition": 7})
        assert np.array_equal(info["placement"], task.initial_conditions[7])
        starts.append(env.data.xpos[env._object][:2].copy())
    starts = np.array(starts)
    assert np.all(np.linalg.norm(starts - task.initial_conditions[7][:2], axis=1) < 4 * 0.004)
    assert not np.allclose(starts[0], starts[1])  # placement jitter from the seed


@pytest.mark.parametrize("name", TASKS)
def test_no_demo_starts_at_an_initial_condition(name):
    task = get_task(name)
    env = ChopstickEnv(task)
    for attempt in range(200):
        _, info = env.reset(seed=attempt_seed(name, 0, attempt))
        assert info["initial_condition"] == -1
        assert not task.near_initial_condition(info["placement"])
    # and the exclusion does reject placements at an initial condition
    assert task.near_initial_condition(task.initial_conditions[3] + 0.001)
