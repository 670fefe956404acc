"""Success predicates on states that must pass and states that must fail."""

import mujoco
import numpy as np
import pytest

from tasks.chopsticks import scene
from tasks.chopsticks.env import ChopstickEnv
from tasks.registry import get_task

TASKS = ["GraspCube", "GraspCoin"]


def _hold_at(env, z_lift, close=True):
    """Settle a grasp: put the object between the sticks at TCP height z and squeeze (or not)."""
    m, d = env.model, env.data
    obs, _ = env.reset(seed=0, options={"initial_condition": 0})
    rest_z = float(d.xpos[env._object][2])
    x, y = d.xpos[env._object][:2]
    width = env.task.make_expert().params.width
    tcp_z = rest_z + z_lift - scene.STICK_RADIUS
    theta_open = float(scene.opening_to_angle(width + 0.002))
    theta_grip = float(scene.opening_to_angle(width - 0.006 if close else width + 0.01))
    setpoint = np.array([x, y, tcp_z, 0, 0, 0, theta_open, theta_open])
    d.qpos[env._ee_qpos] = setpoint[:6]
    d.qpos[env._stick_qpos] = theta_open
    adr = m.jnt_qposadr[m.body("object").jntadr[0]]
    d.qpos[adr + 2] = rest_z + z_lift
    d.qvel[:] = 0
    d.ctrl[:] = d.act[:] = setpoint
    d.ctrl[6:] = theta_grip
    mujoco.mj_forward(m, d)
    mujoco.mj_step(m, d, nstep=100)
    return env.task.is_success(m, d), float(d.xpos[env._object][2]) - rest_z


@pytest.mark.parametrize("name", TASKS)
def test_held_high_passes(name):
    ok, lift = _hold_at(ChopstickEnv(get_task(name)), 0.04)
    assert lift > 0.035 and ok


@pytest.mark.parametrize("name", TASKS)
def test_held_low_fails(name):
    ok, lift = _hold_at(ChopstickEnv(get_task(name)), 0.02)
    assert 0.0 < lift < 0.03 and not ok


@pytest.mark.parametrize("name", TASKS)
def test_high_but_not_held_fails(name):
    env = ChopstickEnv(get_task(name))
    env.reset(seed=0, options={"initial_condition": 0})
    m, d = env.model, env.data
    adr = m.jnt_qposadr[m.body("object").jntadr[0]]
    d.qpos[adr + 2] += 0.05  # in the air, released: falling
    mujoco.mj_forward(m, d)
    assert not env.task.is_success(m, d)


@pytest.mark.parametrize("name", TASKS)
def test_resting_on_table_fails(name):
    env = ChopstickEnv(get_task(name))
    env.reset(seed=0, options={"initial_condition": 5})
    assert not env.task.is_success(env.model, env.data)
