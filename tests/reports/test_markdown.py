"""The Markdown ablation table (README, closing notes): its numbers are the record's and the tests'."""

from __future__ import annotations

from pathlib import Path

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


def test_another_record_beside_gives_each_methods_mean_at_the_same_size() -> None:
    """Record 3 beside record 2: each row ends with the earlier record's means (its seeds' number), '-' for a
    method it lacks at that size; the paper's figures stay last."""
    earlier = _cells()[lambda c: ~((c[names.P_METHOD] == "ccil") & (c[names.P_NUM_DEMOS] == 100))]
    earlier = earlier.assign(**{names.M_N_SUCCESS: earlier[names.M_N_SUCCESS] + 6})
    rows = ablation_table(_cells(), ("bc", "ccil"), {20: "6% -> 17%"}, ("paper", earlier)).splitlines()
    assert rows[0].endswith("| record `paper`: bc / ccil (seeds) | paper (BC -> CCIL) |")
    assert rows[2].endswith("| 38% / 65% (3) | 6% -> 17% |"), rows[2]
    assert rows[3].endswith("| 75% (3) / - |  |"), rows[3]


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
    assert len(scores) == 30 and {s.experiments for s in scores} == {("project",), ("authors",)}  # the whole study
    with pytest.raises(SystemExit, match="experiment 'authors' is scored by return .Hopper-v5.; allowed"):
        main([str(export), "authors"])  # one line naming the problem: the success table has no returns


PAPER_CONVERGED = Path(__file__).resolve().parents[2] / "results" / "published" / "paper_converged"


def test_a_grid_experiment_prints_one_row_per_config_and_tests_nothing_across_configs() -> None:
    """Record 3's quantile sweep: CCIL at 8 quantiles beside BC, training seeds 0-2. Its configs are not seeds: one
    row each, in the order of the swept value, its counts the record's; no p-value across them."""
    from reports.markdown import experiment_table

    text = experiment_table(PAPER_CONVERGED, "quantile_sweep")
    rows = [[c.strip() for c in line.split("|")[1:-1]] for line in text.splitlines()[2:]]
    assert [r[0] for r in rows] == ["bc", *(f"ccil q={q:g}" for q in (0, 0.2, 0.4, 0.6, 0.8, 0.85, 0.9, 1.0))]
    cells = pd.read_csv(PAPER_CONVERGED / "cells.csv")
    ccil = cells[(cells[names.P_METHOD] == "ccil") & (cells["quantile"] == 0.4) & (cells[names.P_NUM_DEMOS] == 100)
                 & (cells["lipschitz"] == 27.0) & (cells["label_selection"] == "quantile")].sort_values(names.P_SEED)
    counts = ccil[names.M_N_SUCCESS].astype(int).tolist()  # the config's cells (the grid's K), one per seed
    assert len(counts) == 3 and ccil[names.P_SEED].tolist() == [0, 1, 2]
    assert rows[3] == ["ccil q=0.4", "100", "0, 1, 2",
                       f"{100 * sum(counts) / (48 * 3):.0f}% ({', '.join(map(str, counts))})"]
    assert "p =" not in text and "better" not in text


def test_a_grid_row_is_the_mean_over_its_seeds_with_the_per_seed_counts() -> None:
    from reports.markdown import CONFIG, complete_seeds, grid_table

    counts = {("bc", "bc"): [10, 14], ("ccil", "ccil q=0.2"): [20, 31], ("ccil", "ccil q=0.8"): [30, 29]}
    cells = pd.DataFrame([{names.P_METHOD: m, CONFIG: c, names.P_NUM_DEMOS: 100, names.P_SEED: s, names.M_N_SUCCESS: k,
                           names.M_N_TRIALS: 48} for (m, c), ks in counts.items() for s, k in enumerate(ks)])
    text = grid_table(cells, ("bc", "ccil"))
    assert text.splitlines()[2:] == ["| bc | 100 | 0, 1 | 25% (10, 14) |", "| ccil q=0.2 | 100 | 0, 1 | 53% (20, 31) |",
                                     "| ccil q=0.8 | 100 | 0, 1 | 61% (30, 29) |"]
    # a config's unfinished seed leaves that seed out of every config, as in a data ablation
    assert sorted(complete_seeds(cells.iloc[:-1])[names.P_SEED].unique()) == [0]


def test_an_experiment_without_agent_cells_is_named_with_the_allowed_ones() -> None:
    from reports.markdown import main

    with pytest.raises(SystemExit, match="'local_lipschitz' .its cells are of kind dynamics, no success to count.; "
                                         "allowed: data_ablation_GraspCube, quantile_sweep"):
        main([str(PAPER_CONVERGED), "local_lipschitz"])
