"""The study file's declared schema (benchmark/study/schema.py): its JSON Schema for editors (`benchmark schema`)
takes every shipped study and refuses a bad one; a plugin method is covered with no edit (its fields in the
schema, its values checked by its config class, its hyperparameters in `benchmark list`)."""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass
from pathlib import Path

import jsonschema
import pytest

from benchmark.cli import main
from benchmark.study.design import STUDIES_DIR, load_study
from tasks.errors import InputError
from tests.runner.conftest import MICRO, assert_study_refused, write_study

PLUGIN = pytest.importorskip("ccil_bench_ensemble.ensemble")
VALIDATORS = (jsonschema.Draft202012Validator, jsonschema.Draft7Validator)


@pytest.fixture(scope="module")
def study_schema(tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("schema") / "study.schema.json"
    assert main(["schema", "--out", str(out)]) == 0
    schema = json.loads(out.read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    return schema


@pytest.mark.parametrize("path", sorted(STUDIES_DIR.glob("*.toml")), ids=lambda p: p.stem)
def test_every_shipped_study_is_valid_against_the_exported_schema(study_schema: dict, path: Path) -> None:
    study = tomllib.loads(path.read_text())
    for validator in VALIDATORS:
        assert not [e.message for e in validator(study_schema).iter_errors(study)]


@pytest.mark.parametrize(("change", "path"), [
    (lambda s: s["experiment"][0].update(seeds=[-1]), ["experiment", 0, "seeds", 0]),
    (lambda s: s["experiment"][0].update(seeds=[0, 0]), ["experiment", 0, "seeds"]),
    (lambda s: s["experiment"][0].update(seed=[0]), ["experiment", 0]),
    (lambda s: s["experiment"][0].update(kind="dynamic"), ["experiment", 0, "kind"]),
    (lambda s: s["experiment"][0].update(methods=["cil"]), ["experiment", 0, "methods", 0]),
    (lambda s: s["hyperparameters"]["ccil"].update(lipshitz=5.0), ["hyperparameters", "ccil"]),
    (lambda s: s.update(grid={"bc_ensemble": {"members": []}}), ["grid", "bc_ensemble", "members"]),
    # (not "micro\n": python's re.search lets `$` match before a last newline; an editor's ECMA or Rust
    # regex does not, and the study's own check matches names whole)
    (lambda s: s.update(name="mi/cro"), ["name"]),
    (lambda s: s.update(data_seed=-1), ["data_seed"]),
    (lambda s: s.pop("experiment"), []),
])
def test_the_exported_schema_refuses_a_bad_study_at_its_field(study_schema: dict, change, path: list) -> None:
    study = tomllib.loads(MICRO)
    assert not list(jsonschema.Draft202012Validator(study_schema).iter_errors(study))
    change(study)
    for validator in VALIDATORS:
        errors = list(validator(study_schema).iter_errors(study))
        assert [list(e.absolute_path) for e in errors] == [path]


def test_the_schema_holds_each_methods_hyperparameters_with_type_default_and_help(study_schema: dict) -> None:
    tables = study_schema["$defs"]["Hyperparameters"]["properties"]
    assert list(tables) == ["bc", "noise_bc", "ccil", "bc_ensemble"]  # the plugin's from the registry
    members = tables["bc_ensemble"]["properties"]["members"]
    assert members["type"] == "integer" and members["default"] == 3
    assert "BC policies in the ensemble" in members["description"] and "1..64" in members["description"]
    assert tables["ccil"]["properties"]["lipschitz"]["default"] == "inf"
    assert tables["ccil"]["additionalProperties"] is False
    kinds = study_schema["$defs"]["Experiment"]["properties"]["kind"]["enum"]
    assert kinds == ["agent", "dynamics"]
    grid = study_schema["$defs"]["Grid"]["properties"]["ccil"]["properties"]["hidden_sizes"]
    assert grid["type"] == "array" and grid["items"]["items"] == {"type": "integer"}


PLUGIN_STUDY = MICRO.replace('methods = ["bc", "ccil"]', 'methods = ["bc", "bc_ensemble"]', 1)


@pytest.mark.parametrize(("table", "fragments"), [
    ("[hyperparameters.bc_ensemble]\nmember = 2\n",
     ["hyperparameters.bc_ensemble.member: unknown field; allowed: ", "members"]),
    ("[hyperparameters.bc_ensemble]\nmembers = 0\n",  # the config class's rule, named by the field's path
     ["hyperparameters.bc_ensemble.members: method 'bc_ensemble': hyperparameter 'members' = 0 is invalid; "
      "allowed: an integer in 1..64 (of bc_ensemble {'members': 0})"]),
    ("[experiment.grid.bc_ensemble]\nmembers = [2, 65]\n",
     ["experiment 'agents'.grid.bc_ensemble.members: method 'bc_ensemble': hyperparameter 'members' = 65"]),
    ("[[experiment.grid.bc_ensemble]]\n", ["experiment 'agents'.grid.bc_ensemble: must be a table"]),
    ("[experiment.grid.bc_ensemble]\nmembers = [2, 2]\n",
     ["experiment 'agents'.grid.bc_ensemble.members: repeated values in [2, 2]"]),
])
def test_a_plugin_methods_tables_are_checked_with_no_edit(tmp_path: Path, table: str, fragments: list) -> None:
    assert len(load_study(write_study(tmp_path, PLUGIN_STUDY, "good.toml")).cells) == 3
    # after the agents' block: an [experiment.*] table is that experiment's, a [hyperparameters.*] the study's
    assert_study_refused(write_study(tmp_path, PLUGIN_STUDY.replace("seeds = [0]\n", "seeds = [0]\n" + table, 1)),
                         fragments)


@pytest.mark.parametrize(("old", "new", "message"), [
    # an experiment is named by its name once it has a valid one, by its place before
    ('seeds = [0]', 'seeds = [0]\nseed = 1', "experiment 'agents'.seed: unknown field; allowed: name, kind, tasks"),
    ('name = "agents"', 'name = 3', "experiment[0].name: got 3; allowed: the experiment's name"),
    ('num_demos = [3]', 'num_demos = [0]', "experiment 'agents'.num_demos: got 0; allowed: non-empty list of "
                                           "ints >= 1"),
    ('[protocol]', '[protocol]\neval_episodes = true', "protocol.eval_episodes: got True; allowed: int >= 1"),
    ('data_seed = 0', 'data_seed = "per_sed"', "data_seed: got 'per_sed'; allowed: int >= 0"),
    ('eval_seed = 3', 'eval_seed = 3\nreference = "cil"', "reference: unknown value 'cil'; allowed: bc, noise_bc, "
                                                          "ccil, bc_ensemble"),
    ('[protocol]', '[data]\nsource = "npy"\n[protocol]', "data.source: unknown value 'npy'; allowed: expert, "),
    ('tasks = ["GraspCube"]', 'tasks = []', "experiment 'agents'.tasks: empty list; give at least one value"),
    ('tasks = ["GraspCube"]', '', "experiment 'agents'.tasks: missing; non-empty list of task names"),
])
def test_a_schema_error_is_one_line_naming_the_file_the_field_and_the_allowed(tmp_path: Path, old: str, new: str,
                                                                            message: str) -> None:
    path = write_study(tmp_path, MICRO.replace(old, new, 1))
    with pytest.raises(InputError) as info:
        load_study(path)
    assert str(info.value).startswith(f"{path}: {message}") and "\n" not in str(info.value)


def test_list_shows_a_plugin_methods_hyperparameters_as_the_built_in_ones(capsys: pytest.CaptureFixture) -> None:
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    line = next(x for x in out.splitlines() if x.startswith("  bc_ensemble "))
    assert "BC ensemble: BC's policy hyperparameters" in line and "(plugin: ccil-bench-ensemble)" in line
    after = out.split(line + "\n", 1)[1].splitlines()
    assert after[0].split()[0] == "hidden_sizes"
    helps = PLUGIN.EnsembleConfig.help()
    listed = after[:len(helps)]
    assert [x.split()[0] for x in listed] == list(helps)
    assert all(x.strip() == f"{name:24s} {text}" for x, (name, text) in zip(listed, helps.items(), strict=True))
    assert "EnsembleConfig(" not in out


def test_a_config_class_without_a_docstring_is_summed_up_by_its_nearest_own_one() -> None:
    @dataclass
    class Bare(PLUGIN.EnsembleConfig):  # a dataclass gives it `Bare(hidden_sizes: ...)` as its __doc__
        pass

    assert Bare.__doc__.startswith("Bare(")
    assert Bare.summary() == PLUGIN.EnsembleConfig.summary() == (
        "BC ensemble: BC's policy hyperparameters (per member) and the number of members.")
