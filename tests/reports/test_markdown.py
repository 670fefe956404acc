"""The Markdown ablation table (README, closing notes): its numbers are the record's and the tests'."""

from __future__ import annotations

import pandas as pd
import pytest

from benchmark import names
from benchmark.stats import statistics as st
from reports.markdown import ablation_table


def _cells() -> pd.DataFrame:
    counts = {("bc", 20): [10, 14, 12], ("ccil", 20): [20, 30, 25], ("bc", 100): [30, 31, 29], ("ccil", 100): [30, 28, 33]}
    return pd.DataFrame([{names.P_METHOD: m, names.P_NUM_DEMOS: n, names.P_SEED: s, names.M_N_SUCCESS: c,
                          names.M_N_TRIALS: 48} for (m, n), cs in counts.items() for s, c in enumerate(cs)])


def test_rows_give_means_per_seed_counts_and_both_tests() -> None:
    text = ablation_table(_cells(), ("bc", "ccil"), {20: "6% -> 17%"})
    rows = text.splitlines()
    assert rows[0].startswith("| demos | bc (seeds) | ccil (seeds) | ccil - bc") and rows[0].endswith("| paper (BC -> CCIL) |")
    p = st.seed_t_test([20 / 48, 30 / 48, 25 / 48], [10 / 48, 14 / 48, 12 / 48], 48)
    assert rows[2] == (f"| 20 | 25% (10, 14, 12) | 52% (20, 30, 25) | +27 pts, p = {p:.2g} {st.stars(p)}; "
                       f"3 better, 0 worse of 3 | 6% -> 17% |")
    assert st.two_proportion_ztest(20, 48, 10, 48)[1] < 0.05  # what "better" counts: the paper's z-test
    assert rows[3].startswith("| 100 | 62% (30, 31, 29) | 63% (30, 28, 33) | +1 pts") and "0 better, 0 worse of 3" in rows[3]


def test_a_single_seed_has_no_method_level_test() -> None:
    one = _cells()[lambda c: c[names.P_SEED] == 0]
    assert "1 seed; 1 better, 0 worse of 1" in ablation_table(one, ("bc", "ccil"))


def test_long_text_flows_onto_numbered_pages_and_a_one_page_text_must_fit() -> None:
    from reports.pages import text_page, text_pages

    blocks = [("Evaluation", [f"line {i}" for i in range(60)]), ("Methods", ["bc", "ccil"])]
    pages = text_pages("Protocol", blocks)
    texts = [[t.get_text() for t in page.texts] for page in pages]
    assert len(pages) == 2 and texts[0][0] == "Protocol (1/2)" and texts[1][0] == "Protocol (2/2)"
    assert sum(1 for page in texts for t in page if t.startswith("• line")) == 60  # nothing lost, nothing twice
    assert "Methods" in texts[1]
    with pytest.raises(ValueError, match="overflows"):
        text_page("Record", blocks)


@pytest.mark.parametrize("lines", range(20, 40))
def test_no_page_is_empty_and_no_heading_is_left_at_the_foot_of_a_page(lines: int) -> None:
    from reports.pages import text_pages

    blocks = [("First", [f"line {i}" for i in range(lines)]), ("Second", ["one", "two"])]
    for page in text_pages("Closing", blocks):
        texts = [t.get_text() for t in page.texts][1:]  # the page title first
        assert any(t.startswith("• ") for t in texts)  # no page without content
        assert texts[-1] not in ("First", "Second")  # a heading has its first line below it


def test_an_unfinished_seed_is_left_out_until_it_is_whole() -> None:
    from reports.markdown import complete_seeds

    cells = _cells()
    partial = cells[~((cells[names.P_SEED] == 2) & (cells[names.P_METHOD] == "ccil") & (cells[names.P_NUM_DEMOS] == 100))]
    assert sorted(complete_seeds(partial)[names.P_SEED].unique()) == [0, 1]
    assert len(complete_seeds(cells)) == len(cells)


def test_an_export_of_a_study_on_a_file_source_reads_without_the_file(monkeypatch: pytest.MonkeyPatch) -> None:
    """The study file names a data file by an environment variable that a reader of the export has not set: the
    export's cells carry the data's digest, which is all a cell id needs."""
    from pathlib import Path

    from reports.markdown import export_scores, main

    monkeypatch.delenv("CCIL_BENCH_HOPPER_DATA", raising=False)
    export = Path(__file__).resolve().parents[2] / "results" / "published" / "locomotion_authors"
    scores = export_scores(export)
    assert len(scores) == 10 and {s.experiments for s in scores} == {("project",), ("authors",)}
    with pytest.raises(SystemExit, match="experiment 'authors' is scored by return .Hopper-v5.; allowed"):
        main([str(export), "authors"])  # one line naming the problem: the success table has no returns
