"""Bad hyperparameters and datasets: an InputError naming the field and value, before any work."""

import dataclasses
import math

import numpy as np
import pytest
from baselines_synthetic import linear_demos, linear_system

from baselines.ccil import CCILConfig
from baselines.noise_bc import NoiseBCConfig
from baselines.registry import METHODS, get_method
from baselines.training import TrainingError
from tasks.errors import InputError


@pytest.mark.parametrize(("cls", "field", "value"), [
    (CCILConfig, "quantile", 1.5), (CCILConfig, "quantile", -0.1), (CCILConfig, "lipschitz", 0),
    (CCILConfig, "lipschitz", -2.0), (NoiseBCConfig, "noise_std", -0.1), (CCILConfig, "generator", "magic"),
    (CCILConfig, "label_selection", "best"), (CCILConfig, "train_steps", 0), (CCILConfig, "lr", "fast"),
    (CCILConfig, "hidden_sizes", "256,x"), (CCILConfig, "quantile", "nan"),
])
def test_bad_hyperparameter_names_field_and_value(cls, field, value):
    with pytest.raises(InputError) as info:
        cls.from_dict({field: value})
    assert repr(field) in str(info.value) and str(value) in str(info.value)


def test_unknown_hyperparameter_and_method():
    with pytest.raises(InputError, match="unknown hyperparameter.*'quantil'"):
        CCILConfig.from_dict({"quantil": 0.5})
    with pytest.raises(InputError, match="unknown method 'dagger'.*'bc', 'noise_bc', 'ccil'"):
        get_method("dagger")


@pytest.mark.parametrize("name", list(METHODS))
def test_configs_round_trip_through_json_like_dicts(name):
    cls = METHODS[name].config_cls
    config = cls.from_dict({})
    assert cls.from_dict(config.to_dict()) == config
    assert cls.from_dict(dataclasses.asdict(config)) == config
    assert set(cls.help()) == {f.name for f in dataclasses.fields(cls)}


def test_cli_style_strings_are_parsed():
    config = CCILConfig.from_dict({"lipschitz": "inf", "quantile": "0.25", "hidden_sizes": "128,64",
                                   "train_steps": "10"})
    assert math.isinf(config.lipschitz) and config.quantile == 0.25
    assert config.hidden_sizes == (128, 64) and config.train_steps == 10
    assert config.to_dict()["lipschitz"] == "inf"


def test_empty_or_nan_dataset_is_refused():
    demos = linear_demos(linear_system(), num_demos=3)
    nan = dataclasses.replace(demos, obs=demos.obs.copy())
    nan.obs[5, 1] = np.nan
    with pytest.raises(InputError, match="`obs` holds NaN"):
        get_method("bc").fit(nan, {}, seed=0)
    empty = dataclasses.replace(demos, obs=demos.obs[:0], next_obs=demos.next_obs[:0], actions=demos.actions[:0],
                                num_demos=0)
    with pytest.raises(InputError, match="no transitions"):
        get_method("ccil").fit(empty, {}, seed=0)


def test_a_loss_that_becomes_nan_stops_training_with_an_error():
    demos = linear_demos(linear_system(), num_demos=3)
    with pytest.raises(TrainingError, match="loss became (nan|inf)"):
        get_method("bc").fit(demos, {"lr": 1e30, "train_steps": 50, "hidden_sizes": [8]}, seed=0)


def test_bc_needs_no_next_observations_and_ccil_says_it_does():
    demos = dataclasses.replace(linear_demos(linear_system(), num_demos=3), next_obs=None)
    get_method("bc").fit(demos, {"train_steps": 5, "hidden_sizes": [8]}, seed=0)
    with pytest.raises(InputError, match="no `next_obs`; this method needs obs, next_obs, actions"):
        get_method("ccil").fit(demos, {}, seed=0)


def test_stages_are_declared_and_passed_by_name():
    ccil = get_method("ccil")
    assert [s.name for s in ccil.stages] == ["dynamics"] and get_method("bc").stages == ()
    key = ccil.stage("dynamics").key(CCILConfig.from_dict({"quantile": 0.3}))
    assert key == ccil.stage("dynamics").key(CCILConfig.from_dict({"quantile": 0.9}))  # shared across q
    with pytest.raises(InputError, match="unknown stage.*'dynamic'"):
        ccil.fit(linear_demos(linear_system(), num_demos=3), {}, seed=0, stages={"dynamic": None})


def test_list_prints_every_methods_hyperparameters(capsys, monkeypatch):
    from benchmark.cli import main

    monkeypatch.delenv("CCIL_BENCH_HOPPER_DATA", raising=False)  # a study's data file missing: list goes on
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for method in METHODS.values():
        for name, text in method.config_cls.help().items():
            assert f"{name:24s} {text}" in out
    assert "chopsticks, scored by success" in out and "(shared stages: dynamics)" in out
    assert "locomotion" in out and "not expandable here" in out and "smoke" in out
