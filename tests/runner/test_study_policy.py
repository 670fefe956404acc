"""A policy from elsewhere named in a study file (`policies = ["module:factory"]` in an experiment): evaluated
on the protocol beside the trained agents in spawned workers, recorded with what identifies it; a bad
factory is refused before any work starts, naming the study file and the field."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

from benchmark import names
from benchmark.record.tracking import StudyRecord
from benchmark.runner import run_study
from benchmark.study.design import load_study
from benchmark.study.protocol import evaluate
from tasks.errors import InputError
from tasks.registry import get_task
from tests import torch_policies
from tests.runner.conftest import TASK, results_with_dataset, store_uri, write_study

FACTORY = "tests.torch_policies:hold_still"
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
    study = load_study(write_study(tmp_path, STUDY.format(factory=FACTORY)))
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
    assert run_study(load_study(write_study(tmp_path, STUDY.format(factory=FACTORY))), results_dir=results,
                     workers=1).finished_now == []


@pytest.mark.parametrize(("factory", "message"), [
    ("no_such_module_xyz:make", "module no_such_module_xyz does not import (ModuleNotFoundError"),
    ("tests.torch_policies:missing", "module tests.torch_policies has no function 'missing'"),
    ("not a factory", "not a factory; expected module:function"),
])
def test_a_bad_factory_in_a_study_file_is_refused_naming_the_file_and_field(tmp_path: Path, factory: str,
                                                                           message: str) -> None:
    path = write_study(tmp_path, STUDY.format(factory=factory))
    with pytest.raises(InputError) as info:
        load_study(path)
    text = str(info.value)
    assert text.startswith(f"{path}: experiment 'beside_bc'.policies: ") and message in text
    assert "\n" not in text


def test_policies_alone_train_nothing_and_refuse_training_fields(tmp_path: Path) -> None:
    alone = STUDY.replace('methods = ["bc"]\nnum_demos = [3]\nseeds = [0]\n', "")
    study = load_study(write_study(tmp_path, alone.format(factory=FACTORY)))
    assert [c.kind for c in study.cells] == [names.CELL_KIND_POLICY] and study.datasets() == []
    with pytest.raises(InputError, match=r"experiment 'beside_bc'.seeds: an experiment of policies alone"):
        load_study(write_study(tmp_path, alone.replace("policies", "seeds = [0]\npolicies").format(factory=FACTORY)))
    with pytest.raises(InputError, match=r"\.policies: a dynamics experiment evaluates no policies"):
        load_study(write_study(tmp_path, STUDY.replace('methods = ["bc"]', 'kind = "dynamics"\nmethods = ["ccil"]')
                               .format(factory=FACTORY)))
