"""The records committed under results/published/ (exports of studies run to the end): each reads
back as a valid export, and the results document's tables (docs/results.md) quote them."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from benchmark.record.transfer import read_export
from tasks.errors import InputError

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results.md"  # the recorded results, linked from the README
PUBLISHED = sorted(p for p in (ROOT / "results" / "published").glob("*") if (p / "manifest.json").is_file())


@pytest.mark.parametrize("record", PUBLISHED, ids=lambda p: p.name)
def test_a_published_record_is_a_valid_export(record: Path) -> None:
    manifest, cells, _ = read_export(record)  # every file validated, nothing unpickled
    # named by its study; a later record of the same study beside an earlier one adds a suffix (paper_converged)
    assert record.name == manifest["study"] or record.name.startswith(manifest["study"] + "_")
    assert len(cells) == len(manifest["cells"]) > 0


def test_results_locomotion_table_quotes_the_published_record() -> None:
    cells = pd.read_csv(ROOT / "results" / "published" / "locomotion" / "cells.csv")
    results = RESULTS.read_text()
    for method, label in (("bc", "| BC |"), ("noise_bc", "| NoiseBC |"), ("ccil", "| CCIL (")):
        rows = cells[cells["method"] == method].sort_values("seed")
        assert list(rows["seed"]) == [0, 1, 2, 3, 4]
        per_seed = ", ".join(f"{r:.0f}" for r in rows["mean_return"])
        lines = [line for line in results.splitlines() if line.startswith(label) and per_seed in line]
        assert len(lines) == 1, f"docs/results.md has no {label} row with the record's per-seed returns {per_seed}"
        assert f"{rows['mean_return'].mean():.0f} +- {rows['mean_return'].std(ddof=1):.0f}" in lines[0]


def test_readme_links_to_the_recorded_results() -> None:
    readme = (ROOT / "README.md").read_text()
    assert "## Results" in readme and "](docs/results.md)" in readme


PAPER_ABLATIONS = ("data_ablation_GraspCube", "data_ablation_GearInsertion", "data_ablation_GraspCoin",
                   "data_ablation_Lift", "data_ablation_NutAssemblySquare")


@pytest.mark.parametrize("experiment", PAPER_ABLATIONS)
def test_results_paper_tables_are_the_published_record(experiment: str) -> None:
    from reports.markdown import experiment_table

    table = experiment_table(ROOT / "results" / "published" / "paper", experiment)
    assert table in RESULTS.read_text(), (
        f"docs/results.md's {experiment} table differs from the published record: paste `python -m reports.markdown "
        f"results/published/paper {experiment}`")


CALIBRATION_TABLES = [  # docs/results.md's calibration tables: the experiments of each, and whether it sums
    (("noise_levels_GraspCube", "noise_task_GraspCube", "noise_levels_GearInsertion", "noise_task_GearInsertion",
      "noise_levels_GraspCoin", "noise_task_GraspCoin"), False),
    (("train_length_GraspCube", "train_length_GraspCoin"), False),
    (("train_length_bc_GraspCube", "train_length_bc_GraspCoin", "train_length_bc_GearInsertion"), True),
    (("train_length_ccil_GraspCube", "train_length_ccil_GraspCoin", "train_length_ccil_GearInsertion"), True),
]


@pytest.mark.parametrize(("experiments", "sums"), CALIBRATION_TABLES, ids=lambda x: x[0] if isinstance(x, tuple) else "")
def test_results_calibration_tables_are_the_published_record(experiments: tuple[str, ...], sums: bool) -> None:
    from reports.markdown import sweep_table

    table = sweep_table(ROOT / "results" / "published" / "calibration", experiments, sums)
    command = (f"python -m reports.markdown results/published/calibration {' '.join(experiments)}"
               + (" --sums" if sums else ""))
    results = RESULTS.read_text()
    assert table in results, f"docs/results.md's table of {experiments[0]} differs from the record: paste `{command}`"
    assert f"`{command}`" in results  # the table says how it is made


@pytest.mark.parametrize("experiment", ["quantile_sweep", "cluster_ablation", "lipschitz_sweep"])
def test_results_record_3_grid_tables_are_the_published_record(experiment: str) -> None:
    from reports.markdown import experiment_table

    table = experiment_table(ROOT / "results" / "published" / "paper_converged", experiment)
    assert table in RESULTS.read_text(), (
        f"docs/results.md's {experiment} table differs from record 3: paste `python -m reports.markdown "
        f"results/published/paper_converged {experiment}`")


@pytest.mark.parametrize("experiment", PAPER_ABLATIONS[:3])
def test_results_record_3_data_ablation_tables_are_the_published_record_beside_record_2(experiment: str) -> None:
    from reports.markdown import experiment_table

    published = ROOT / "results" / "published"
    table = experiment_table(published / "paper_converged", experiment, beside=published / "paper")
    assert table in RESULTS.read_text(), (
        f"docs/results.md's record 3 {experiment} table differs from the record: paste `python -m reports.markdown "
        f"results/published/paper_converged {experiment} --beside results/published/paper`")


def test_results_record_3_claims_are_the_published_record_judged_per_test() -> None:
    """Record 3 reuses record 2's GraspCoin and robosuite cells, run before paper.toml declared its claims: the
    tests reading them are marked late, the one over GraspCube's new cells alone is not, and the title says so."""
    from reports.claims import BEFORE, PARTLY
    from reports.markdown import claims_table, export_claims

    claims = export_claims(ROOT / "results" / "published" / "paper_converged")
    assert claims.title == PARTLY
    when = {(t.claim, t.task): w for t, w in zip(claims.tests, claims.declared, strict=True)}
    assert when[("ccil_chopstick", "GraspCube")] == BEFORE and when[("ccil_chopstick", "GraspCoin")] != BEFORE
    results = RESULTS.read_text()
    assert claims_table(claims) in results, ("docs/results.md's record 3 claims differ from the record: paste "
                                             "`python -m reports.markdown results/published/paper_converged claims`")
    assert PARTLY in results


