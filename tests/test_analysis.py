"""Declared claims: the study file's [analysis] and `reference`, `data_seed = "per_seed"`, and the pooled
test the claims are evaluated by (benchmark.study.analysis, benchmark.stats.statistics.compare_pooled_rates)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.stats import ttest_1samp, ttest_rel

from benchmark import names
from benchmark.stats import statistics as st
from benchmark.study import analysis as an
from benchmark.study.design import load_study
from tasks.errors import InputError
from tests.runner.conftest import assert_study_refused, write_study

ABLATION = """
name = "claims"
[hyperparameters.ccil]
train_steps = 100
[[experiment]]
name = "data"
tasks = ["GraspCube", "GraspCoin"]
methods = ["bc", "noise_bc", "ccil"]
num_demos = [10, 20]
seeds = [0, 1, 2]
[[experiment]]
name = "quantiles"
tasks = ["GraspCube"]
methods = ["bc", "ccil"]
num_demos = [20]
seeds = [0, 1]
[experiment.grid.ccil]
quantile = [0.2, 0.8]
"""
CLAIM = """
[[analysis.claim]]
name = "over_sizes"
methods = ["ccil", "noise_bc"]
experiments = ["data"]
pooled_over = "num_demos"
"""


def test_an_analysis_changes_no_cell_id_and_resolves_its_defaults(tmp_path):
    bare = load_study(write_study(tmp_path, ABLATION, "bare.toml"))
    study = load_study(write_study(tmp_path, ABLATION + CLAIM, "claims.toml"))
    assert [c.cell_id for c in study.cells] == [c.cell_id for c in bare.cells]
    assert [c.paired_bc_cell_id for c in study.cells] == [c.paired_bc_cell_id for c in bare.cells]
    assert bare.analysis.claims == () and bare.analysis.identity == ""
    (claim,) = study.analysis.claims
    assert (claim.reference, claim.per_task, claim.overall, claim.test, claim.alpha, claim.family) == (
        "bc", True, True, "pooled_t", 0.05, "primary")
    assert study.analysis.identity
    # the identity follows what is declared, not the file's spelling
    spaced = load_study(write_study(tmp_path, ABLATION + CLAIM.replace(" = ", "  =  ") + "\n# note\n", "s.toml"))
    assert spaced.analysis.identity == study.analysis.identity
    other = load_study(write_study(tmp_path, ABLATION + CLAIM + 'alpha = 0.01\n', "o.toml"))
    assert other.analysis.identity != study.analysis.identity


BAD = {
    "unknown_field": (CLAIM + "pooled = 1\n", ["analysis.claim[0].pooled", "allowed", "pooled_over"]),
    "unknown_experiment": (CLAIM.replace('["data"]', '["dta"]'), ["'over_sizes'.experiments", "dta", "data"]),
    "method_not_in_experiment": (CLAIM.replace('["data"]', '["quantiles"]'),
                                 ["methods", "noise_bc", "quantiles"]),
    "grid_experiment": (CLAIM.replace('["ccil", "noise_bc"]', '["ccil"]').replace('["data"]', '["quantiles"]'),
                        ["several configs", "grid"]),
    "reference_in_methods": (CLAIM.replace('["ccil", "noise_bc"]', '["ccil", "bc"]'), ["methods", "reference"]),
    "bad_factor": (CLAIM.replace('"num_demos"', '"seed"'), ["pooled_over", "seed", "num_demos"]),
    "bad_test": (CLAIM + 'test = "stouffer"\n', ["test", "stouffer", "pooled_t", "sign_flip"]),
    "bad_alpha": (CLAIM + "alpha = 5\n", ["alpha", "5", "(0, 0.5]"]),
    "tests_nothing": (CLAIM + "per_task = false\noverall = false\n", ["tests nothing"]),
    "no_claim": ("\n[analysis]\nalpha = 0.05\n", ["analysis.claim", "missing"]),
    "one_family_two_alphas": (CLAIM + "alpha = 0.01\n" + CLAIM.replace("over_sizes", "second"),
                              ["'second'.alpha", "one family, one alpha"]),
    "unknown_reference": ('reference = "bcc"\n', ["reference", "bcc", "noise_bc"]),
    "bad_data_seed": ('data_seed = "per_draw"\n', ["data_seed", "per_draw"]),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_bad_analysis_names_the_file_and_the_field(tmp_path, case):
    extra, fragments = BAD[case]
    text = (extra + ABLATION) if not extra.lstrip().startswith(("[", "#")) else (ABLATION + extra)
    path = write_study(tmp_path, text, f"{case}.toml")
    assert_study_refused(path, fragments)


def test_one_replicate_is_no_claim(tmp_path):
    text = ABLATION.replace("seeds = [0, 1, 2]", "seeds = [0]") + CLAIM
    with pytest.raises(InputError, match="needs at least 2"):
        load_study(write_study(tmp_path, text))


def test_the_reference_is_a_study_field(tmp_path):
    study = load_study(write_study(tmp_path, 'reference = "noise_bc"\n' + ABLATION))
    by_id = {c.cell_id: c for c in study.cells}
    agents = [c for c in study.cells if c.kind == names.CELL_KIND_AGENT]
    assert all(c.paired_bc_cell_id == "" for c in agents if c.method == "noise_bc")
    paired = [c for c in agents if c.method != "noise_bc" and c.paired_bc_cell_id]
    assert paired and all(by_id[c.paired_bc_cell_id].method == "noise_bc" for c in paired)
    # a claim's reference defaults to the study's
    claims = load_study(write_study(tmp_path, 'reference = "noise_bc"\n' + ABLATION
                                    + CLAIM.replace('"ccil", "noise_bc"', '"ccil", "bc"'), "c.toml"))
    assert claims.analysis.claims[0].reference == "noise_bc"


def test_per_seed_data_puts_each_training_seed_on_its_own_draw(tmp_path):
    fixed = load_study(write_study(tmp_path, ABLATION, "fixed.toml"))
    drawn = load_study(write_study(tmp_path, 'data_seed = "per_seed"\n' + ABLATION, "drawn.toml"))
    assert all(c.data_seed == c.seed for c in drawn.cells)
    assert all(c.data_seed == 0 for c in fixed.cells)
    assert sorted({d for _, d in drawn.datasets()}) == [0, 1, 2]
    by_id = {c.cell_id: c for c in drawn.cells}
    for c in drawn.cells:
        if c.paired_bc_cell_id:
            bc = by_id[c.paired_bc_cell_id]
            assert (bc.seed, bc.data_seed) == (c.seed, c.data_seed)
    # seed 0 is data seed 0 either way: the same cells; the other seeds are new cells
    same = {c.cell_id for c in fixed.cells} & {c.cell_id for c in drawn.cells}
    assert same == {c.cell_id for c in fixed.cells if c.seed == 0}


def test_per_seed_eval_evaluates_each_replicate_on_its_own_draw(tmp_path):
    """eval_seed = "per_seed": training seed r on evaluation seed r; a replicate's cells (and so each pair) share
    it; seed 0 on evaluation seed 0 is the same cell as under eval_seed = 0, the other seeds are new cells."""
    fixed = load_study(write_study(tmp_path, 'data_seed = "per_seed"\n' + ABLATION, "fixed.toml"))
    drawn = load_study(write_study(tmp_path, 'data_seed = "per_seed"\neval_seed = "per_seed"\n' + ABLATION,
                                   "drawn.toml"))
    assert drawn.eval_seed == "per_seed"
    assert all(c.eval_seed == c.seed == c.data_seed for c in drawn.cells)
    assert all(c.eval_seed == 0 for c in fixed.cells)
    by_id = {c.cell_id: c for c in drawn.cells}
    paired = [c for c in drawn.cells if c.paired_bc_cell_id]
    assert len(paired) == len([c for c in fixed.cells if c.paired_bc_cell_id]) > 0
    assert all(by_id[c.paired_bc_cell_id].eval_seed == c.eval_seed for c in paired)
    same = {c.cell_id for c in fixed.cells} & {c.cell_id for c in drawn.cells}
    assert same == {c.cell_id for c in fixed.cells if c.seed == 0}
    # a policy from elsewhere has no training seed to take an evaluation seed from
    policy = ABLATION + '[[experiment]]\nname = "p"\ntasks = ["GraspCube"]\npolicies = ["expert"]\n'
    assert_study_refused(write_study(tmp_path, 'eval_seed = "per_seed"\n' + policy, "policy.toml"),
                         ("experiment 'p'.policies", "per_seed"))
    assert_study_refused(write_study(tmp_path, 'eval_seed = "each"\n' + ABLATION, "bad.toml"), ("eval_seed", "'each'"))


# --- the pooled test ------------------------------------------------------------------------------------

def test_pooled_test_is_the_paired_t_over_replicate_means():
    rng = np.random.default_rng(3)
    a, b = rng.random((6, 5)), rng.random((6, 5))
    m = st.compare_pooled_rates(a, b, 48)
    want = ttest_rel(a.mean(axis=1), b.mean(axis=1))
    assert m.p_value == pytest.approx(want.pvalue, rel=1e-12)
    assert m.mean_difference == pytest.approx((a - b).mean())
    low, high = want.confidence_interval()
    assert (m.ci_low, m.ci_high) == (pytest.approx(low), pytest.approx(high))
    assert m.p_sign_flip == st.sign_flip_test((a - b).mean(axis=1))
    # batch-friendly: a stack of designs gives each its own p
    batch = st.pooled_t_test(np.stack([a, b]), np.stack([b, a]), 48)
    assert batch.shape == (2,) and batch[0] == pytest.approx(m.p_value) and batch[1] == pytest.approx(m.p_value)
    r = st.compare_pooled_means(100 * a, 100 * b)
    assert r.p_value == pytest.approx(want.pvalue, rel=1e-12) and r.mean_difference == pytest.approx(
        100 * m.mean_difference)


def test_pooled_test_keeps_the_replicate_pairing():
    """A seed's agents share its data and trial noise: strong replicate effects common to a and b cancel in
    the paired differences. Shuffling which reference replicate goes with which must change the answer, and
    a test of all replicates x sizes differences as independent gives a different (too small) p."""
    rng = np.random.default_rng(0)
    replicate = rng.normal(0, 0.2, (5, 1))  # each replicate's own level, at every size, for both methods
    b = 0.5 + replicate + rng.normal(0, 0.02, (5, 4))
    a = b + 0.03 + rng.normal(0, 0.02, (5, 4))
    paired = st.compare_pooled_rates(a, b, 48).p_value
    assert paired < 0.01
    unpaired = st.compare_pooled_rates(a, b[[1, 2, 3, 4, 0]], 48).p_value
    assert unpaired > 0.2
    assert ttest_1samp((a - b).ravel(), 0).pvalue != pytest.approx(paired, rel=0.05)


def test_pooled_p_is_not_an_average_of_per_size_p_values():
    rng = np.random.default_rng(5)
    a = 0.55 + rng.normal(0, 0.05, (5, 5))
    b = 0.50 + rng.normal(0, 0.05, (5, 5))
    pooled = st.compare_pooled_rates(a, b, 48).p_value
    per_size = [ttest_rel(a[:, s], b[:, s]).pvalue for s in range(5)]
    assert pooled == pytest.approx(ttest_rel(a.mean(axis=1), b.mean(axis=1)).pvalue, rel=1e-12)
    assert pooled < 0.5 * min(np.mean(per_size), np.median(per_size))


# --- claims on scores ------------------------------------------------------------------------------------

def _scores(effects: dict[tuple[str, str], float], seeds=(0, 1, 2, 3, 4), sizes=(10, 20, 30), seed=1,
            data_seed=None, experiment="data", eval_seed=0) -> list[an.CellScore]:
    """Rates of bc and other methods per (task, size, seed): a seed effect persistent over sizes, a method
    effect per (task, method). `eval_seed` None: seed r on evaluation seed r."""
    rng = np.random.default_rng(seed)
    out = []
    tasks = sorted({t for t, _ in effects})
    for task in tasks:
        for s in seeds:
            level = rng.normal(0, 0.1)
            for n in sizes:
                base = 0.5 + level + rng.normal(0, 0.03)
                d = s if data_seed is None else data_seed
                v = s if eval_seed is None else eval_seed
                out.append(an.CellScore(f"{task}bc{n}{s}", task, "bc", n, s, d, v, (experiment,), base, 48))
                for (t, m), e in effects.items():
                    if t == task:
                        out.append(an.CellScore(f"{task}{m}{n}{s}", task, m, n, s, d, v, (experiment,),
                                                base + e + rng.normal(0, 0.03), 48))
    return out


def test_claims_are_tested_per_task_and_overall_with_holm_over_the_whole_family():
    scores = _scores({("A", "ccil"): 0.06, ("B", "ccil"): 0.08, ("A", "noise_bc"): -0.1, ("B", "noise_bc"): 0.0})
    analysis = an.Analysis((an.Claim("c", ("ccil", "noise_bc"), "bc", ("data",), overall=True),
                            an.Claim("other", ("ccil",), "bc", ("data",), per_task=False, overall=True,
                                     family="second"),
                            an.Claim("third", ("noise_bc",), "bc", ("data",), overall=False)))
    tests = an.evaluate(analysis, scores)
    assert [(t.claim, t.method, t.task) for t in tests] == [
        ("c", "ccil", "A"), ("c", "ccil", "B"), ("c", "ccil", an.ALL_TASKS),
        ("c", "noise_bc", "A"), ("c", "noise_bc", "B"), ("c", "noise_bc", an.ALL_TASKS),
        ("other", "ccil", an.ALL_TASKS), ("third", "noise_bc", "A"), ("third", "noise_bc", "B")]
    # the family is every test of every claim in it (6 + 2), not one claim's, nor the whole analysis
    primary = [t for t in tests if t.family == "primary"]
    assert len(primary) == 8 and all(t.family_size == 8 for t in primary) and tests[6].family_size == 1
    assert [t.p_adjusted for t in primary] == pytest.approx(st.holm([t.p for t in primary]))
    smallest = min(primary, key=lambda t: t.p)
    assert smallest.p_adjusted == pytest.approx(min(1.0, 8 * smallest.p))
    assert tests[6].p_adjusted == tests[6].p  # a family of one
    # the overall test: per seed, the mean over both tasks' sizes, then the t over seeds
    by = {(s.task, s.method, s.num_demos, s.seed): s.score for s in scores}
    means = {m: [np.mean([by[(t, m, n, s)] for t in "AB" for n in (10, 20, 30)]) for s in range(5)]
             for m in ("ccil", "bc")}
    assert tests[2].p == pytest.approx(ttest_rel(means["ccil"], means["bc"]).pvalue, rel=1e-12)
    assert tests[2].levels == tuple((t, n) for t in "AB" for n in (10, 20, 30))
    assert tests[0].covers.startswith("training seeds and data draws")
    assert tests[0].detectable is not None and tests[0].detectable > 0


def test_a_claim_pairs_each_replicate_on_its_own_evaluation_seed():
    """With eval_seed = "per_seed" every replicate has its own evaluation seed: the test is the same paired t over
    the replicates as with one shared seed (the pairing is by replicate, not by evaluation seed), and a replicate
    whose two methods were evaluated on different seeds is no pair and is left out."""
    effects = {("A", "ccil"): 0.05}
    claim = an.Analysis((an.Claim("c", ("ccil",), "bc", ("data",)),))
    shared = an.evaluate(claim, _scores(effects))
    own = _scores(effects, eval_seed=None)
    (test,) = an.evaluate(claim, own)
    assert test.replicates == tuple((s, s) for s in range(5)) and test.eval_seeds == (0, 1, 2, 3, 4)
    assert test.p == pytest.approx(shared[0].p, rel=1e-12)
    assert test.comparison.mean_difference == pytest.approx(shared[0].comparison.mean_difference, rel=1e-12)
    assert test.covers == "training seeds, data draws and evaluation draws (data seeds 0, 1, 2, 3, 4; evaluation seeds 0, 1, 2, 3, 4)"
    # replicate 4's BC cells on another evaluation seed than its CCIL cells: not a pair
    moved = [dataclasses.replace(s, eval_seed=9) if (s.seed, s.method) == (4, "bc") else s for s in own]
    (fewer,) = an.evaluate(claim, moved)
    assert fewer.replicates == tuple((s, s) for s in range(4))
    by = {(s.method, s.num_demos, s.seed): s.score for s in own}
    diffs = [np.mean([by[("ccil", n, r)] - by[("bc", n, r)] for n in (10, 20, 30)]) for r in range(4)]
    assert fewer.p == pytest.approx(ttest_1samp(diffs, 0).pvalue, rel=1e-12)
    # one data seed, evaluation seeds per replicate
    (evals,) = an.evaluate(claim, _scores(effects, data_seed=0, eval_seed=None))
    assert evals.covers.startswith("training seeds and evaluation draws (every replicate on data seed 0;")


def test_a_claim_counts_only_replicates_with_every_pair_finished():
    scores = [s for s in _scores({("A", "ccil"): 0.05}) if not (s.method == "ccil" and s.seed == 4 and s.num_demos == 20)]
    (test,) = an.evaluate(an.Analysis((an.Claim("c", ("ccil",), "bc", ("data",)),)), scores)
    assert [r for r, _ in test.replicates] == [0, 1, 2, 3] and test.comparison.n_replicates == 4
    assert test.covers.startswith("training seeds and data draws")
    fixed = _scores({("A", "ccil"): 0.05}, data_seed=0)
    (test,) = an.evaluate(an.Analysis((an.Claim("c", ("ccil",), "bc", ("data",)),)), fixed)
    assert test.covers.startswith("training seeds only")
    lonely = [s for s in fixed if s.seed == 0]
    (test,) = an.evaluate(an.Analysis((an.Claim("c", ("ccil",), "bc", ("data",)),)), lonely)
    assert test.comparison is None and test.family_size == 0


def test_exploratory_finds_the_ablations_a_record_holds_and_says_it_is_post_hoc():
    scores = _scores({("A", "ccil"): 0.05, ("A", "noise_bc"): 0.0}, experiment="data_A")
    scores += _scores({("B", "ccil"): 0.05}, experiment="data_B")
    scores += _scores({("C", "ccil"): 0.05}, seeds=(0,), experiment="one_seed")  # cannot be tested: left out
    analysis = an.exploratory(scores, "bc", ("bc", "noise_bc", "ccil"))
    assert not analysis.declared and analysis.identity == ""
    (claim,) = analysis.claims
    assert claim.experiments == ("data_A", "data_B") and claim.methods == ("noise_bc", "ccil")
    assert claim.family == an.EXPLORATORY_FAMILY
    tests = [t for t in an.evaluate(analysis, scores) if t.comparison is not None]
    # noise_bc: task A only; ccil: A, B and both
    assert [(t.method, t.task) for t in tests] == [("noise_bc", "A"), ("ccil", "A"), ("ccil", "B"),
                                                   ("ccil", an.ALL_TASKS)]
    assert all(t.family_size == 4 for t in tests)


def test_the_recorded_study_text_gives_the_same_analysis(tmp_path):
    path = write_study(tmp_path, ABLATION + CLAIM)
    study = load_study(path)
    recorded = an.read(path.read_text())
    assert recorded.identity == study.analysis.identity
    assert [c.name for c in recorded.claims] == ["over_sizes"]
    assert an.read(ABLATION).claims == ()
    with pytest.raises(InputError, match="recorded study file: analysis.claim"):
        an.read(ABLATION + "\n[analysis]\n")


def test_exploratory_keeps_experiments_apart_that_run_other_configs_at_the_same_place():
    """Two experiments of one study, each one config per method, but different configs on the same task, sizes
    and seeds (a project's configuration beside the authors'): pooled together a method would have two cells
    per pair, so each is its own claim."""
    scores = _scores({("A", "ccil"): 0.05}, experiment="project")
    scores += [dataclasses.replace(s, cell_id=s.cell_id + "-authors", experiments=("authors",))
               for s in _scores({("A", "ccil"): 0.0}, experiment="authors")]
    analysis = an.exploratory(scores, "bc", ("bc", "ccil"))
    assert [(c.name, c.experiments) for c in analysis.claims] == [("exploratory_authors", ("authors",)),
                                                                ("exploratory_project", ("project",))]
    tests = an.evaluate(analysis, scores)  # before: ValueError, "bc has several cells at A ..."
    assert [t.claim for t in tests if t.comparison is not None] == ["exploratory_authors", "exploratory_project"]


def test_a_test_reads_the_cells_of_its_complete_replicates_both_methods_at_its_levels():
    """ClaimTest.cells, what the claims page judges a test's declaration by: the pooled cells, no other."""
    scores = [s for s in _scores({("A", "ccil"): 0.05, ("B", "ccil"): 0.05})
              if not (s.method == "ccil" and s.seed == 4 and s.task == "B" and s.num_demos == 20)]
    a, b, both = an.evaluate(an.Analysis((an.Claim("c", ("ccil",), "bc", ("data",), overall=True),)), scores)
    pooled = {(s.task, s.seed) for s in scores if s.cell_id in both.cells}
    assert {s.method for s in scores if s.cell_id in a.cells} == {"ccil", "bc"}
    assert len(a.cells) == 2 * 3 * 5 and {s.task for s in scores if s.cell_id in a.cells} == {"A"}
    assert len(b.cells) == 2 * 3 * 4 and len(both.cells) == 2 * 6 * 4 and (4 not in {r for _, r in pooled})


