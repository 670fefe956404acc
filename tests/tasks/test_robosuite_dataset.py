"""A robosuite task's dataset file is in robomimic's own layout for robosuite: `env_args` that rebuild the
env with robosuite (`env_name`, `type` 1, `env_kwargs`), `obs/<key>` groups, and `states` that robosuite's
`sim.set_state_from_flattened` restores."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from tasks.datasets import load_demos, make_dataset
from tasks.registry import get_task
from tasks.robosuite import suite

SENSOR_SIGMAS = 6  # observed values lie within this many sensor-noise sigmas of the restored state's


@pytest.fixture(scope="module")
def lift_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("robosuite") / "lift.hdf5"
    kept, attempts = make_dataset("Lift", 2, seed=0, path=path)
    assert kept == 2
    return path


def test_layout_is_robomimics(lift_file):
    spec = get_task("Lift")
    with h5py.File(lift_file, "r") as f:
        data = f["data"]
        env_args = json.loads(data.attrs["env_args"])
        assert env_args["env_name"] == "Lift" and env_args["type"] == 1
        kwargs = env_args["env_kwargs"]
        assert kwargs["robots"] == ["Panda"] and kwargs["control_freq"] == 20
        arm = kwargs["controller_configs"]["body_parts"]["right"]
        assert (arm["type"], arm["input_type"], arm["input_ref_frame"]) == ("OSC_POSE", "absolute", "world")
        assert int(data.attrs["total"]) == sum(int(data[d].attrs["num_samples"]) for d in ("demo_0", "demo_1"))
        for name in ("demo_0", "demo_1"):
            demo = data[name]
            n = int(demo.attrs["num_samples"])
            for group in ("obs", "next_obs"):
                assert sorted(demo[group]) == sorted(p.name for p in spec.obs_layout.parts)
                for part in spec.obs_layout.parts:
                    assert demo[group][part.name].shape == (n, part.size)
            assert demo["actions"].shape == (n, spec.act_layout.dim)
            assert demo["rewards"].shape == (n,) and demo["dones"].shape == (n,)
            assert demo["dones"][-1] == 1 and demo["rewards"][-1] == 1.0  # kept demos end in success


def test_states_restore_in_robosuite(lift_file):
    """Rebuild the env from the file's env_args alone and restore every 10th state: the file's
    observations are the restored state's true values plus sensor noise."""
    robosuite = suite.load()
    spec = get_task("Lift")
    with h5py.File(lift_file, "r") as f:
        env_args = json.loads(f["data"].attrs["env_args"])
        demo = f["data/demo_0"]
        states = demo["states"][()]
        obs = {k: demo["obs"][k][()] for k in demo["obs"]}
    env = robosuite.make(env_args["env_name"], **env_args["env_kwargs"])
    env.reset()
    assert states.shape[1] == 1 + env.sim.model.nq + env.sim.model.nv  # time, qpos, qvel
    cube = env.sim.model.body_name2id(env.cube.root_body)
    site = env.robots[0].eef_site_id["right"]
    sigma = spec.noise.sensor_pos * SENSOR_SIGMAS
    for t in range(0, len(states), 10):
        env.sim.set_state_from_flattened(states[t])
        env.sim.forward()
        np.testing.assert_allclose(obs["object_pos"][t], env.sim.data.body_xpos[cube], atol=sigma)
        np.testing.assert_allclose(obs["ee_pos"][t], env.sim.data.site_xpos[site], atol=sigma)
    env.close()


def test_loads_for_training(lift_file):
    demos = load_demos(lift_file)
    spec = get_task("Lift")
    assert demos.num_demos == 2 and demos.obs.shape[1] == spec.obs_layout.dim
    assert demos.obs_layout == spec.obs_layout and demos.act_layout == spec.act_layout
