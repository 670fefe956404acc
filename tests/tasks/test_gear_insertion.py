"""GearInsertion: the scene's geometry, the success predicate, initial conditions, determinism, expert."""

import mujoco
import numpy as np

from benchmark.study.protocol import evaluate
from tasks import quat
from tasks.chopsticks import gear_insertion as gi
from tasks.chopsticks import scene
from tasks.chopsticks.env import STATE_SPEC, ChopstickEnv
from tasks.datasets import attempt_seed
from tasks.registry import get_task, make_env

NAME = "GearInsertion"


def test_observation_has_the_hole_position():
    env = make_env(NAME)
    obs, _ = env.reset(seed=0, options={"initial_condition": 2})
    part = get_task(NAME).obs_layout["hole_pos"]
    assert part.kind == "position"
    true = gi.hole_mouth(env.model, env.data)
    assert np.linalg.norm(obs[part.slice] - true) < 5 * gi.NOISE.sensor_pos  # true value plus sensor noise
    assert abs(true[2] - gi.BOARD_THICKNESS) < 1e-12


def test_axle_tilt_drops_the_turn_about_the_axle_and_keeps_the_axle():
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = quat.normalize(rng.standard_normal(4))
        turned = quat.mul(q, quat.from_yaw(rng.uniform(-np.pi, np.pi)))  # turned about the body's own z
        a, b = gi.axle_tilt(quat.to_matrix(q).reshape(-1)), gi.axle_tilt(quat.to_matrix(turned).reshape(-1))
        assert np.allclose(a, b, atol=1e-12) and a[0] >= 0 and a[3] == 0.0
        assert np.allclose(quat.to_matrix(a)[:, 2], quat.to_matrix(q)[:, 2], atol=1e-12)
    tilted = quat.from_rotvec([0.0, 0.3, 0.0])  # a tilt alone is kept as it is
    assert np.allclose(gi.axle_tilt(quat.to_matrix(tilted).reshape(-1)), tilted, atol=1e-12)


def test_observed_gear_orientation_hides_its_heading():
    """The gear starts upright at a random heading: observed, it is upright (identity) up to sensor noise."""
    task, part = get_task(NAME), get_task(NAME).obs_layout["object_quat"]
    env = make_env(NAME)
    headings = []
    for seed in range(4):
        obs, _ = env.reset(seed=seed, options={"initial_condition": 1})
        q = obs[part.slice].astype(np.float64)
        assert 2 * np.arccos(min(1.0, abs(q[0]))) < 5 * gi.NOISE.sensor_rot * np.sqrt(3)
        headings.append(quat.yaw_of(env.unwrapped.data.xquat[task.body_id("gear")]))
    assert np.ptp(headings) > 0.5  # the true headings differ


def test_hole_leaves_the_stated_clearance():
    """The narrowest gap between the axle and the 16 wedges is 0.2 mm (from the compiled meshes)."""
    env = make_env(NAME)
    env.reset(seed=0, options={"initial_condition": 0})
    m, d = env.model, env.data
    mouth = gi.hole_mouth(m, d)
    gaps = []
    for i in range(gi.WEDGES):
        g = m.geom(f"board{i}")
        mesh = m.mesh(g.dataid[0])
        verts = m.mesh_vert[mesh.vertadr[0]:mesh.vertadr[0] + mesh.vertnum[0]]
        world = d.geom_xpos[g.id] + verts @ d.geom_xmat[g.id].reshape(3, 3).T
        inner = world[np.abs(world[:, 2]) < 1e-9]  # bottom face
        inner = inner[np.argsort(np.hypot(*(inner[:, :2] - mouth[:2]).T))[:2]]
        a, b = inner[0, :2] - mouth[:2], inner[1, :2] - mouth[:2]  # inner edge; distance of the axis to it
        gaps.append(abs(a[0] * b[1] - a[1] * b[0]) / np.linalg.norm(a - b) - gi.AXLE_RADIUS)
    assert np.allclose(gaps, 0.0002, atol=1e-7)


def _grasp(depth: float, close: bool = True, push: float = 0.0, steps: int = 150):
    """Settle a state with the gear's axle `depth` below the board's top, on the hole's axis, the sticks
    squeezing its rim (close) or open; `push` moves the hand's set point sideways (m, along x)."""
    env = ChopstickEnv(get_task(NAME))
    env.reset(seed=0, options={"initial_condition": 0})
    m, d = env.model, env.data
    mouth = gi.hole_mouth(m, d)
    disc = mouth + np.array([0.0, 0.0, gi.AXLE_LENGTH + gi.DISC_HALF - depth])
    tcp = disc - np.array([0.0, 0.0, gi.DISC_HALF - 0.0005])
    # The sticks start just touching the rim (they lean, so the gap at the contact is below the tip gap).
    theta_touch = float(scene.opening_to_angle(2 * gi.DISC_RADIUS + 0.0002))
    theta = float(scene.opening_to_angle(gi.SQUEEZE if close else gi.WIDE))
    ee = [m.joint(j).qposadr[0] for j in scene.EE_JOINTS]
    sticks = [m.joint(j).qposadr[0] for j in scene.STICK_JOINTS]
    adr = m.joint("gear").qposadr[0]
    d.qpos[adr:adr + 7] = (*disc, 1.0, 0.0, 0.0, 0.0)
    d.qpos[ee] = (*tcp, 0.0, 0.0, 0.0)
    d.qpos[sticks] = theta_touch
    d.qvel[:] = 0
    d.ctrl[:] = d.act[:] = (*tcp, 0.0, 0.0, 0.0, theta, theta)
    d.ctrl[0] += push
    mujoco.mj_forward(m, d)
    mujoco.mj_step(m, d, nstep=steps)
    return env, gi.insertion(m, d)


