"""Cells trained together by the runner (benchmark.study.groups): the same record as each cell alone."""

from __future__ import annotations

import hashlib
from pathlib import Path
from types import SimpleNamespace
from urllib.parse import urlparse

import pytest

from benchmark import names
from benchmark.cli import main
from benchmark.planning.jobs import job_graph
from benchmark.planning.plan import plan_study
from benchmark.record.timing import PER_AGENT, phase_seconds
from benchmark.record.tracking import StudyRecord
from benchmark.study.design import load_study
from benchmark.study.estimate import _calibration
from benchmark.study.groups import GROUP_VARIABLE, GROUPED_TRAIN_FACTOR, train_groups
from tests.runner.conftest import results_with_dataset, store_uri, write_study

GROUPS = """
name = "groups"
description = "cells trained together"
data_seed = 0
eval_seed = 3

[protocol]
video_trials = 0

[hyperparameters.bc]
train_steps = 30
hidden_sizes = [16]
[hyperparameters.noise_bc]
train_steps = 30
hidden_sizes = [16]
[hyperparameters.ccil]
train_steps = 20
hidden_sizes = [16]
dynamics_steps = 20
dynamics_hidden_sizes = [16]

[[experiment]]
name = "agents"
tasks = ["GraspCube"]
methods = ["bc", "noise_bc"]
num_demos = [2, 3]
seeds = [0]

[[experiment]]
name = "other_schedule"
tasks = ["GraspCube"]
methods = ["ccil"]
num_demos = [2, 3]
seeds = [0]
"""


def _policies(results: Path) -> dict[str, tuple[str, float]]:
    """cell id -> (sha256 of its logged policy file, its train_group_size)."""
    out = {}
    for run in StudyRecord(store_uri(results), "groups", create=False).cell_runs():
        if run.data.tags.get(names.T_STATUS) != names.STATUS_FINISHED:
            continue
        policy = next(Path(urlparse(run.info.artifact_uri).path).rglob(names.A_POLICY))
        out[run.data.tags[names.T_CELL_ID]] = (hashlib.sha256(policy.read_bytes()).hexdigest(),
                                               run.data.metrics[names.M_TRAIN_GROUP_SIZE])
    return out


@pytest.mark.slow  # two runs of five cells with their evaluations: minutes
def test_grouped_cells_record_the_policies_they_get_alone(tmp_path, small_dataset, monkeypatch):
    study_file = write_study(tmp_path, GROUPS, "groups.toml")
    study = load_study(study_file)
    grouped_dir = results_with_dataset(tmp_path / "grouped", small_dataset)
    plan = plan_study(study, grouped_dir, {}, workers=1)
    nodes = {node.key: node for node in job_graph(plan)}
    assert sorted(len(g) for g in train_groups(plan.todo, 1)) == [2, 4]  # ccil's schedule differs
    assert "trained together: 6 cells in 2 group(s)" in plan.describe(1)
    # the two dynamics models (one per data size) are one job, and the CCIL cells wait for it
    stages = [key for key in nodes if key[0] == "stages"]
    assert len(stages) == 1 and len(nodes[stages[0]].payload) == 2
    assert [n.deps for n in nodes.values() if n.key[0] == "group" and n.payload[0].method == "ccil"] == [
        (("stages", nodes[stages[0]].payload[0].stage_id),)]
    assert main(["run", str(study_file), "--workers", "1", "--results-dir", str(grouped_dir)]) == 0

    monkeypatch.setenv(GROUP_VARIABLE, "1")
    alone_dir = results_with_dataset(tmp_path / "alone", small_dataset)
    assert all(node.key[0] in ("stage", "cell") for node in job_graph(plan_study(study, alone_dir, {}, workers=1)))
    assert main(["run", str(study_file), "--workers", "1", "--results-dir", str(alone_dir)]) == 0

    grouped, alone = _policies(grouped_dir), _policies(alone_dir)
    assert sorted(grouped) == sorted(alone) == sorted(c.cell_id for c in study.cells)
    assert {cell: sha for cell, (sha, _) in grouped.items()} == {cell: sha for cell, (sha, _) in alone.items()}
    assert sorted(size for _, size in grouped.values()) == [2, 2, 4, 4, 4, 4]
    assert {size for _, size in alone.values()} == {1}
    products = {p.name: p.read_bytes() for p in (grouped_dir / "cache").rglob("*.pt")}
    assert len(products) == 2 and products == {p.name: p.read_bytes() for p in (alone_dir / "cache").rglob("*.pt")}
    # resuming finds every cell finished: nothing is trained again
    assert main(["run", str(study_file), "--workers", "1", "--results-dir", str(grouped_dir)]) == 0
    assert _policies(grouped_dir) == grouped


def _run(train_seconds: float, group: int | None, seed: int) -> SimpleNamespace:
    metrics = {names.M_TRAIN_SECONDS: train_seconds, names.M_EVAL_SECONDS: 10.0}
    if group is not None:
        metrics[names.M_TRAIN_GROUP_SIZE] = float(group)
    params = {names.P_TASK: "GraspCube", names.P_METHOD: "bc", names.P_CELL_KIND: names.CELL_KIND_AGENT,
              "train_steps": "1000", names.P_SEED: str(seed)}
    return SimpleNamespace(data=SimpleNamespace(params=params, metrics=metrics))


def test_the_phase_table_and_the_cost_model_count_a_grouped_cell_by_its_share():
    # a cell of a group of 4 waited 40 s for the group's training: 10 s of it are its own
    runs = {"a": _run(40.0, 4, 0), "b": _run(12.0, None, 1)}
    phases = phase_seconds(runs)
    assert phases[("GraspCube", "bc", names.M_TRAIN_SECONDS)] == [40.0, 12.0]  # what each cell waited
    assert phases[("GraspCube", "bc", PER_AGENT)] == [10.0, 12.0]  # what each cost
    assert ("GraspCube", "bc", PER_AGENT) not in phase_seconds({"b": runs["b"]})  # no group: no such line
    rates, _ = _calibration(list(runs.values()))
    assert rates[("GraspCube", "bc")] == pytest.approx((10.0 / GROUPED_TRAIN_FACTOR / 1000 + 12.0 / 1000) / 2)


def test_groups_keep_every_worker_busy_and_respect_the_cap(tmp_path):
    study = load_study(write_study(tmp_path, GROUPS.replace("seeds = [0]", "seeds = [0, 1]", 1), "groups.toml"))
    cells = sorted(study.cells, key=lambda c: c.seed)
    agents = [c for c in cells if c.method != "ccil"]
    assert sorted(map(len, train_groups(cells, 1, max_size=8))) == [2, 4, 4]  # by seed, then schedule
    assert sorted(map(len, train_groups(cells, 1, max_size=3))) == [1, 1, 2, 3, 3]
    assert sorted(map(len, train_groups(cells, 5, max_size=8))) == [2, 2, 2, 2, 2]  # ceil(10 cells / 5 workers)
    for group in train_groups(agents, 1):
        assert len({(c.seed, c.task) for c in group}) == 1