def test_results_locomotion_authors_table_quotes_the_published_records() -> None:
    """The hand-made comparison table of locomotion_authors (seeds 0 / 1 of three configurations beside the
    authors' published figures): every per-seed return it quotes is the records'."""
    from reports.markdown import experiment_cells

    published = ROOT / "results" / "published"
    section = RESULTS.read_text().split("## The `locomotion_authors` study")[1]
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:-1]] for line in section.splitlines()
            if line.startswith(("| BC |", "| NoiseBC |", "| CCIL |"))}
    plain = pd.read_csv(published / "locomotion" / "cells.csv")
    for method, label in (("bc", "BC"), ("noise_bc", "NoiseBC"), ("ccil", "CCIL")):
        quoted = []
        for cells in (experiment_cells(published / "locomotion_authors", "project"),
                      experiment_cells(published / "locomotion_authors", "authors"), plain):
            mine = cells[(cells["method"] == method) & cells["seed"].isin([0, 1])].sort_values("seed")
            quoted.append(" / ".join(f"{r:.0f}" for r in mine["mean_return"]) if len(mine) else "not run yet")
        assert rows[label][1:] == quoted, f"docs/results.md's locomotion_authors row {label} differs from the records"


def test_results_exploratory_table_is_the_published_record_pooled_post_hoc() -> None:
    """The results document's exploratory section quotes the pooled tests of the committed paper record, and says so: the
    record's study file declared no analysis, so the tests are exploratory, never primary."""
    from reports.claims import EXPLORATORY
    from reports.markdown import claims_table, export_claims

    claims = export_claims(ROOT / "results" / "published" / "paper")
    assert claims.title == EXPLORATORY
    table = claims_table(claims)
    results = RESULTS.read_text()
    assert table in results, ("docs/results.md's exploratory table differs from the published record: paste `python -m "
                             "reports.markdown results/published/paper exploratory`")
    section = results[results.index("### Exploratory, post hoc"):results.index(table)]
    assert "Not a primary claim" in section
    rows = {tuple(cell.strip() for cell in line.split("|")[2:4]): line for line in table.splitlines()[2:]}
    # the values the document's prose quotes, from the exact counts
    assert "+5.75 pts" in rows[("ccil - bc", "GraspCube")] and "+11.92 pts" in rows[("ccil - bc", "GraspCoin")]
    assert "(of 8)" in rows[("ccil - bc", "all tasks")]
    assert "+5.75" in results and "+11.92" in results and "smallest p x 15 = 0.157" in results