PICKLE_STUDY = """
name = "hop"
[data]
source = "ccil_pickle"
path = "{path}"
[[experiment]]
name = "hop"
tasks = ["Hopper-v5"]
methods = ["bc", "ccil"]
num_demos = [5, 10]
seeds = [0, 1, 2, 3]
[[analysis.claim]]
name = "hop"
methods = ["ccil"]
experiments = ["hop"]
"""


def _hopper_study(tmp_path):
    import pickle

    rng = np.random.default_rng(0)
    data = [{"observations": rng.normal(size=(6, 11)).astype(np.float32),
             "actions": rng.uniform(-1, 1, (6, 3)).astype(np.float32)} for _ in range(12)]
    (tmp_path / "hopper.pkl").write_bytes(pickle.dumps(data))
    return load_study(write_study(tmp_path, PICKLE_STUDY.format(path=tmp_path / "hopper.pkl"), "hop.toml"))


def test_a_return_claims_wanted_gain_is_one_sd_of_its_pooled_difference_also_from_a_record(tmp_path):
    """With the record's spread (hundreds of return), the wanted gain stays one SD of the per-replicate pooled
    difference, stated in return too: not 1.0 in raw return, which no number of replicates reaches."""
    from types import SimpleNamespace

    from benchmark.stats import power as pw

    study = _hopper_study(tmp_path)
    rng = np.random.default_rng(1)
    returns = {c.cell_id: 1500.0 + 300.0 * rng.standard_normal() for c in study.cells}
    finished = {c.cell_id: SimpleNamespace(data=SimpleNamespace(metrics={names.M_MEAN_RETURN: returns[c.cell_id],
                                                                         names.M_N_TRIALS: 10.0}))
                for c in study.cells}
    (line,) = [x for x in an.describe_power(study, finished).splitlines() if x.startswith("  hop:")]
    scores = [an.cell_score(c, c.experiments, finished[c.cell_id].data.metrics, "return") for c in study.cells]
    sd = an.evaluate(study.analysis, scores)[0].comparison.sd
    needed, detects = pw.t_replicates_needed(1.0, 1.0), pw.t_detectable_difference(4, 1.0)
    assert f"SD of the pooled difference {sd:.0f} return (the record's spread (4 replicates))" in line, line
    assert f"detects +{detects:.2f} SD (= {detects * sd:+.0f} return)" in line, line
    assert line.endswith(f"+1 SD (= {sd:+.0f} return) needs {needed} replicates"), line
    # without a record: the same, in SDs only
    (bare,) = [x for x in an.describe_power(study, {}).splitlines() if x.startswith("  hop:")]
    assert bare.endswith(f"detects +{detects:.2f} SD; +1 SD needs {needed} replicates"), bare


