"""Headless rendering (OSMesa) and rollout videos."""

import imageio.v2 as imageio
import numpy as np

from benchmark.study.protocol import record_rollout
from tasks.registry import make_env, make_expert


def test_rgb_array_render_headless():
    env = make_env("GraspCoin", render_mode="rgb_array", width=160, height=120)
    env.reset(seed=0)
    frame = env.render()
    env.close()
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    assert frame.std() > 5  # a scene, not a blank image


def test_record_rollout_writes_video(tmp_path):
    path = record_rollout(make_expert("GraspCube"), "GraspCube", 0, [(2, 1)], tmp_path / "r.mp4",
                          width=160, height=120)
    frames = imageio.mimread(path, memtest=False)
    assert 2 <= len(frames) <= 101 and frames[0].shape[:2] == (120, 160)
