"""A report on a task scored by episode return (the gym family): tables, figure 1 and findings read the
score kind, and their numbers are benchmark.stats.statistics' (for means) on the record's trial rows."""

from __future__ import annotations

import numpy as np
import pytest
from pypdf import PdfReader
from scipy.stats import ttest_ind, ttest_rel
from synthetic_study import RETURN_TASKS, return_cells, write_study

from benchmark import names
from reports import build_report
from reports.estimates import estimate, versus_bc
from reports.general_figures import data_ablation
from reports.record import load_record

STUDY = "returns"


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> str:
    root = tmp_path_factory.mktemp("returns-store")
    uri = f"sqlite:///{root / 'mlflow.db'}"
    write_study(uri, root / "artifacts", STUDY, cells=return_cells(), diagnostics=False)
    return uri


@pytest.fixture(scope="module")
def text(store: str, tmp_path_factory: pytest.TempPathFactory) -> str:
    pdf = build_report(STUDY, store, tmp_path_factory.mktemp("returns-report") / "returns.pdf")
    return " ".join("\n".join(page.extract_text() for page in PdfReader(pdf).pages).split())


def _cells(record, method: str, n: int) -> list[str]:
    a = record.agents
    return sorted(a[(a[names.P_METHOD] == method) & (a[names.P_NUM_DEMOS] == n)][names.T_CELL_ID])


def test_record_knows_the_score_kind(store: str) -> None:
    record = load_record(STUDY, store)
    assert record.score_kind(RETURN_TASKS[0]) == "return"
    cell = _cells(record, "bc", 25)[0]
    assert record.returns(cell).shape == (10, 1) and np.isnan(record.outcomes(cell)).all()


def test_estimates_and_tests_are_those_of_the_returns(store: str) -> None:
    record = load_record(STUDY, store)
    ccil, bc = _cells(record, "ccil", 25), _cells(record, "bc", 25)
    returns = {c: record.returns(c)[:, 0] for c in ccil + bc}
    one = estimate(record, ccil[:1])
    assert one.kind == "return" and one.rate == pytest.approx(returns[ccil[0]].mean())
    assert one.low < one.rate < one.high
    agent = versus_bc(record, ccil[:1])
    assert agent.test == "Welch"
    assert agent.p == pytest.approx(ttest_ind(returns[ccil[0]], returns[bc[0]], equal_var=False).pvalue)
    method = versus_bc(record, ccil).method
    expected = ttest_rel([returns[c].mean() for c in ccil], [returns[c].mean() for c in bc]).pvalue
    assert method.p_value == pytest.approx(expected) and method.mean_difference > 0


def test_report_tables_and_findings_speak_of_returns(text: str, store: str) -> None:
    record = load_record(STUDY, store)
    for expected in ("Results: Hopper-v5 (per agent, episode return)",
                     "Results: Hopper-v5 (per method, over training seeds, episode return)",
                     "10 episodes per agent, one per fixed reset seed, scored by episode return",
                     "Hopper-v5 (scored by episode return): of 12 agents compared", "Welch"):
        assert expected in text, expected
    assert "Success per initial condition: Hopper-v5" not in text
    assert "success per initial condition, per task" not in text  # nor a contents line for those pages
    assert "/10" not in text  # no success counts for a task without success
    cell = _cells(record, "ccil", 25)[0]
    assert f"{record.returns(cell).mean():.0f}" in text
    d4rl = float(record.cell(cell)[names.M_D4RL_SCORE])
    assert f"{d4rl:.1f}" in text


def test_figure_1_plots_mean_return(store: str) -> None:
    record = load_record(STUDY, store)
    fig = data_ablation(record)
    ax = fig.axes[0]
    assert ax.get_ylabel() == "mean episode return" and ax.get_ylim()[1] > 100
    bc_line = next(line for line in ax.get_lines() if line.get_label() == "BC")
    expected = [estimate(record, _cells(record, "bc", n)).rate for n in (10, 25)]
    assert list(bc_line.get_ydata()) == pytest.approx(expected)


def test_figure_4_draws_a_path_only_from_an_end_effector_position() -> None:
    from reports.ccil_figures import _ee_position

    assert _ee_position("GraspCube") == slice(0, 3) and _ee_position("Lift") == slice(0, 3)
    assert _ee_position(RETURN_TASKS[0]) is None  # Hopper's first dims are joint positions, not a path