def test_the_assumed_spread_of_a_test_over_tasks_treats_the_tasks_seeds_as_independent(tmp_path):
    """Before a record: rho 0.5 among a task's sizes (a seed's effect half shared), none across tasks (other
    networks on other data); one rho over all 4 levels of 2 tasks would overstate the SD."""
    from benchmark.stats import power as pw

    study = load_study(write_study(tmp_path, ABLATION + CLAIM, "claims.toml"))
    lines = an.describe_power(study, {}, effect=0.1).splitlines()
    (line,) = [x for x in lines if x.startswith("  over_sizes: ccil - bc on all tasks")]
    sd = pw.pooled_difference_sd([0.5] * 4, 48, pw.DEFAULT_SEED_SD, an.ASSUMED_RHO, blocks=[2, 2])
    assert f"{100 * sd:.2f} pts (assumed spread (seed SD 0.10, rho 0.5, independent across tasks, BC at 50%))" in line
    assert line.endswith(f"+10 pts needs {pw.t_replicates_needed(0.1, sd)} replicates")
    assert sd < pw.pooled_difference_sd([0.5] * 4, 48, pw.DEFAULT_SEED_SD, an.ASSUMED_RHO)
    (one,) = [x for x in lines if x.startswith("  over_sizes: ccil - bc on GraspCube")]
    assert f"{100 * pw.pooled_difference_sd([0.5] * 2, 48, pw.DEFAULT_SEED_SD, 0.5):.2f} pts" in one


