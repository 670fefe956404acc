"""Claims of one-factor arms on a task scored by return (issue 39): a claim `against` another experiment tests the
difference of differences; each return test carries the CCIL authors' statistic (mean over episodes, then mean
+- np.std ddof 0 over seeds); and pairs whose cells ran on two platforms (CPU vendors) are marked on the claims
page with the test repeated without them. The record is written by the runner's own StudyRecord from a real
study file; the returns are made up (no training), the platforms set as a worker on each vendor sets them."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from benchmark import names
from benchmark.record.tracking import StudyRecord
from benchmark.stats import statistics as st
from benchmark.stats.scores import RETURN
from benchmark.study.cell import CellResult
from benchmark.study.design import load_study
from reports import claims as rc
from reports.record import load_record
from tasks.errors import InputError

STUDY = """
name = "arms"
[data]
source = "ccil_pickle"
path = "{data}"
[protocol]
video_trials = 0
[hyperparameters.bc]
train_steps = 5
[hyperparameters.ccil]
train_steps = 5
[[experiment]]
name = "base"
tasks = ["Hopper-v5"]
methods = ["bc", "ccil"]
num_demos = [3]
seeds = [0, 1, 2, 3]
[[experiment]]
name = "arm"
tasks = ["Hopper-v5"]
methods = ["bc", "ccil"]
num_demos = [3]
seeds = [0, 1, 2, 3]
[experiment.hyperparameters.ccil]
quantile = 0.5
[[analysis.claim]]
name = "arm_ccil"
methods = ["ccil"]
experiments = ["arm"]
family = "arms"
[[analysis.claim]]
name = "arm_vs_base"
methods = ["ccil"]
experiments = ["arm"]
against = "base"
family = "factors"
"""
INTEL, AMD = "linux-x86_64-avx2-pinned", "linux-x86_64-amd-avx2-pinned"


def _mean_return(cell) -> float:
    ccil = 1100.0 if cell.config.get("quantile") == 0.5 else 1000.0
    spread = 20.0 if cell.method == "ccil" else 45.0
    return (ccil if cell.method == "ccil" else 900.0) + spread * cell.seed + (37.0 * cell.seed ** 2 % 50)


def _platform(cell) -> str:
    """Seeds 0 and 1 of the arm's CCIL ran on AMD, everything else on Intel."""
    return AMD if cell.method == "ccil" and cell.config.get("quantile") == 0.5 and cell.seed < 2 else INTEL


@pytest.fixture(scope="module")
def record(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("arms")
    rng = np.random.default_rng(0)
    data = [{"observations": rng.normal(size=(6, 11)).astype(np.float32),
             "actions": rng.uniform(-1, 1, (6, 3)).astype(np.float32)} for _ in range(3)]
    (tmp / "hopper.pkl").write_bytes(pickle.dumps(data))
    path = tmp / "arms.toml"
    path.write_text(STUDY.format(data=tmp / "hopper.pkl"))
    study = load_study(path)
    uri = f"sqlite:///{tmp / 'mlflow.db'}"
    store = StudyRecord(uri, study.name)
    store.start_invocation(study, 1, len(study.cells))
    for cell in study.cells:
        out = tmp / cell.cell_id
        out.mkdir()
        mean = _mean_return(cell)
        episodes = mean + np.linspace(-50.0, 50.0, 10)  # 10 episodes whose mean is `mean`
        pd.DataFrame({"ic": range(10), "trial": 0, "steps": 100, "return": episodes}).to_csv(
            out / names.A_TRIALS_CSV, index=False)
        store.log_cell(cell, CellResult(cell.cell_id, names.STATUS_FINISHED,
                                        metrics={names.M_N_TRIALS: 10, **RETURN.cell_metrics(episodes, None)},
                                        tags={names.T_PLATFORM: _platform(cell)}, artifact_dir=out,
                                        started_at=1.7e9, ended_at=1.7e9 + 1))
    store.end_invocation(len(study.cells), 0, 1.0)
    return study, load_record("arms", uri)


def _means(study, experiment: str, method: str) -> np.ndarray:
    return np.array([_mean_return(c) for c in sorted(study.cells, key=lambda c: c.seed)
                     if experiment in c.experiments and c.method == method])


def test_a_claim_against_an_experiment_tests_the_difference_of_differences(record) -> None:
    study, rec = record
    claims = rc.record_claims(rec)
    assert claims.title == rc.PRIMARY
    by_claim = {t.claim: t for t in claims.tests}
    arm, factor = by_claim["arm_ccil"], by_claim["arm_vs_base"]
    ccil_arm, bc = _means(study, "arm", "ccil"), _means(study, "arm", "bc")
    ccil_base = _means(study, "base", "ccil")
    assert np.array_equal(bc, _means(study, "base", "bc"))  # one BC cell per seed, shared by both experiments
    assert arm.comparison.mean_difference == pytest.approx(np.mean(ccil_arm - bc))
    assert factor.comparison.differences == pytest.approx(tuple(ccil_arm - ccil_base))  # the shared BC cancels
    assert (factor.against, factor.family_size, arm.family_size) == ("base", 1, 1)
    assert rc.test_row(factor)[1] == "(ccil - bc) - (same in base)"
    # the CCIL authors' statistic beside the paired test: mean over seeds of the mean returns, np.std ddof 0
    assert [m for m, _, _ in arm.seed_means] == ["ccil", "bc"]
    assert [v for _, *pair in arm.seed_means for v in pair] == pytest.approx(
        [ccil_arm.mean(), np.std(ccil_arm), bc.mean(), np.std(bc)])
    columns, rows, widths = rc.table(claims)
    assert columns[-2:] == [rc.SEED_MEANS, rc.MIXED] and len(widths) == len(columns)
    assert rows[0][-2] == f"ccil {ccil_arm.mean():.0f} +- {np.std(ccil_arm):.0f}; bc {bc.mean():.0f} +- {np.std(bc):.0f}"


def test_pairs_across_platforms_are_marked_with_the_test_without_them(record) -> None:
    study, rec = record
    tests = {t.claim: t for t in rc.record_claims(rec).tests}
    for test in tests.values():  # both read the arm's CCIL, whose seeds 0 and 1 ran on AMD against an Intel BC
        assert [r for r, _ in test.mixed] == [0, 1]
    ccil_arm, bc, base = _means(study, "arm", "ccil"), _means(study, "arm", "bc"), _means(study, "base", "ccil")
    want = st.compare_pooled_means(ccil_arm[2:, None], bc[2:, None])
    assert tests["arm_ccil"].within == want
    assert tests["arm_vs_base"].within.differences == pytest.approx(tuple(ccil_arm[2:] - base[2:]))
    cell = rc.mixed_cell(tests["arm_ccil"])
    assert cell.startswith("seeds 0, 1; without: ") and f"n {want.n_replicates}" in cell
    notes = " ".join(rc.notes(rc.record_claims(rec)))
    assert "more than one numerics platform" in notes and "ddof 0" in notes and "difference of differences" in notes


def test_against_is_checked_when_the_study_loads(tmp_path: Path, record) -> None:
    study, _ = record
    text = study.path.read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('against = "base"', 'against = "arm"'))
    with pytest.raises(InputError, match="against: 'arm' is one of the claim's experiments"):
        load_study(bad)
    bad.write_text(text.replace('against = "base"', 'against = "nowhere"'))
    with pytest.raises(InputError, match="no experiment 'nowhere'"):
        load_study(bad)
