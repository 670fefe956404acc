"""The report's first page: the study file's declared claims, primary only if declared before the first cell.

The record is written by the runner's own tracking code (benchmark.record.tracking.StudyRecord) from a real study file
with an [analysis]; the cells' results are made up (no training), their trials written as the runner does.
"""

from __future__ import annotations

import zlib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from benchmark import names
from benchmark.record.tracking import StudyRecord
from benchmark.stats import statistics as st
from benchmark.study.cell import CellResult
from benchmark.study.design import load_study
from reports import claims as rc
from reports.record import load_record

STUDY = """
name = "declared"
[[experiment]]
name = "ablation"
tasks = ["GraspCube"]
methods = ["bc", "ccil"]
num_demos = [10, 20]
seeds = [0, 1, 2, 3]

[[analysis.claim]]
name = "ccil_over_sizes"
methods = ["ccil"]
experiments = ["ablation"]
pooled_over = "num_demos"
"""


def _result(cell, tmp: Path) -> CellResult:
    rng = np.random.default_rng(zlib.crc32(cell.cell_id.encode()))
    p = 0.4 + 0.05 * cell.seed + (0.15 if cell.method == "ccil" else 0.0)
    rows = [{"ic": ic, "trial": t, "success": bool(rng.random() < p), "steps": 50} for ic in range(16) for t in range(3)]
    out = tmp / cell.cell_id
    out.mkdir()
    pd.DataFrame(rows).to_csv(out / names.A_TRIALS_CSV, index=False)
    k = sum(r["success"] for r in rows)
    return CellResult(cell.cell_id, names.STATUS_FINISHED,
                      metrics={names.M_N_SUCCESS: k, names.M_N_TRIALS: 48, names.M_SUCCESS_RATE: k / 48},
                      artifact_dir=out, started_at=1.7e9, ended_at=1.7e9 + 1)


def _run(study_path: Path, uri: str, tmp: Path, only=lambda cell: True) -> None:
    """One invocation as the runner logs it: the study file on the parent run, every cell's run (or `only`'s)."""
    study = load_study(study_path)
    cells = [c for c in study.cells if only(c)]
    record = StudyRecord(uri, study.name)
    record.start_invocation(study, 1, len(cells))
    for cell in cells:
        record.log_cell(cell, _result(cell, tmp))
    record.end_invocation(len(cells), 0, 1.0)


@pytest.fixture
def declared(tmp_path: Path) -> tuple[str, Path]:
    path = tmp_path / "declared.toml"
    path.write_text(STUDY)
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    (tmp_path / "results").mkdir()
    _run(path, uri, tmp_path / "results")
    return uri, path


def test_claims_declared_before_the_run_are_primary_and_tested_as_declared(declared) -> None:
    uri, path = declared
    record = load_record("declared", uri)
    assert set(record.agents[names.T_ANALYSIS]) == {load_study(path).analysis.identity}
    claims = rc.record_claims(record)
    assert claims.title == rc.PRIMARY and claims.status == []
    (test,) = claims.tests
    assert (test.method, test.reference, test.task, test.family_size) == ("ccil", "bc", "GraspCube", 1)
    rates = {(row.method, row.num_demos, row.seed): row.n_success / row.n_trials for row in record.agents.itertuples()}
    a = np.array([[rates[("ccil", n, s)] for n in (10, 20)] for s in range(4)])
    b = np.array([[rates[("bc", n, s)] for n in (10, 20)] for s in range(4)])
    want = st.compare_pooled_rates(a, b, 48)
    assert test.comparison == want and test.p_adjusted == want.p_value
    row = rc.test_row(test)
    assert row[4] == "4" and row[5] == f"{100 * want.mean_difference:+.2f} pts"
    assert "training seeds only" in test.covers


def test_run_report_prints_the_claims_table_of_the_first_page(declared) -> None:
    """`run --report` ends with `reports.claims_text`: the first page's title and its table, row for row."""
    from reports import claims_text

    uri, _ = declared
    claims = rc.record_claims(load_record("declared", uri))
    columns, rows, _ = rc.table(claims)
    lines = claims_text("declared", uri).splitlines()
    assert lines[0] == rc.PRIMARY and lines[2] == "| " + " | ".join(columns) + " |"
    assert lines[4:] == ["| " + " | ".join(row) + " |" for row in rows] and "ccil" in lines[4]


def test_claims_changed_after_the_first_cell_are_said_not_to_be_primary(declared, tmp_path: Path) -> None:
    uri, path = declared
    path.write_text(STUDY + "alpha = 0.01\n")  # the analysis edited after the cells ran; rerun: nothing to do
    study = load_study(path)
    record = StudyRecord(uri, study.name)
    record.start_invocation(study, 1, 0)
    record.end_invocation(0, 0, 1.0)
    claims = rc.record_claims(load_record("declared", uri))
    assert claims.title == rc.LATE and "NOT primary" in claims.status[0]
    assert "16 of the cells they read ran under another [analysis]" in claims.status[0]
    assert claims.declared == ["after 16 of its 16 cells ran"]
    assert claims.tests[0].alpha == 0.01  # the claims as the study file now says, marked as late


