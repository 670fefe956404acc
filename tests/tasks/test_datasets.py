"""Dataset files: layout, attributes, identical bytes, nested subsets, the cache."""

import json
import os

import h5py
import numpy as np
import pytest

from tasks.datasets import content_digest, dataset_path, ensure_dataset, load_demos, make_dataset
from tasks.errors import InputError
from tasks.layout import Layout
from tasks.registry import get_task


@pytest.fixture(scope="module")
def cube_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("demos") / "cube.hdf5"
    kept, attempts = make_dataset("GraspCube", 4, 3, path)
    assert kept == 4 and attempts >= 4
    return path


def test_layout_and_attributes(cube_file):
    task = get_task("GraspCube")
    with h5py.File(cube_file, "r") as f:
        data = f["data"]
        assert sorted(data.keys()) == [f"demo_{i}" for i in range(4)]
        attrs = dict(data.attrs)
        assert attrs["task"] == "GraspCube" and attrs["task_version"] == task.version
        assert Layout.from_json(attrs["obs_layout"]) == task.obs_layout
        assert Layout.from_json(attrs["act_layout"]) == task.act_layout
        assert attrs["expert"] == task.make_expert().name
        assert attrs["seed"] == 3 and attrs["kept"] == 4 and attrs["attempts"] >= 4
        env_args = json.loads(attrs["env_args"])
        assert env_args["gym_id"] == env_args["env_name"] == "ccil_bench/GraspCube-v3"
        assert env_args["type"] == 2 and env_args["env_kwargs"] == {} and attrs["layout_version"] == 2
        assert [m.decode() for m in f["mask/train"][()]] == [f"demo_{i}" for i in range(4)]
        total = 0
        for i in range(4):
            demo = data[f"demo_{i}"]
            n = int(demo.attrs["num_samples"])
            total += n
            for what in ("obs", "next_obs"):  # one dataset per layout part: robomimic's obs keys
                assert list(demo[what]) == [p.name for p in task.obs_layout.parts]
                assert all(demo[what][p.name].shape == (n, p.size) for p in task.obs_layout.parts)
            assert demo["actions"].shape == (n, task.act_layout.dim)
            assert demo["states"].shape[0] == n and demo["rewards"].shape == demo["dones"].shape == (n,)
            assert np.array_equal(demo["obs/ee_pos"][1:], demo["next_obs/ee_pos"][:-1])
            assert demo["dones"][-1] == 1 and demo["rewards"][-1] == 1.0  # kept demos end in success
        assert attrs["total"] == total


def test_same_arguments_same_bytes(cube_file, tmp_path):
    again = tmp_path / "again.hdf5"
    make_dataset("GraspCube", 4, 3, again)
    assert again.read_bytes() == cube_file.read_bytes()
    other = tmp_path / "other.hdf5"
    make_dataset("GraspCube", 4, 4, other)
    assert other.read_bytes() != cube_file.read_bytes()


def test_nested_subsets(cube_file):
    two, four = load_demos(cube_file, 2), load_demos(cube_file)
    n = len(two.obs)
    assert four.num_demos == 4 and two.num_demos == 2
    assert np.array_equal(four.obs[:n], two.obs) and np.array_equal(four.actions[:n], two.actions)
    assert two.demo_index.max() == 1 and four.time_index[0] == 0
    assert two.sha256 == four.sha256 and two.obs.dtype == np.float32
    with pytest.raises(InputError, match="num_demos 5"):
        load_demos(cube_file, 5)


def test_ensure_dataset_caches(tmp_path, monkeypatch):
    monkeypatch.setattr(type(get_task("GraspCube")), "default_num_demos", 2)
    path = ensure_dataset("GraspCube", 9, tmp_path)
    assert path == dataset_path("GraspCube", 9, tmp_path)
    assert path.name == "GraspCube-v3-seed9.hdf5" and path.parent.name == "datasets"
    stamp = path.stat().st_mtime_ns
    assert ensure_dataset("GraspCube", 9, tmp_path).stat().st_mtime_ns == stamp  # collected once
    assert load_demos(path).num_demos == 2


def test_load_rejects_missing_file(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        load_demos(tmp_path / "nope.hdf5")


def test_file_mode_follows_umask(cube_file):
    umask = os.umask(0)
    os.umask(umask)
    assert cube_file.stat().st_mode & 0o777 == 0o666 & ~umask


def test_layout_1_files_with_flat_observations_still_load(cube_file, tmp_path):
    old = tmp_path / "layout1.hdf5"
    old.write_bytes(cube_file.read_bytes())
    with h5py.File(old, "a") as f:
        for demo in f["data"].values():
            for what in ("obs", "next_obs"):
                flat = np.concatenate([demo[what][k][()] for k in demo[what]], axis=1)
                del demo[what]
                demo[what] = flat
    new, flat = load_demos(cube_file), load_demos(old)
    for name in ("obs", "next_obs", "actions", "demo_index"):
        assert np.array_equal(getattr(new, name), getattr(flat, name))
    assert content_digest(cube_file) == content_digest(old)  # what the data is, whatever the layout
