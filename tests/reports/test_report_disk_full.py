"""A report whose store's disk is full: one line, exit 1, no report run left RUNNING, the previous report
kept. A real tmpfs (tests/small_disk.py) holding a real SQLite store."""

from __future__ import annotations

from mlflow.tracking import MlflowClient
from synthetic_study import write_study

from benchmark import names
from benchmark.cli import main
from tests.small_disk import fill, small_disk


def report_runs(uri: str) -> list:
    client = MlflowClient(uri)
    experiment = client.get_experiment_by_name("tiny")
    return client.search_runs([experiment.experiment_id], f"tags.`{names.RUN_KIND}` = '{names.RUN_KIND_REPORT}'",
                              run_view_type=3)  # active and deleted


def test_report_on_a_full_disk(tmp_path, capsys):
    with small_disk(tmp_path / "disk") as disk:
        uri = f"sqlite:///{disk / 'mlflow.db'}"
        cells = [{"task": "GraspCube", "method": m, "num_demos": 20, "seed": 0, "cell_kind": "agent"}
                 for m in ("bc", "ccil")]
        write_study(uri, disk / "artifacts", "tiny", cells=cells, diagnostics=False)
        pdf = tmp_path / "tiny.pdf"  # the PDF on another disk: the store's writes are what fail
        assert main(["report", "tiny", "--tracking-uri", uri, "--out", str(pdf)]) == 0
        [first] = report_runs(uri)
        capsys.readouterr()

        filler = fill(disk)
        assert main(["report", "tiny", "--tracking-uri", uri, "--out", str(pdf)]) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("error: disk full"), err
        filler.unlink()

        runs = {r.info.run_id: r for r in report_runs(uri)}
        assert all(r.info.status != "RUNNING" for r in runs.values()), [r.info.status for r in runs.values()]
        active = [r for r in runs.values() if r.info.lifecycle_stage == "active"]
        assert [r.info.run_id for r in active] == [first.info.run_id]  # the previous report stands