TWO_TASKS = STUDY.replace('tasks = ["GraspCube"]', 'tasks = ["GraspCube", "GraspCoin"]')
BEFORE_ANALYSIS = TWO_TASKS[:TWO_TASKS.index("[[analysis.claim]]")]


def test_only_the_tests_reading_cells_run_before_the_claims_were_declared_are_late(tmp_path: Path) -> None:
    """GraspCoin's cells ran before the study file declared its [analysis] (their results seen), GraspCube's after:
    the GraspCoin test and the test over all tasks read late cells and are marked so on their rows; the GraspCube
    test is primary; the title says some are; Holm's family stays the three declared tests."""
    path, uri = tmp_path / "declared.toml", f"sqlite:///{tmp_path / 'mlflow.db'}"
    (tmp_path / "results").mkdir()
    path.write_text(BEFORE_ANALYSIS)
    _run(path, uri, tmp_path / "results", only=lambda c: c.task == "GraspCoin")
    path.write_text(TWO_TASKS)
    _run(path, uri, tmp_path / "results", only=lambda c: c.task == "GraspCube")
    claims = rc.record_claims(load_record("declared", uri))
    assert [(t.task, w) for t, w in zip(claims.tests, claims.declared, strict=True)] == [
        ("GraspCoin", "after 16 of its 16 cells ran"), ("GraspCube", rc.BEFORE),
        ("all tasks", "after 16 of its 32 cells ran")]
    assert claims.title == rc.PARTLY
    assert "Declared late (NOT primary): ccil_over_sizes: ccil - bc on GraspCoin, all tasks." in claims.status[0]
    assert "recorded before the claim was declared" in claims.status[0]
    assert {t.family_size for t in claims.tests} == {3} and "late tests stay in their family" in " ".join(claims.status)
    columns, rows, widths = rc.table(claims)
    assert columns[-1] == rc.DECLARED and [r[-1] for r in rows] == claims.declared and len(widths) == len(columns)


def test_late_cells_no_claim_reads_demote_nothing(tmp_path: Path) -> None:
    """A probe experiment run before the [analysis] was declared, which no claim reads: every test stays primary."""
    probe = '\n[[experiment]]\nname = "probe"\ntasks = ["GraspCoin"]\nmethods = ["bc"]\nnum_demos = [30]\nseeds = [0]\n'
    path, uri = tmp_path / "declared.toml", f"sqlite:///{tmp_path / 'mlflow.db'}"
    (tmp_path / "results").mkdir()
    path.write_text(STUDY[:STUDY.index("[[analysis.claim]]")] + probe)
    _run(path, uri, tmp_path / "results", only=lambda c: "probe" in c.experiments)
    path.write_text(STUDY + probe)
    _run(path, uri, tmp_path / "results", only=lambda c: "probe" not in c.experiments)
    record = load_record("declared", uri)
    assert set(record.agents[names.T_ANALYSIS]) == {"", load_study(path).analysis.identity}  # the probe: no tag
    claims = rc.record_claims(record)
    assert claims.title == rc.PRIMARY and claims.declared == [rc.BEFORE]
    assert claims.status == ["1 agent cell ran under another [analysis] or none, but no test reads them: they "
                             "demote nothing."]


def test_the_report_puts_the_claims_first(declared, tmp_path: Path) -> None:
    from pypdf import PdfReader

    from reports.build import build_report

    uri, _ = declared
    out = build_report("declared", uri, tmp_path / "report.pdf")
    pages = PdfReader(out).pages
    assert rc.PRIMARY in pages[1].extract_text()
    assert "Page 2: Primary claims (declared in the study file before the run); everything after it is secondary" in (
        pages[0].extract_text().replace("\n", " "))
    assert "Page 3: figure 1. Data ablation." in pages[0].extract_text()  # the rest of the contents moved one page on


def test_a_record_without_declared_claims_gets_exploratory_tests(tmp_path: Path) -> None:
    path = tmp_path / "undeclared.toml"
    path.write_text(STUDY[:STUDY.index("[[analysis.claim]]")])
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    (tmp_path / "results").mkdir()
    _run(path, uri, tmp_path / "results")
    record = load_record("declared", uri)
    assert set(record.agents[names.T_ANALYSIS]) == {""}
    claims = rc.record_claims(record)
    assert claims.title == rc.EXPLORATORY and "post hoc" in claims.status[0]
    assert [(t.claim, t.method, t.task, t.family) for t in claims.tests] == [
        ("exploratory", "ccil", "GraspCube", "exploratory")]


def test_a_record_without_ablations_has_no_claims_page(synthetic_store: str) -> None:
    assert rc.claims_pages(load_record("tiny", synthetic_store)) == ([], [])


def test_a_claim_not_testable_yet_is_said_so_not_left_blank(partial_record) -> None:
    """A partial record whose one claim has fewer than 2 complete replicates: the notes say no family was tested,
    instead of 'the family: .'"""
    from reports.claims import notes, record_claims

    text = " ".join(notes(record_claims(partial_record)))
    assert "never understate it): 'primary' none yet (no test of it has 2 complete replicates)." in text, text
    assert "What each claim covers: nothing tested yet (every test has fewer than 2 complete replicates)." in text
    assert ": ." not in text
