"""A policy from elsewhere named in a study file (`policies = ["module:factory"]` in an experiment, its module
allowed on the command line; or an installed policy's name): evaluated on the protocol beside the trained
agents in spawned workers, recorded with what identifies it; a bad factory, or one of a module the command
line did not allow, is refused before any work starts (nothing imported), naming the study file and the field."""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

import pytest

from benchmark import names
from benchmark.record.tracking import StudyRecord
from benchmark.running.invocation import run_study
from benchmark.study.design import load_study
from benchmark.study.protocol import evaluate
from tasks.errors import InputError
from tasks.registry import get_task
from tests import torch_policies
from tests.runner.conftest import TASK, results_with_dataset, store_uri, write_study

FACTORY = "tests.torch_policies:hold_still"
ALLOW = ("tests.torch_policies",)  # what `run --allow-policy-module tests.torch_policies` gives load_study
STUDY = """
name = "external"
eval_seed = 2

[protocol]
video_trials = 0

[hyperparameters.bc]
train_steps = 30
hidden_sizes = [16]

[[experiment]]
name = "beside_bc"
tasks = ["GraspCube"]
methods = ["bc"]
num_demos = [3]
seeds = [0]
policies = ["{factory}"]
"""


def test_a_study_evaluates_a_policy_from_elsewhere_beside_its_agents(tmp_path: Path, small_dataset: Path) -> None:
    study = load_study(write_study(tmp_path, STUDY.format(factory=FACTORY)), allow_policy_modules=ALLOW)
    by_kind = {c.kind: c for c in study.cells}
    assert sorted(by_kind) == [names.CELL_KIND_AGENT, names.CELL_KIND_POLICY]
    assert study.datasets() == [(TASK, 0)]  # the policy needs no demos
    results = results_with_dataset(tmp_path / "results", small_dataset)
    summary = run_study(study, results_dir=results, workers=2)
    assert summary.ok

    runs = StudyRecord(store_uri(results), "external", create=False).finished_cells()
    assert sorted(runs) == sorted(c.cell_id for c in study.cells)
    run = runs[by_kind[names.CELL_KIND_POLICY].cell_id]
    params, tags, metrics = run.data.params, run.data.tags, run.data.metrics
    assert (params[names.P_CELL_KIND], params[names.P_METHOD], params[names.P_EVAL_SEED]) == \
        (names.CELL_KIND_POLICY, FACTORY, "2")
    identity = json.loads(tags[names.T_POLICY])
    module = Path(torch_policies.__file__)
    assert (identity["name"], identity["factory"]) == (FACTORY, "hold_still")
    assert identity["module_sha256"] == hashlib.sha256(module.read_bytes()).hexdigest()
    assert identity["policy_version"] == torch_policies.hold_still(get_task(TASK)).version  # the policy's own
    # the very trials the protocol gives the same policy made here
    direct = evaluate(torch_policies.hold_still(get_task(TASK)), TASK, 2)
    assert metrics[names.M_N_TRIALS] == 48 and metrics[names.M_N_SUCCESS] == direct.n_success
    assert names.M_TRAIN_SECONDS not in metrics  # nothing was trained
    agent = runs[by_kind[names.CELL_KIND_AGENT].cell_id]
    assert agent.data.metrics[names.M_N_TRIALS] == 48 and names.T_POLICY not in agent.data.tags
    parents = StudyRecord(store_uri(results), "external", create=False).invocations()
    assert [p.data.tags[names.T_POLICY_MODULES] for p in parents] == ["tests.torch_policies"]  # recorded

    # the report shows the policy cell as a row of its own in the per-agent table, beside the trained agents
    from pypdf import PdfReader

    import benchmark

    pdf = PdfReader(benchmark.build_report("external", results_dir=results))
    text = " ".join(" ".join(page.extract_text() for page in pdf.pages).split())
    assert f"{direct.n_success}/48" in text and "not trained: no BC pair" in text, text
    assert "tests.torch_policies:hold_still" in text.split("Results: GraspCube (per agent)")[0].split("agent demos seed")[-1]
    assert "1 evaluated agents, 1 policies from elsewhere (evaluated, not trained), 0 dynamics-only cells" in text

    # exported as plain files and imported into another store, the policy cell's id checks out
    from benchmark.cli import main

    exported, target = tmp_path / "export", tmp_path / "other"
    assert main(["export", "external", "--out", str(exported), "--results-dir", str(results)]) == 0
    assert main(["import", str(exported), "--results-dir", str(target)]) == 0
    imported = StudyRecord(store_uri(target), "external", create=False).finished_cells()
    assert sorted(imported) == sorted(runs)
    assert imported[run.data.tags[names.T_CELL_ID]].data.tags[names.T_POLICY] == tags[names.T_POLICY]

    # run again: both cells are finished, nothing is redone
    assert run_study(load_study(write_study(tmp_path, STUDY.format(factory=FACTORY)), allow_policy_modules=ALLOW),
                     results_dir=results, workers=1).finished_now == []


@pytest.mark.parametrize(("factory", "message"), [
    ("no_such_module_xyz:make", "module no_such_module_xyz does not import (ModuleNotFoundError"),
    ("tests.torch_policies:missing", "module tests.torch_policies has no function 'missing'"),
    ("not a factory", "neither an installed policy nor a module:factory"),
    ("tests.torch_policies:hold_still\\n", "neither an installed policy nor a module:factory"),
    ("tests.torch_policies:hold_still\\u0000", "neither an installed policy nor a module:factory"),
    ("tests/torch_policies:hold_still", "neither an installed policy nor a module:factory"),
    ("tests..torch_policies:hold_still", "neither an installed policy nor a module:factory"),
    ("tests.torch_policies:" + "x" * 300, "neither an installed policy nor a module:factory"),
])
def test_a_bad_factory_in_a_study_file_is_refused_naming_the_file_and_field(tmp_path: Path, factory: str,
                                                                           message: str) -> None:
    path = write_study(tmp_path, STUDY.format(factory=factory))
    with pytest.raises(InputError) as info:
        load_study(path, allow_policy_modules=("no_such_module_xyz", "tests"))
    text = str(info.value)
    assert text.startswith(f"{path}: experiment 'beside_bc'.policies: ") and message in text
    assert "\n" not in text


