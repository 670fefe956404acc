"""The shipped `locomotion` study: Hopper-v5 on a CCIL-format pickle named on the command line or in the
environment (tests write their own small file; the authors' data never enters the repository)."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest

from benchmark.study import load_study
from tasks.errors import InputError

ENV = "CCIL_BENCH_HOPPER_DATA"


def _pickle(path: Path, obs_dim: int = 11, trajectories: int = 25) -> Path:
    rng = np.random.default_rng(0)
    data = [{"observations": rng.normal(size=(6, obs_dim)).astype(np.float32),
             "actions": rng.uniform(-1, 1, (6, 3)).astype(np.float32)} for _ in range(trajectories)]
    path.write_bytes(pickle.dumps(data))
    return path


def test_study_from_the_environment(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(ENV, str(_pickle(tmp_path / "hopper.pkl")))
    study = load_study("locomotion")
    assert len(study.cells) == 15
    assert {c.task for c in study.cells} == {"Hopper-v5"}
    assert {c.method for c in study.cells} == {"bc", "noise_bc", "ccil"}
    assert sorted({c.seed for c in study.cells}) == [0, 1, 2, 3, 4]
    assert all(c.config["action_head"] == "tanh" and c.num_demos == 25 for c in study.cells)
    ccil = [c for c in study.cells if c.method == "ccil"]
    assert {(c.config["lipschitz"], c.config["quantile"]) for c in ccil} == {(22.0, 0.85)}
    assert all(c.paired_bc_cell_id for c in study.cells if c.method != "bc")


def test_command_line_path_wins_and_is_in_the_cell_id(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(ENV, str(_pickle(tmp_path / "a.pkl")))
    other = _pickle(tmp_path / "b.pkl", trajectories=26)  # other bytes
    from_env = {c.cell_id for c in load_study("locomotion").cells}
    from_flag = {c.cell_id for c in load_study("locomotion", data_path=str(other)).cells}
    assert from_env.isdisjoint(from_flag)


def test_missing_data_says_where_to_get_it(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(ENV, raising=False)
    with pytest.raises(InputError, match=f"locomotion.toml.*github.com/personalrobotics/CCIL.*--data PATH.*{ENV}"):
        load_study("locomotion")


def test_data_of_other_dimensions_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(ENV, str(_pickle(tmp_path / "walker.pkl", obs_dim=17)))
    with pytest.raises(InputError, match="walker.pkl"):
        load_study("locomotion")
