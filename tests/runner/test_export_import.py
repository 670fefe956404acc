"""A study's record exported as files and imported into a fresh store: same cells, same report."""

from __future__ import annotations

import hashlib
import json
import shutil
import statistics
from pathlib import Path

import pytest
from pypdf import PdfReader

from benchmark import names
from benchmark.cli import main
from benchmark.study import load_study
from benchmark.tracking import StudyRecord
from benchmark.transfer import ARTIFACTS, MANIFEST
from tests.runner.conftest import MICRO, results_with_dataset, store_uri, write_study


@pytest.fixture(scope="module")
def source(tmp_path_factory, small_dataset) -> tuple[Path, Path]:
    """The micro study run into a fresh store; returns (results dir, study file)."""
    study_file = write_study(tmp_path_factory.mktemp("study"), MICRO.replace("video_trials = 1", "video_trials = 0"),
                             "micro.toml")
    results = results_with_dataset(tmp_path_factory.mktemp("source"), small_dataset)
    assert main(["run", str(study_file), "--workers", "1", "--results-dir", str(results)]) == 0
    return results, study_file


@pytest.fixture(scope="module")
def exported(source, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("export") / "micro"
    assert main(["export", "micro", "--out", str(out), "--results-dir", str(source[0])]) == 0
    return out


@pytest.fixture(scope="module")
def imported(exported, tmp_path_factory) -> Path:
    target = tmp_path_factory.mktemp("target")
    assert main(["import", str(exported), "--results-dir", str(target)]) == 0
    return target


def _finished(results: Path) -> dict:
    return StudyRecord(store_uri(results), "micro", create=False).finished_cells()


def _tree(directory: Path) -> dict[str, str]:
    return {str(p.relative_to(directory)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(directory.rglob("*")) if p.is_file()}


def test_export_is_plain_files_of_every_finished_cell(source, exported, tmp_path) -> None:
    finished = _finished(source[0])
    manifest = json.loads((exported / MANIFEST).read_text())
    assert manifest["study"] == "micro" and manifest["cells"] == sorted(finished)
    assert (exported / names.A_STUDY_FILE).read_text() == source[1].read_text()
    for cell_id, run in finished.items():
        files = {p.name for p in (exported / "cells" / cell_id).iterdir()}
        assert files <= {"run.json", *ARTIFACTS} and "run.json" in files
        if run.data.params[names.P_CELL_KIND] == names.CELL_KIND_AGENT:
            assert names.A_TRIALS_CSV in files  # what the report reads; never the policy or a video
        data = json.loads((exported / "cells" / cell_id / "run.json").read_text())
        assert data["params"] == run.data.params
        assert data["tags"][names.T_CELL_ID] == cell_id
    assert "cells.csv" in _tree(exported)
    # The same record exports to the same bytes (a committed export changes only when the record does).
    again = tmp_path / "again"
    assert main(["export", "micro", "--out", str(again), "--results-dir", str(source[0])]) == 0
    assert _tree(again) == _tree(exported)


def test_import_gives_the_same_cells_and_the_same_report(source, exported, imported, tmp_path) -> None:
    before, after = _finished(source[0]), _finished(imported)
    assert sorted(after) == sorted(before)
    for cell_id, run in before.items():
        copy = after[cell_id]
        assert copy.data.params == run.data.params and copy.data.metrics == run.data.metrics
        assert {k: v for k, v in copy.data.tags.items() if not k.startswith("mlflow.")} == {
            k: v for k, v in run.data.tags.items() if not k.startswith("mlflow.")}
        assert (copy.info.start_time, copy.info.end_time) == (run.info.start_time, run.info.end_time)
    # The runner sees the imported cells as finished: nothing to run.
    study = load_study(source[1])
    assert main(["run", str(source[1]), "--dry-run", "--results-dir", str(imported)]) == 0
    pdfs = []
    for results in (source[0], imported):
        out = tmp_path / f"{results.name}.pdf"
        assert main(["report", "micro", "--tracking-uri", store_uri(results), "--out", str(out)]) == 0
        pdfs.append(out)
    text = ["\n".join(page.extract_text() for page in PdfReader(p).pages) for p in pdfs]
    assert text[0] == text[1]
    assert f"{len(study.cells)} finished cell runs" in " ".join(text[0].split())
    assert pdfs[0].read_bytes() == pdfs[1].read_bytes()


def test_importing_twice_adds_nothing(exported, imported, capsys) -> None:
    before = StudyRecord(store_uri(imported), "micro", create=False)
    runs = sorted(r.info.run_id for r in before.client.search_runs([before.experiment_id], max_results=1000))
    capsys.readouterr()
    assert main(["import", str(exported), "--results-dir", str(imported)]) == 0
    assert "0 cell(s) imported" in capsys.readouterr().out
    assert sorted(r.info.run_id for r in before.client.search_runs([before.experiment_id], max_results=1000)) == runs


def test_a_cell_finished_in_the_target_is_not_duplicated(source, exported, tmp_path, capsys) -> None:
    """A store that already ran part of the study gets only the missing cells."""
    partial = tmp_path / "partial"
    shutil.copytree(exported, partial)
    manifest = json.loads((partial / MANIFEST).read_text())
    first, rest = manifest["cells"][0], manifest["cells"][1:]
    shutil.rmtree(partial / "cells" / first)
    (partial / MANIFEST).write_text(json.dumps({**manifest, "cells": rest}))
    target = tmp_path / "target"
    assert main(["import", str(partial), "--results-dir", str(target)]) == 0
    assert main(["import", str(exported), "--results-dir", str(target)]) == 0
    assert "1 cell(s) imported, 2 already finished" in capsys.readouterr().out.splitlines()[-1]
    runs = StudyRecord(store_uri(target), "micro", create=False).cell_runs()
    assert sorted(r.data.tags[names.T_CELL_ID] for r in runs) == sorted(manifest["cells"])


@pytest.mark.parametrize("case", ["not_an_export", "bad_format", "bad_metric", "missing_cell", "pickle"])
def test_bad_export_exits_2_and_writes_nothing(exported, tmp_path, case, capsys) -> None:
    bad = tmp_path / "bad"
    shutil.copytree(exported, bad)
    manifest = json.loads((bad / MANIFEST).read_text())
    run_json = bad / "cells" / manifest["cells"][0] / "run.json"
    if case == "not_an_export":
        (bad / MANIFEST).unlink()
    elif case == "bad_format":
        (bad / MANIFEST).write_text(json.dumps({**manifest, "format": "mlflow"}))
    elif case == "bad_metric":
        data = json.loads(run_json.read_text())
        data["metrics"][names.M_N_SUCCESS] = "many"
        run_json.write_text(json.dumps(data))
    elif case == "missing_cell":
        shutil.rmtree(run_json.parent)
    elif case == "pickle":
        (run_json.parent / "policy.pt").write_bytes(b"\x80\x04K\x01.")
    target = tmp_path / "target"
    assert main(["import", str(bad), "--results-dir", str(target)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and len(err.strip().splitlines()) == 1 and str(bad) in err
    assert not (target / "mlflow.db").exists()


def test_export_refuses_unknown_study_and_foreign_directory(source, tmp_path, capsys) -> None:
    assert main(["export", "nosuch", "--out", str(tmp_path / "x"), "--results-dir", str(source[0])]) == 2
    assert "unknown study 'nosuch'" in capsys.readouterr().err
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    assert main(["export", "micro", "--out", str(foreign), "--results-dir", str(source[0])]) == 2
    assert "not an export directory" in capsys.readouterr().err
    assert (foreign / "notes.txt").read_text() == "mine"


def test_plan_reports_the_records_power_and_time_per_phase(source, imported, capsys) -> None:
    """`plan STUDY` on a record (here the imported one): the seed SD is not estimable from one seed, and the
    time per phase is the cells' recorded seconds."""
    finished = _finished(imported)
    capsys.readouterr()
    assert main(["plan", str(source[1]), "--results-dir", str(imported)]) == 0
    out = capsys.readouterr().out
    assert "GraspCube: seed SD 0.10 (assumed)" in out and "ccil demos=3: 1 seed, per-agent claims only" in out
    assert f"time in the record: {len(finished)} finished cell(s)" in out
    train = [r.data.metrics[names.M_TRAIN_SECONDS] for r in finished.values()
             if r.data.params[names.P_METHOD] == "ccil" and names.M_TRAIN_SECONDS in r.data.metrics]
    assert f"GraspCube ccil train: {len(train)} cell(s), median {statistics.median(train):.1f} s" in out
    assert "GraspCube bc eval: 1 cell(s), median" in out
    # the shared work of the source's invocation (its one CCIL dynamics model) travels with the export
    assert "shared dynamics: 1 job(s), total" in out and "1 completed invocation(s)" in out


def test_figure_diagnostics_keep_the_record_small(tmp_path) -> None:
    from tests.reports.synthetic_study import write_study as write_synthetic

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    write_synthetic(uri, tmp_path / "artifacts", "synthetic")  # several seeds, CCIL cells with diagnostics
    out = tmp_path / "small"
    assert main(["export", "synthetic", "--out", str(out), "--diagnostics", "figures", "--tracking-uri", uri]) == 0
    finished = StudyRecord(uri, "synthetic", create=False).finished_cells()
    params = {c: run.data.params for c, run in finished.items()}
    first = {}
    for p in params.values():
        first[p[names.P_TASK]] = min(first.get(p[names.P_TASK], (10**9, 10**9)),
                                     (int(p[names.P_NUM_DEMOS]), int(p[names.P_SEED])))
    has = {c for c in finished if run_has_diagnostics(uri, finished[c])}
    kept = {c for c in finished if (out / "cells" / c / names.A_DIAGNOSTICS).is_file()}
    expected = {c for c in has if (int(params[c][names.P_NUM_DEMOS]), int(params[c][names.P_SEED]))
                == first[params[c][names.P_TASK]]}
    assert kept == expected and kept and has - kept
    assert json.loads((out / MANIFEST).read_text())["diagnostics"] == "figures"


def run_has_diagnostics(uri: str, run) -> bool:
    from mlflow.tracking import MlflowClient

    return any(a.path == names.A_DIAGNOSTICS for a in MlflowClient(tracking_uri=uri).list_artifacts(run.info.run_id))


def test_cells_scored_by_return_round_trip(tmp_path) -> None:
    """Trial rows of a return-scored task (ic, trial, steps, return) export and import like success rows."""
    from tests.reports.synthetic_study import return_cells
    from tests.reports.synthetic_study import write_study as write_synthetic

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    write_synthetic(uri, tmp_path / "artifacts", "returns", cells=return_cells(), diagnostics=False)
    out = tmp_path / "export"
    assert main(["export", "returns", "--out", str(out), "--tracking-uri", uri]) == 0
    target = f"sqlite:///{tmp_path / 'target.db'}"
    assert main(["import", str(out), "--tracking-uri", target]) == 0
    source, copied = (StudyRecord(u, "returns", create=False).finished_cells() for u in (uri, target))
    assert sorted(source) == sorted(copied) and len(source) == len(return_cells())
    cell = sorted(source)[0]
    rows = (out / "cells" / cell / names.A_TRIALS_CSV).read_text().splitlines()
    assert rows[0].split(",")[-1] == "return" and len(rows) > 1
