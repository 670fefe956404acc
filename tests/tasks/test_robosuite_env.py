"""The robosuite family's env wrapper on robosuite's real Lift and NutAssemblySquare scenes."""

from __future__ import annotations

import numpy as np
import pytest

from tasks import quat
from tasks.robosuite.env import RobosuiteEnv
from tasks.robosuite.lift import Lift
from tasks.robosuite.nut_assembly_square import NutAssemblySquare
from tasks.scripted import action


@pytest.fixture(scope="module")
def lift() -> RobosuiteEnv:
    env = RobosuiteEnv(Lift())
    yield env
    env.close()


def test_layouts_are_the_shared_part_names(lift):
    task = lift.task
    names = [p.name for p in task.obs_layout.parts]
    assert names == ["ee_pos", "ee_quat", "opening", "object_pos", "object_quat"]
    assert [p.name for p in task.act_layout.parts] == ["target_pos", "target_quat", "target_opening"]
    assert [p.name for p in NutAssemblySquare().obs_layout.parts][-1] == "peg_pos"
    obs, _ = lift.reset(seed=0, options={"initial_condition": 0})
    assert obs.dtype == np.float32 and obs.shape == (task.obs_layout.dim,)
    assert lift.observation_space.contains(obs)


def test_reset_is_repeatable_and_independent_of_history(lift):
    first, _ = lift.reset(seed=11, options={"initial_condition": 5})
    state = lift.state()
    for _ in range(5):
        lift.step(lift.action_space.sample())
    lift.reset(seed=99)
    again, info = lift.reset(seed=11, options={"initial_condition": 5})
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(state, lift.state())
    assert info["initial_condition"] == 5
    other, _ = lift.reset(seed=12, options={"initial_condition": 5})
    assert not np.array_equal(first, other)  # another trial seed: other noise


def test_initial_conditions_place_the_cube_and_demos_avoid_them(lift):
    task = lift.task
    assert task.initial_conditions.shape == (16, 3)
    for ic in (0, 7, 15):
        lift.reset(seed=ic, options={"initial_condition": ic})
        body = lift.env.cube_body_id
        xy = lift.env.sim.data.body_xpos[body][:2] - np.asarray(lift.env.table_offset)[:2]
        # placement jitter (3 mm) plus the settling of robosuite's 1 cm drop
        assert np.linalg.norm(xy - task.initial_conditions[ic, :2]) < 0.015
    rng = np.random.default_rng(0)
    for _ in range(200):
        assert not task.near_initial_condition(task.sample_demo_placement(rng))


def test_absolute_pose_targets_are_tracked(lift):
    """The action is an absolute pose: the grip site goes to the target position and heading."""
    obs, _ = lift.reset(seed=3, options={"initial_condition": 3})
    goal = obs[:3].astype(np.float64) + np.array([0.05, -0.04, -0.06])
    for _ in range(30):
        obs, *_ = lift.step(action(goal, 0.4, 0.08))
    assert np.linalg.norm(obs[:3] - goal) < 0.02
    assert abs(quat.yaw_of(obs[3:7]) - 0.4) < 0.1
    assert obs[7] > 0.06  # open
    for _ in range(15):
        obs, *_ = lift.step(action(goal, 0.4, 0.0))
    assert obs[7] < 0.01  # closed on nothing


def test_success_is_robosuites_check(lift):
    lift.reset(seed=0, options={"initial_condition": 0})
    _, reward, terminated, truncated, info = lift.step(action(lift.env.sim.data.site_xpos[lift._site], 0.0, 0.08))
    assert not terminated and reward == 0.0 and not info["success"]
    # Lift the cube by hand (its free joint): robosuite's own predicate says lifted
    sim = lift.env.sim
    adr = sim.model.get_joint_qpos_addr(lift.env.cube.joints[0])
    sim.data.qpos[adr[0] + 2] += 0.2
    sim.forward()
    assert lift.env._check_success()
    _, reward, terminated, truncated, info = lift.step(action(sim.data.site_xpos[lift._site], 0.0, 0.08))
    assert terminated and reward == 1.0 and info["success"] and not truncated


def test_time_limit_truncates(lift):
    obs, _ = lift.reset(seed=1, options={"initial_condition": 1})
    hold = action(obs[:3].astype(np.float64), 0.0, 0.08)
    for step in range(lift.task.max_steps):
        _, _, terminated, truncated, info = lift.step(hold)
        assert not terminated
        assert truncated == (step == lift.task.max_steps - 1)
    assert info["steps"] == lift.task.max_steps


def test_bad_actions_are_refused(lift):
    lift.reset(seed=0)
    with pytest.raises(ValueError, match="8 finite floats"):
        lift.step(np.zeros(7))
    with pytest.raises(ValueError, match="8 finite floats"):
        lift.step(np.full(8, np.nan))


def test_expert_lifts_the_cube(lift):
    from tasks.rollout import run_episodes

    task = lift.task
    episodes = run_episodes(task, task.make_expert(), [5, 6], [{"initial_condition": 2}, {"initial_condition": 9}],
                            policy_seed=0, envs=[lift, RobosuiteEnv(task)])
    assert all(e.success for e in episodes), [e.steps for e in episodes]
