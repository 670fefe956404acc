"""The shipped `locomotion` study: Hopper-v5 on a CCIL-format pickle named on the command line or in the
environment (tests write their own small file; the authors' data never enters the repository)."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest

from benchmark.study.design import load_study
from tasks.errors import InputError

ENV = "CCIL_BENCH_HOPPER_DATA"


def _pickle(path: Path, obs_dim: int = 11, trajectories: int = 25, act_dim: int = 3) -> Path:
    rng = np.random.default_rng(0)
    data = [{"observations": rng.normal(size=(6, obs_dim)).astype(np.float32),
             "actions": rng.uniform(-1, 1, (6, act_dim)).astype(np.float32)} for _ in range(trajectories)]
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


def test_its_power_lines_speak_of_returns_not_successes(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from benchmark.study.plan import describe_study_power

    monkeypatch.setenv(ENV, str(_pickle(tmp_path / "hopper.pkl")))
    text = describe_study_power(load_study("locomotion"), finished={})
    assert "48 trials" not in text and "pts" not in text and "BC at" not in text
    assert "Hopper-v5: seed SD of the mean return not known yet" in text
    assert "ccil demos=25: 5 seeds: detects a difference of 2.4 seed SDs" in text


def test_the_return_planner_matches_a_simulation_of_the_seed_t_test() -> None:
    """The noncentral-t answer against the test the report runs (`returns.seed_t`) on simulated seeds:
    at the planned difference the rejection rate is the planned power, at no difference the level."""
    from benchmark.stats.power import return_detectable_difference, return_seeds_needed
    from benchmark.stats.statistics import seed_t

    rng = np.random.default_rng(0)
    k, sd = 5, 300.0
    gain = return_detectable_difference(k, sd)
    assert 2.3 * sd < gain < 2.5 * sd

    def rejects(difference: float) -> float:
        a = rng.normal(1000 + difference, sd, (4000, k))
        b = rng.normal(1000, sd, (4000, k))
        return float(np.mean([seed_t(x, y)[0] < 0.05 for x, y in zip(a, b, strict=True)]))

    assert abs(rejects(gain) - 0.8) < 0.03
    assert abs(rejects(0.0) - 0.05) < 0.015
    assert return_seeds_needed(1.0) == 18  # the planner's answer for a gain of one seed SD
    assert return_detectable_difference(18, 1.0) <= 1.0 < return_detectable_difference(17, 1.0)


def test_the_authors_study_runs_both_configurations_under_the_authors_noise(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(ENV, str(_pickle(tmp_path / "hopper.pkl")))
    study = load_study("locomotion_authors")
    assert len(study.cells) == 30 and {c.task for c in study.cells} == {"Hopper-v5"}
    assert {(c.eval_noise, c.eval_noise_size) for c in study.cells} == {("mix", 0.01)}
    by_id = {c.cell_id: c for c in study.cells}
    for exp, epochs in (("project", 0), ("authors", 200)):
        cells = [c for c in study.cells if c.experiments == (exp,)]
        assert len(cells) == 15 and {c.config["train_epochs"] for c in cells} == {epochs}
        assert sorted({c.seed for c in cells}) == [0, 1, 2, 3, 4]
        for c in cells:  # each method is compared with the BC of its own configuration
            if c.method != "bc":
                assert by_id[c.paired_bc_cell_id].experiments == (exp,)
    authors = {k: v for c in study.cells if c.method == "ccil" and c.experiments == ("authors",)
               for k, v in c.config.items()}
    assert authors | {"lipschitz": "inf", "soft_lipschitz": 2.0, "soft_lipschitz_weight": 5e-4,
                      "soft_lipschitz_eps": 3e-4, "soft_lipschitz_samples": 5, "dynamics_epochs": 200,
                      "generator": "backtrack", "label_selection": "absolute", "label_epsilon": 10.0,
                      "normalize_with_labels": True, "action_head": "tanh"} == authors
    # the project's cells are the `locomotion` study's configuration, evaluated under noise: new ids
    plain = {c.cell_id for c in load_study("locomotion").cells}
    assert plain.isdisjoint(by_id)


UNLISTED = """
name = "cheetah"
[data]
source = "ccil_pickle"
path = "{path}"
[[experiment]]
name = "a"
tasks = ["{task}"]
methods = ["bc"]
num_demos = [5]
seeds = [0]
"""


def test_a_study_takes_any_installed_gymnasium_id(tmp_path: Path) -> None:
    # HalfCheetah-v4 is listed nowhere: the gym family resolves it, as `train` and `diagnose` do
    data = _pickle(tmp_path / "cheetah.pkl", obs_dim=17, act_dim=6)
    study_file = tmp_path / "cheetah.toml"
    study_file.write_text(UNLISTED.format(path=data, task="HalfCheetah-v4"))
    study = load_study(study_file)
    assert [(c.task, c.method, c.num_demos) for c in study.cells] == [("HalfCheetah-v4", "bc", 5)]


def test_an_unknown_task_names_what_is_allowed(tmp_path: Path) -> None:
    study_file = tmp_path / "typo.toml"
    study_file.write_text(UNLISTED.format(path=_pickle(tmp_path / "x.pkl"), task="HalfCheetah"))
    with pytest.raises(InputError, match=r"typo.toml: experiment 'a'.tasks: unknown value 'HalfCheetah'; "
                                         r"allowed: GraspCube, .*Hopper-v5.*or any installed gymnasium env id"):
        load_study(study_file)
    study_file.write_text(UNLISTED.format(path=_pickle(tmp_path / "x.pkl"), task="NoSuchEnv-v3"))
    with pytest.raises(InputError, match="tasks: task 'NoSuchEnv-v3': not an installed gymnasium env id"):
        load_study(study_file)


def test_task_help_is_the_registry_s(capsys: pytest.CaptureFixture) -> None:
    from benchmark.cli import main
    from tasks.registry import task_names

    for command in ("diagnose", "train", "evaluate", "demos"):
        with pytest.raises(SystemExit):
            main([command, "--help"])
        text = " ".join(capsys.readouterr().out.split())
        assert all(name in text for name in task_names()), (command, text)
        assert "any installed gymnasium env id" in text, command


def test_an_export_checks_the_ids_of_cells_with_added_options_and_evaluation_noise(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # import recomputes every cell id from its cell_config.json: options added since records existed (left
    # out of ids at their defaults) and the evaluation noise must hash as the study does, or such a record
    # could never be imported
    import json

    from benchmark.record.transfer import _config_cell_id

    monkeypatch.setenv(ENV, str(_pickle(tmp_path / "hopper.pkl")))
    cells = load_study("locomotion_authors").cells
    assert {c.config["train_epochs"] for c in cells} == {0, 200}  # an added option, at and off its default
    for cell in cells:
        config = json.loads(json.dumps(cell.resolved()))
        assert _config_cell_id(tmp_path / "cell_config.json", config) == cell.cell_id, cell.cell_id
