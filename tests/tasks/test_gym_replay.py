"""The data/environment agreement check: a file recorded in an env replays in it at round-off; a file
recorded with other physics does not; the command prints and records the figures."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import gymnasium
import numpy as np
import pytest

from tasks.errors import InputError
from tasks.gym.replay import replay

HOPPER = "Hopper-v5"


def _record(steps: int = 120, **env_kwargs: object) -> list[dict[str, np.ndarray]]:
    """Trajectories of random actions in Hopper (with `env_kwargs`: other physics), CCIL's pickle layout."""
    env = gymnasium.make(HOPPER, **env_kwargs)
    rng = np.random.default_rng(0)
    trajectories, obs_list, actions = [], [], []
    obs, _ = env.reset(seed=0)
    for _ in range(steps):
        action = rng.uniform(-1, 1, 3)
        obs_list.append(obs)
        actions.append(action)
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated or len(obs_list) == 40:
            obs_list.append(obs)
            actions.append(np.zeros(3))  # the last observation's action: dropped with it (tasks.demos)
            trajectories.append({"observations": np.array(obs_list, np.float64),
                                 "actions": np.array(actions, np.float64)})
            obs_list, actions = [], []
            obs, _ = env.reset(seed=len(trajectories))
    env.close()
    return trajectories


def _arrays(trajectories: list[dict[str, np.ndarray]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    obs = np.concatenate([t["observations"][:-1] for t in trajectories])
    actions = np.concatenate([t["actions"][:-1] for t in trajectories])
    next_obs = np.concatenate([t["observations"][1:] for t in trajectories])
    return obs, actions, next_obs


def test_data_from_the_env_replays_at_round_off() -> None:
    report = replay(HOPPER, *_arrays(_record()))
    summary = report.summary()
    assert summary["restored_exactly"] > 0
    assert summary["error_p100"] < 1e-9 < summary["step_median"]


def test_data_from_other_physics_does_not() -> None:
    other = _arrays(_record(frame_skip=5))  # 10 ms of physics per step instead of 8
    summary = replay(HOPPER, *other).summary()
    assert summary["relative_error_median"] > 0.05


def test_clipped_velocities_are_counted_apart() -> None:
    obs, actions, next_obs = _arrays(_record())
    obs[0, 7] = 10.0  # a velocity at the observation's clip: the state behind it is not known
    report = replay(HOPPER, obs, actions, next_obs)
    assert report.clipped[0] and report.summary()["clipped"] == 1


def test_an_env_it_cannot_restore_is_refused() -> None:
    with pytest.raises(InputError, match="qpos\\[1:\\] \\+\\+ qvel"):
        replay(HOPPER, np.zeros((2, 12)), np.zeros((2, 3)), np.zeros((2, 12)))


def test_the_command_prints_and_records(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from benchmark.cli import main

    data = tmp_path / "hopper.pkl"
    data.write_bytes(pickle.dumps(_record()))
    out = tmp_path / "agreement.json"
    assert main(["agreement", "Hopper-v4", HOPPER, "--data-source", "ccil_pickle", "--data", str(data),
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "Hopper-v4:" in text and f"{HOPPER}:" in text and "replay the data identically" in text
    figures = json.loads(out.read_text())
    assert [f["task"] for f in figures] == ["Hopper-v4", HOPPER]
    # Demos hold float32: round-off of float32 observations, far below the reference file's 1e-2
    assert all(f["error_p100"] < 1e-4 and len(f["per_dim_rms"]) == 11 for f in figures)