def test_a_given_pooled_sd_replaces_the_assumed_spread_of_a_success_claim(tmp_path):
    """`plan --pooled-sd`: an earlier record's spread in place of the assumed one, where this record has none."""
    from benchmark.stats import power as pw

    study = load_study(write_study(tmp_path, ABLATION + CLAIM, "claims.toml"))
    (line,) = [x for x in an.describe_power(study, {}, effect=0.1, pooled_sd=0.04).splitlines()
               if x.startswith("  over_sizes: ccil - bc on all tasks")]
    assert "SD of the pooled difference 4.00 pts (no spread in the record yet: the SD given)" in line, line
    assert line.endswith(f"+10 pts needs {pw.t_replicates_needed(0.1, 0.04)} replicates"), line
    assert pw.t_replicates_needed(0.1, 0.04) != pw.t_replicates_needed(0.1, pw.pooled_difference_sd(
        [0.5] * 4, 48, pw.DEFAULT_SEED_SD, an.ASSUMED_RHO, blocks=[2, 2]))  # the SD given changed the answer


def test_the_block_spread_is_the_sd_of_simulated_block_correlated_seed_effects():
    from benchmark.stats import power as pw

    rng = np.random.default_rng(0)
    blocks, rho, sd, n = [3, 2], 0.5, 0.1, 10 ** 9  # trials so many that the binomial part vanishes
    draws = []
    for _ in range(2):  # method and reference, each its own seed effects
        parts = [np.sqrt(rho) * rng.standard_normal((40000, 1)) + np.sqrt(1 - rho) * rng.standard_normal((40000, b))
                 for b in blocks]
        draws.append(sd * np.concatenate(parts, axis=1))
    simulated = (draws[0] - draws[1]).mean(axis=1).std()
    assert simulated == pytest.approx(pw.pooled_difference_sd([0.5] * 5, n, sd, rho, blocks), rel=0.02)
    with pytest.raises(ValueError, match="sum to the 5 levels"):
        pw.pooled_difference_sd([0.5] * 5, n, sd, rho, [3, 3])


def test_a_declared_test_not_yet_computable_counts_in_its_family_at_p_1():
    """A part of the record (task B has one replicate so far) cannot understate p Holm: B's test and the overall
    one enter the family at p = 1, so A's adjusted p is what the whole family can at most give it."""
    scores = _scores({("A", "ccil"): 0.06}) + _scores({("B", "ccil"): 0.06}, seeds=(0,), seed=2)
    tests = an.evaluate(an.Analysis((an.Claim("c", ("ccil",), "bc", ("data",), overall=True),)), scores)
    a, b, overall = tests
    assert (a.task, b.task, overall.task) == ("A", "B", an.ALL_TASKS)
    assert b.comparison is None and overall.comparison is None and a.comparison is not None
    assert a.family_size == 3 and a.p_adjusted == pytest.approx(min(1.0, 3 * a.p))
    assert a.p_adjusted == pytest.approx(st.holm([a.p, 1.0, 1.0])[0])
