"""robomimic's own readers open this project's dataset files (robomimic 0.3.0: `tox -e robomimic`)."""

import json

import h5py
import numpy as np
import pytest

from tasks.datasets import load_demos, make_dataset
from tasks.registry import get_task

pytestmark = pytest.mark.robomimic


def test_robomimic_sequence_dataset_reads_a_project_file(tmp_path):
    dataset_module = pytest.importorskip("robomimic.utils.dataset", reason="robomimic is not installed here")
    import robomimic.envs.env_base as env_base
    import robomimic.utils.obs_utils as obs_utils

    task = get_task("GraspCube")
    path = tmp_path / "cube.hdf5"
    make_dataset("GraspCube", 2, 0, path)
    keys = [p.name for p in task.obs_layout.parts]
    obs_utils.initialize_obs_utils_with_obs_specs({"obs": {"low_dim": keys}})
    dataset = dataset_module.SequenceDataset(
        hdf5_path=str(path), obs_keys=keys, dataset_keys=("actions", "rewards", "dones"),
        hdf5_cache_mode="all", hdf5_use_swmr=False, filter_by_attribute="train", load_next_obs=True)
    demos = load_demos(path)
    assert len(dataset) == len(demos.obs) and dataset.demos == ["demo_0", "demo_1"]
    for index in (0, len(dataset) - 1):
        item = dataset[index]
        flat = np.concatenate([item["obs"][k][0] for k in keys])
        next_flat = np.concatenate([item["next_obs"][k][0] for k in keys])
        assert np.array_equal(flat, demos.obs[index]) and np.array_equal(next_flat, demos.next_obs[index])
        assert np.array_equal(item["actions"][0], demos.actions[index])
    with h5py.File(path, "r") as f:
        env_args = json.loads(f["data"].attrs["env_args"])
    assert env_args["env_name"] == task.gym_id and env_args["type"] == env_base.EnvType.GYM_TYPE
    assert env_args["env_kwargs"] == {}
