"""A report of a record that is not the whole study says so on its first page (a real store, a real PDF)."""

from __future__ import annotations

from mlflow.tracking import MlflowClient
from pypdf import PdfReader
from synthetic_study import write_study

from benchmark import names
from reports import build_report


def first_page(pdf) -> str:
    return " ".join(PdfReader(pdf).pages[0].extract_text().split())


def test_incomplete_record_said_on_the_first_page(tmp_path):
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    cells = [{"task": "GraspCube", "method": m, "num_demos": 20, "seed": 0, "cell_kind": "agent"} for m in ("bc", "ccil")]
    write_study(uri, tmp_path / "artifacts", "tiny", cells=cells, diagnostics=False)
    complete = build_report("tiny", uri, tmp_path / "complete.pdf")
    assert "INCOMPLETE" not in first_page(complete)

    # What a live `benchmark run` of a 5-cell study file leaves in the store while it works: its parent run.
    client = MlflowClient(uri)
    experiment = client.get_experiment_by_name("tiny").experiment_id
    live = client.create_run(experiment, tags={names.RUN_KIND: names.RUN_KIND_PARENT, names.T_STUDY: "tiny"})
    client.log_param(live.info.run_id, "n_cells", "5")
    text = first_page(build_report("tiny", uri, tmp_path / "live.pdf"))
    assert "INCOMPLETE RECORD" in text and f"parent run {live.info.run_id}) has not ended" in text, text
    assert "Only 2 of the 5 cells of the study file as last run are finished (1 failed, 2 not run yet" in text, text
