"""Study files: expansion into cells, ids, BC pairing, shared dynamics models, validation."""

from __future__ import annotations

import pytest

from baselines import ccil
from benchmark import names
from benchmark.study.design import load_study, shipped_studies
from tasks.errors import InputError
from tests.runner.conftest import INVALID, MICRO, assert_study_refused, write_study

SWEEP = """
name = "sweep"
[hyperparameters.ccil]
train_steps = 100
lipschitz = 5.0
[[experiment]]
name = "data"
tasks = ["GraspCube"]
methods = ["bc", "ccil"]
num_demos = [10, 20]
seeds = [0, 1]
[[experiment]]
name = "quantiles"
tasks = ["GraspCube"]
methods = ["ccil"]
num_demos = [20]
seeds = [0, 1]
[experiment.grid.ccil]
quantile = [0.2, 0.8, 1.0]
"""


def test_expansion_pairs_every_non_bc_cell_with_its_bc_cell(tmp_path):
    study = load_study(write_study(tmp_path, SWEEP))
    agents = [c for c in study.cells if c.kind == names.CELL_KIND_AGENT]
    # data: 2 methods x 2 sizes x 2 seeds = 8; quantiles: 3 x 2 seeds = 6, of which q = 0.8 (the default)
    # at 20 demos is already a data cell: shared, not duplicated.
    assert len(agents) == 8 + 6 - 2
    by_id = {c.cell_id: c for c in study.cells}
    for cell in agents:
        if cell.method == "bc":
            assert cell.paired_bc_cell_id == ""
            continue
        bc = by_id[cell.paired_bc_cell_id]
        assert bc.method == "bc"
        assert (bc.task, bc.num_demos, bc.seed, bc.data_seed, bc.eval_seed) == (
            cell.task, cell.num_demos, cell.seed, cell.data_seed, cell.eval_seed)
    shared = [c for c in agents if c.experiments == ("data", "quantiles")]
    assert len(shared) == 2 and all(c.config["quantile"] == 0.8 and c.num_demos == 20 for c in shared)


def test_quantile_sweep_shares_one_dynamics_model_per_data_and_seed(tmp_path):
    study = load_study(write_study(tmp_path, SWEEP))
    ccil = [c for c in study.cells if c.method == "ccil"]
    models = {(c.num_demos, c.seed): set() for c in ccil}
    for c in ccil:
        models[(c.num_demos, c.seed)].add(c.stage_ids["dynamics"])
    assert all(len(ids) == 1 for ids in models.values())  # every quantile shares the model
    assert len({next(iter(ids)) for ids in models.values()}) == len(models)  # data or seed: a new model


def test_cell_ids_depend_on_the_resolved_config_not_the_spelling(tmp_path):
    base = load_study(write_study(tmp_path, SWEEP, "a.toml"))
    # Spelling out a default value changes nothing; changing a value changes the affected cells only.
    explicit = load_study(write_study(tmp_path, SWEEP.replace("train_steps = 100", "train_steps = 100\nquantile = 0.8"),
                                      "b.toml"))
    assert [c.cell_id for c in base.cells] == [c.cell_id for c in explicit.cells]
    changed = load_study(write_study(tmp_path, SWEEP.replace("lipschitz = 5.0", "lipschitz = 6.0"), "c.toml"))
    base_ids = {c.cell_id for c in base.cells}
    for cell in changed.cells:
        assert (cell.cell_id in base_ids) == (cell.method == "bc")


def test_dynamics_cells_ignore_what_the_model_does_not_depend_on(tmp_path):
    text = MICRO.replace("quantile = 0.5", "quantile = 0.9")
    a = load_study(write_study(tmp_path, MICRO, "a.toml"))
    b = load_study(write_study(tmp_path, text, "b.toml"))
    dyn_a = [c for c in a.cells if c.kind == ccil.DYNAMICS]
    dyn_b = [c for c in b.cells if c.kind == ccil.DYNAMICS]
    assert len(dyn_a) == 1 and dyn_a[0].cell_id == dyn_b[0].cell_id
    agent = next(c for c in a.cells if c.method == "ccil" and c.kind == names.CELL_KIND_AGENT)
    assert dyn_a[0].stage_ids == {"dynamics": agent.stage_ids["dynamics"]}  # the dynamics cell reuses the CCIL cell's model


def test_shipped_studies_load_and_quick_is_a_data_ablation():
    assert {"smoke", "quick", "paper"} <= set(shipped_studies())
    quick = load_study("quick")
    agents = [c for c in quick.cells if c.kind == names.CELL_KIND_AGENT]
    assert {c.method for c in agents} == {"bc", "noise_bc", "ccil"}
    assert len({c.task for c in agents}) == 1
    assert len({c.num_demos for c in agents}) == 3 and len({c.seed for c in agents}) >= 2
    assert all(c.paired_bc_cell_id for c in agents if c.method != "bc")
    # the paper study's rules where they fit: NoiseBC at the task's own sensor noise
    assert {c.config["noise_from"] for c in agents if c.method == "noise_bc"} == {"task"}
    paper = load_study("paper")
    sizes = {t: sorted({c.num_demos for c in paper.cells if c.task == t and "data_ablation" in ",".join(c.experiments)})
             for t in ("GraspCube", "GearInsertion", "GraspCoin")}
    assert sizes == {"GraspCube": [100, 200, 300, 400, 500], "GearInsertion": [20, 40, 60, 80, 100],
                     "GraspCoin": [40, 80, 120, 160, 200]}


@pytest.mark.parametrize("case", sorted(INVALID))
def test_invalid_study_names_file_field_and_allowed_values(tmp_path, case):
    text, fragments = INVALID[case]
    path = write_study(tmp_path, text, f"{case}.toml")
    assert_study_refused(path, fragments)


def test_a_run_of_some_experiments_plans_their_cells_seed_by_seed(tmp_path):
    from benchmark.planning.plan import plan_study

    study = load_study(write_study(tmp_path, SWEEP))
    part = study.select(["quantiles"])
    assert part.cells == study.cells  # the record and its run names stay the whole study's
    plan = plan_study(part, tmp_path / "results", finished={})
    assert {c.cell_id for c in plan.todo} == {c.cell_id for c in study.cells if "quantiles" in c.experiments}
    assert [c.seed for c in plan.todo] == sorted(c.seed for c in plan.todo)  # whole seeds first
    assert plan_study(study, tmp_path / "results", finished={}).todo[0].seed == 0
    with pytest.raises(InputError, match="no experiment 'quantile'; allowed: data, quantiles"):
        study.select(["quantile"])