@pytest.mark.slow
@pytest.mark.parametrize("record", PUBLISHED, ids=lambda p: p.name)
def test_a_published_record_imports_and_reports(record: Path, tmp_path: Path) -> None:
    """The whole path a colleague takes: import the committed record into a fresh store, build the PDF."""
    from pypdf import PdfReader

    from benchmark.cli import main

    study_name = json.loads((record / "manifest.json").read_text())["study"]
    assert main(["import", str(record), "--results-dir", str(tmp_path)]) == 0
    assert main(["report", study_name, "--results-dir", str(tmp_path), "--out", str(tmp_path / "r.pdf")]) == 0
    text = " ".join(page.extract_text() for page in PdfReader(tmp_path / "r.pdf").pages)
    assert f"ccil-bench report: {study_name}" in text and "what these statistics can and cannot claim" in text
    # a record whose study file declared claims before its cells ran opens on them; one that declared none
    # (the paper and locomotion records predate [analysis]) opens on the exploratory tests, titled post hoc,
    # where it compares methods at all
    # a record that is a part of its study (a long study published in parts) says so on page 1, and how much
    from reports.markdown import export_study

    study = export_study(record)
    first = " ".join(PdfReader(tmp_path / "r.pdf").pages[0].extract_text().split())
    done = sum(1 for c in study.cells if (record / "cells" / c.cell_id).is_dir())
    if done < len(study.cells):
        assert f"INCOMPLETE RECORD • Only {done} of the {len(study.cells)} cells of the study file" in first, first
    else:
        assert "INCOMPLETE" not in first
    second = PdfReader(tmp_path / "r.pdf").pages[1].extract_text()
    if "[[analysis.claim]]" in (record / "study.toml").read_text():
        from reports.claims import LATE, PARTLY, PRIMARY

        # declared before the run, or, where the record reuses cells finished before the claims were declared
        # (paper_converged shares record 2's), the tests reading them marked late (all of them: titled late)
        assert PRIMARY in second or PARTLY in second or LATE in second
    else:
        assert "Primary claims" not in second
        from reports.markdown import export_claims

        # the report (from the imported store) and the export's own files agree on whether there is a
        # comparison to test post hoc (the calibration's experiments each vary one method's settings: none)
        try:
            export_claims(record)
        except InputError:
            assert "Exploratory (post hoc)" not in second
        else:
            assert "Exploratory (post hoc)" in second


def test_the_published_paper_cells_are_cells_of_the_paper_study_today() -> None:
    """Hyperparameters added since the record was made (left out of ids at their defaults) must not move a
    cell id: every published cell whose settings the shipped study still gives keeps its id, so a rerun
    resumes it; a published cell the study no longer has is one whose settings the study changed on
    purpose (a cell at the same place with another configuration), never a cell that just vanished. A method
    version bump moves every id on purpose (a bump never resumes old cells): the study's cells are compared at
    the version the record ran."""
    import json
    from types import SimpleNamespace

    from baselines.registry import get_method
    from benchmark.study.design import load_study, make_cell

    def at_version(cell, version: int) -> str:
        """The id the study's `cell` had under `version` of its method."""
        method = get_method(cell.method)
        return make_cell(cell.kind, SimpleNamespace(name=cell.task, version=cell.task_version),
                         SimpleNamespace(name=method.name, version=version, stages=method.stages), cell.num_demos,
                         cell.seed, cell.data_seed, cell.eval_seed, method.config_cls.from_dict(cell.config)).cell_id

    def place(cell: dict) -> tuple:
        return tuple(cell[k] for k in ("kind", "task", "method", "num_demos", "seed", "data_seed", "eval_seed"))

    study_cells: dict[tuple, list] = {}
    for c in load_study("paper").cells:
        study_cells.setdefault(place(vars(c)), []).append(c)
    kept = changed = 0
    for path in sorted((ROOT / "results" / "published" / "paper" / "cells").glob("*/cell_config.json")):
        published = json.loads(path.read_text())
        config_cls = get_method(published["method"]).config_cls
        identity = config_cls.from_dict(published["config"]).identity()
        here = study_cells.get(place(published), [])
        same = [c for c in here if config_cls.from_dict(c.config).identity() == identity]
        if same:
            assert published["cell_id"] in {at_version(c, published["method_version"]) for c in same}, path
            kept += 1
        else:
            assert here, f"{path}: the paper study has no cell at this place any more"
            changed += 1
    assert kept > 0  # not vacuous: the study still gives most settings of the record


RECORD_4 = ROOT / "results" / "published" / "paper4"
CHOPSTICK = ("GearInsertion", "GraspCube", "GraspCoin")