def test_inserted_and_held_passes():
    env, (depth, lateral) = _grasp(gi.INSERT_DEPTH + 0.001)
    assert depth > gi.INSERT_DEPTH + 0.0005 and lateral < gi.HOLE_RADIUS
    assert env.task.is_success(env.model, env.data)


def test_inserted_but_released_fails():
    env, (depth, _) = _grasp(gi.INSERT_DEPTH + 0.001, close=False)
    assert depth > gi.INSERT_DEPTH  # it fell in by itself: depth alone must not count
    assert not env.task.is_success(env.model, env.data)


def test_held_above_the_hole_fails():
    env, (depth, lateral) = _grasp(-0.002)
    assert depth < 0 and lateral < gi.HOLE_RADIUS
    assert not env.task.is_success(env.model, env.data)


def test_partially_inserted_fails():
    """Past the lead-in and into the 0.2 mm bore, but not deep enough."""
    env, (depth, lateral) = _grasp(gi.INSERT_DEPTH - 0.0015)
    assert gi.CHAMFER + 0.001 < depth < gi.INSERT_DEPTH and lateral < gi.HOLE_RADIUS
    assert not env.task.is_success(env.model, env.data)


def test_pushed_sideways_the_axle_stays_within_the_clearance():
    """Stiff board contacts: the axle does not sink into the wall by much more than the 0.2 mm gap."""
    env, (depth, lateral) = _grasp(gi.INSERT_DEPTH + 0.001, push=0.002, steps=300)
    assert depth > gi.INSERT_DEPTH
    assert 0.00015 < lateral < 0.0003


def test_sixteen_fixed_distinct_conditions_and_no_demo_starts_there():
    task = get_task(NAME)
    ics = task.initial_conditions
    assert ics.shape == (16, 2)  # feeder positions; the board stands at BOARD_POS
    assert np.array_equal(type(task)().initial_conditions, ics)
    dists = np.linalg.norm(ics[:, None] - ics[None], axis=-1) + np.eye(16)
    assert dists.min() > 0.015  # spread over the feeder's part of the workspace
    assert np.all(ics >= gi.FEEDER_LOW) and np.all(ics <= gi.FEEDER_HIGH)
    env = ChopstickEnv(task)
    for attempt in range(100):
        _, info = env.reset(seed=attempt_seed(NAME, 0, attempt))
        assert info["initial_condition"] == -1 and not task.near_initial_condition(info["placement"])
        # the board is jittered about its fixed place (placement_pos, 2 mm), never placed elsewhere
        board = env.data.mocap_pos[env.model.body("board").mocapid[0]][:2]
        assert np.linalg.norm(board - gi.BOARD_POS) < 5 * np.sqrt(2) * gi.NOISE.placement_pos
    assert task.near_initial_condition(ics[3] + 0.001)
    assert not task.near_initial_condition(ics[3] + 0.005)


def test_expert_inserts_the_gear_in_one_trial():
    env = make_env(NAME)
    expert = get_task(NAME).make_expert()
    expert.reset(1, seed=0)
    obs, _ = env.reset(seed=0, options={"initial_condition": 9})
    for _ in range(gi.MAX_STEPS):
        obs, _, terminated, truncated, _ = env.step(expert.act(obs[None], np.array([0]))[0])
        if terminated or truncated:
            break
    assert terminated
    depth, lateral = gi.insertion(env.model, env.data)
    assert depth >= gi.INSERT_DEPTH and lateral < gi.HOLE_RADIUS


def test_expert_succeeds_in_at_least_80_percent_of_the_protocol():
    task = get_task(NAME)
    result = evaluate(task.make_expert(), NAME, eval_seed=0)
    assert result.n_trials == 48 and result.n_success >= 39  # >= 80%


def test_state_restores_the_placed_fixtures():
    """The board and the feeder are mocap bodies: the recorded state must carry their placement."""
    env = ChopstickEnv(get_task(NAME))
    env.reset(seed=0, options={"initial_condition": 5})
    state, mouth = env.state(), gi.hole_mouth(env.model, env.data).copy()
    env.reset(seed=1, options={"initial_condition": 0})
    assert not np.allclose(gi.hole_mouth(env.model, env.data), mouth)
    mujoco.mj_setState(env.model, env.data, state, STATE_SPEC)
    mujoco.mj_forward(env.model, env.data)
    assert np.array_equal(gi.hole_mouth(env.model, env.data), mouth)
    assert np.array_equal(env.state(), state)