def test_policies_alone_train_nothing_and_refuse_training_fields(tmp_path: Path) -> None:
    alone = STUDY.replace('methods = ["bc"]\nnum_demos = [3]\nseeds = [0]\n', "")
    study = load_study(write_study(tmp_path, alone.format(factory=FACTORY)), allow_policy_modules=ALLOW)
    assert [c.kind for c in study.cells] == [names.CELL_KIND_POLICY] and study.datasets() == []
    with pytest.raises(InputError, match=r"experiment 'beside_bc'.seeds: an experiment of policies alone"):
        load_study(write_study(tmp_path, alone.replace("policies", "seeds = [0]\npolicies").format(factory=FACTORY)),
                   allow_policy_modules=ALLOW)
    with pytest.raises(InputError, match=r"\.policies: a dynamics experiment evaluates no policies"):
        load_study(write_study(tmp_path, STUDY.replace('methods = ["bc"]', 'kind = "dynamics"\nmethods = ["ccil"]')
                               .format(factory=FACTORY)), allow_policy_modules=ALLOW)


MARKER = """
import os
from pathlib import Path

Path(os.environ["CCIL_BENCH_TEST_MARKER"]).write_text("imported")  # import-time code: must not run unless allowed


def make(task):
    from tests.torch_policies import hold_still

    return hold_still(task)
"""


@pytest.fixture()
def marker_module(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A module on the path whose import writes a file: proof of whether anything imported it."""
    (tmp_path / "mods").mkdir()
    (tmp_path / "mods" / "ccil_marker_pkg.py").write_text(MARKER)
    monkeypatch.syspath_prepend(str(tmp_path / "mods"))
    marker = tmp_path / "imported.txt"
    monkeypatch.setenv("CCIL_BENCH_TEST_MARKER", str(marker))
    return marker


@pytest.mark.parametrize("spec", ["ccil_marker_pkg:make", "os:system", "this:x", "ccil_marker_pkg:missing"])
def test_a_study_file_imports_nothing_the_command_line_did_not_allow(tmp_path: Path, marker_module: Path,
                                                                     spec: str) -> None:
    path = write_study(tmp_path, STUDY.format(factory=spec))
    for allowed in ((), ("ccil_marker", "tests"), ("ccil_marker_pkg.sub",)):  # a prefix of a name is no module
        with pytest.raises(InputError) as info:
            load_study(path, allow_policy_modules=allowed)
        text = str(info.value)
        assert text.startswith(f"{path}: experiment 'beside_bc'.policies: policy {spec}: module ") and "\n" not in text
        assert "is not allowed" in text and f"--allow-policy-module {spec.split(':')[0]}" in text
    assert not marker_module.exists()  # refused by its name alone: its import-time code never ran
    from benchmark.cli import main

    assert main(["run", str(path), "--dry-run", "--results-dir", str(tmp_path / "r")]) == 2
    assert not marker_module.exists()


def test_an_allowed_module_is_imported_and_named_in_the_run(tmp_path: Path, marker_module: Path) -> None:
    path = write_study(tmp_path, STUDY.format(factory="ccil_marker_pkg:make"))
    study = load_study(path, allow_policy_modules=("ccil_marker_pkg",))
    assert marker_module.read_text() == "imported" and study.policy_modules == ("ccil_marker_pkg",)
    with pytest.raises(InputError, match="has no function 'missing'"):
        load_study(write_study(tmp_path, STUDY.format(factory="ccil_marker_pkg:missing")),
                   allow_policy_modules=("ccil_marker_pkg",))
    for bad in ("ccil_marker_pkg\n", "a/b", "..", "x" * 300, "a\x00b"):
        with pytest.raises(InputError, match=r"--allow-policy-module .*: not a module name"):
            load_study(path, allow_policy_modules=(bad,))


def test_an_installed_policy_needs_no_permission_and_a_record_imports_nothing(tmp_path: Path,
                                                                              marker_module: Path) -> None:
    from benchmark.study import policy_factory
    from benchmark.study.design import recorded_study

    study = load_study(write_study(tmp_path, STUDY.format(factory="expert")))  # the shipped entry point
    policy = next(c for c in study.cells if c.kind == names.CELL_KIND_POLICY)
    assert policy.method == "expert" and "expert" in policy_factory.POLICIES.shipped()
    made, identity = policy_factory.load("expert", get_task(TASK))
    assert identity["factory"] == "expert" and identity["module"] == "benchmark.study.policy_factory"
    assert type(made) is type(get_task(TASK).make_expert())
    # a record's study file (an export's study.toml, the report's copy) is read, not run: nothing imported
    text = STUDY.format(factory="ccil_marker_pkg:make")
    recorded = recorded_study(text, "study.toml", {})
    assert [c.method for c in recorded.cells if c.kind == names.CELL_KIND_POLICY] == ["ccil_marker_pkg:make"]
    assert not marker_module.exists()
    with pytest.raises(InputError, match=re.escape("study.toml: experiment 'beside_bc'.policies: policy 'a:b\\n'")):
        recorded_study(STUDY.format(factory="a:b\\n"), "study.toml", {})