# per record: the README's rows it quotes, whether its CCIL cells quote p Holm, how many of its tests they quote
@pytest.mark.parametrize(("record", "rows", "holm", "quoted_tests"), [("paper_converged", CHOPSTICK, False, 6),
                                                                      ("paper4", (*CHOPSTICK, "all tasks"), True, 12)])
def test_readme_answer_table_quotes_records_3_and_4s_claims(record: str, rows: tuple[str, ...], holm: bool,
                                                            quoted_tests: int) -> None:
    """The README's hand-made answer table: every CCIL and NoiseBC pooled difference and CCIL's 95% interval on
    each chopstick task (and, for record 4, over all three) are the record's claims as the report prints them;
    record 4's CCIL tests also with their p Holm."""
    from reports.claims import format_difference, format_p
    from reports.markdown import export_claims

    claims = export_claims(ROOT / "results" / "published" / record)
    readme = (ROOT / "README.md").read_text()
    lines = {line.split(" | ")[0].strip("| "): line for line in readme.splitlines()
             if line.startswith(tuple(f"| {task} |" for task in rows))}
    assert set(lines) == set(rows), "README.md has no answer table"
    quoted = [t for t in claims.tests if t.task in lines and t.comparison is not None]
    for test in quoted:
        c = test.comparison
        text = format_difference(c.mean_difference, test.kind)
        if test.method == "ccil":
            text += f" ({100 * c.ci_low:+.1f} to {100 * c.ci_high:+.1f})"
            if holm:
                text += f", Holm {format_p(test.p_adjusted)}"
        assert text in lines[test.task], (test.claim, test.task, text, lines[test.task])
    assert len(quoted) == quoted_tests


def test_record_4_is_complete_and_docs_results_quotes_its_claims() -> None:
    """Record 4 is read at its declared design only: all 867 cells, 17 replicates each on its own demonstration
    and evaluation draw, every test declared before the run and computed on all 17; docs/results.md's claims
    page is the record's."""
    from reports.claims import PRIMARY
    from reports.markdown import claims_table, export_claims, export_study

    cells = pd.read_csv(RECORD_4 / "cells.csv")
    assert len(cells) == len(export_study(RECORD_4).cells) == 867
    assert sorted(set(cells["seed"])) == list(range(20, 37))
    assert (cells["data_seed"] == cells["seed"]).all() and (cells["eval_seed"] == cells["seed"]).all()
    claims = export_claims(RECORD_4)
    assert claims.title == PRIMARY
    assert len(claims.tests) == 12 and {len(t.replicates) for t in claims.tests} == {17}
    assert not any(t.mixed for t in claims.tests)
    assert claims_table(claims) in RESULTS.read_text(), (
        "docs/results.md's record 4 claims differ from the record: paste `python -m reports.markdown "
        "results/published/paper4 claims`")


@pytest.mark.parametrize("experiment", [*PAPER_ABLATIONS[:3], "bc_regime_GraspCube", "bc_regime_GraspCoin"])
def test_results_record_4_tables_are_the_published_record(experiment: str) -> None:
    """Record 4's per-size tables in docs/results.md, the ladders beside record 3's means (GearInsertion's regime
    sizes are its ladder's 20 and 100: the same cells)."""
    from reports.markdown import experiment_table

    published = ROOT / "results" / "published"
    beside = published / "paper_converged" if experiment.startswith("data_ablation") else None
    table = experiment_table(published / "paper4", experiment, beside=beside)
    command = f"python -m reports.markdown results/published/paper4 {experiment}" + (
        " --beside results/published/paper_converged" if beside else "")
    assert table in RESULTS.read_text(), f"docs/results.md's record 4 {experiment} table differs: paste `{command}`"


def test_reference_verdict_quotes_the_complete_published_record() -> None:
    """docs/reference.md's verdict reads the locomotion_reference record at its declared 10 replicates: every
    arm complete, its claims page pasted as the record gives it."""
    from reports.claims import PRIMARY
    from reports.markdown import claims_table, export_claims

    record = ROOT / "results" / "published" / "locomotion_reference"
    cells = pd.read_csv(record / "cells.csv")
    assert len(cells) == 120 and sorted(set(cells["seed"])) == list(range(10, 20))
    claims = export_claims(record)
    assert claims.title == PRIMARY
    assert {len(t.replicates) for t in claims.tests} == {10} and not any(t.mixed for t in claims.tests)
    assert claims_table(claims) in (ROOT / "docs" / "reference.md").read_text(), (
        "docs/reference.md's claims page differs from the record: paste `python -m reports.markdown "
        "results/published/locomotion_reference claims`")
