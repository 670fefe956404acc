"""The gymnasium environments: checker, layouts, determinism, noise."""

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from tasks.registry import get_task, make_env, task_names

# every chopstick task: a new one gets these checks by its registry line (other families test their own envs)
TASKS = [name for name in task_names() if get_task(name).family == "chopsticks"]


@pytest.mark.parametrize("name", TASKS)
def test_env_checker_passes(name):
    env = gymnasium.make(f"ccil_bench/{name}-v{get_task(name).version}")
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_registry_lists_the_papers_tasks():
    assert {"GraspCube", "GearInsertion", "GraspCoin"} <= set(TASKS)


@pytest.mark.parametrize("name", TASKS)
def test_layouts_use_standard_part_names(name):
    task = get_task(name)
    obs = [p.name for p in task.obs_layout.parts]
    assert obs[:5] == ["ee_pos", "ee_quat", "opening", "object_pos", "object_quat"]
    assert [p.name for p in task.act_layout.parts] == ["target_pos", "target_quat", "target_opening"]
    env = make_env(name)
    obs_vec, _ = env.reset(seed=0)
    assert obs_vec.dtype == np.float32 and obs_vec.shape == (task.obs_layout.dim,)
    assert env.action_space.shape == (task.act_layout.dim,)


def _rollout(name, seed, steps=20):
    env = make_env(name)
    expert = get_task(name).make_expert()
    expert.reset(1, seed=7)
    obs, _ = env.reset(seed=seed, options={"initial_condition": 3})
    out = [obs]
    for _ in range(steps):
        obs, *_ = env.step(expert.act(obs[None], np.array([0]))[0])
        out.append(obs)
    return np.array(out), env.state()


@pytest.mark.parametrize("name", TASKS)
def test_same_seed_same_trajectory_other_seed_differs(name):
    a, state_a = _rollout(name, 11)
    b, state_b = _rollout(name, 11)
    c, _ = _rollout(name, 12)
    assert np.array_equal(a, b) and np.array_equal(state_a, state_b)
    assert not np.allclose(a, c)


def test_reset_does_not_depend_on_history():
    env = make_env("GraspCube")
    first, _ = env.reset(seed=5)
    for _ in range(5):
        env.step(env.action_space.sample())
    again, _ = env.reset(seed=5)
    assert np.array_equal(first, again)


def test_base_tracks_a_rotated_pose_target():
    """The 6-DoF base follows position and orientation targets (within noise)."""
    from tasks import quat
    env = make_env("GraspCube")
    obs, _ = env.reset(seed=0)
    target_q = quat.from_euler_xyz([0.2, -0.15, 0.6])
    act = np.concatenate([[0.03, -0.02, 0.07], target_q, [0.02]]).astype(np.float32)
    for _ in range(10):
        obs, *_ = env.step(act)
    lay = env.task.obs_layout
    assert np.linalg.norm(obs[lay["ee_pos"].slice] - act[:3]) < 0.01
    assert quat.angle_between(obs[lay["ee_quat"].slice], target_q) < 0.1
    assert abs(obs[lay["opening"].slice][0] - 0.02) < 0.004


def _quat_angle(a, b):
    return 2 * np.arccos(min(1.0, abs(float(np.dot(a, b)))))


def test_object_quat_is_the_task_observed_orientation_plus_sensor_noise():
    """The base observes the object body's true orientation (Task.observed_object_quat's default)."""
    env = make_env("GraspCube")
    obs, _ = env.reset(seed=3)
    task, part = env.unwrapped.task, get_task("GraspCube").obs_layout["object_quat"]
    true = env.unwrapped.data.xquat[task.body_id(task.object_body)]
    assert np.array_equal(task.observed_object_quat(env.unwrapped.model, env.unwrapped.data), true)
    assert _quat_angle(obs[part.slice], true) < 5 * task.noise.sensor_rot * np.sqrt(3)
