"""Fixtures of the reports tests: a real SQLite MLflow store holding synthetic studies."""

from __future__ import annotations

import pytest
from synthetic_study import paper_like_cells, write_study


@pytest.fixture(scope="session")
def synthetic_store(tmp_path_factory: pytest.TempPathFactory) -> str:
    """Tracking URI of a SQLite store holding the synthetic study (built once per session)."""
    root = tmp_path_factory.mktemp("store")
    uri = f"sqlite:///{root / 'mlflow.db'}"
    write_study(uri, root / "artifacts")
    # A second study the figures cannot support: one data size, no CCIL diagnostics.
    tiny = [{"task": "GraspCube", "method": m, "num_demos": 20, "seed": 0, "cell_kind": "agent"} for m in ("bc", "ccil")]
    write_study(uri, root / "artifacts-tiny", "tiny", cells=tiny, diagnostics=False)
    return uri


@pytest.fixture(scope="session")
def partial_record(tmp_path_factory: pytest.TempPathFactory):
    """A partial export, tests/reports/data/locomotion_authors_partial (10 of its study's 30 cells; no claim has 2 complete
    replicates yet) imported into a fresh store and read back (`reports.record.Record`)."""
    from pathlib import Path

    from benchmark.record.transfer import import_record
    from reports.record import load_record

    uri = f"sqlite:///{tmp_path_factory.mktemp('partial') / 'mlflow.db'}"
    import_record(Path(__file__).resolve().parent / "data" / "locomotion_authors_partial", uri)
    return load_record("locomotion_authors", uri)


@pytest.fixture(scope="session")
def paper_like_record(tmp_path_factory: pytest.TempPathFactory):
    """A record shaped like the paper's (synthetic_study.paper_like_cells), read back (`reports.record.Record`)."""
    from reports.record import load_record

    root = tmp_path_factory.mktemp("paper-like")
    uri = f"sqlite:///{root / 'mlflow.db'}"
    write_study(uri, root / "artifacts", "paper_like", cells=paper_like_cells())
    return load_record("paper_like", uri)
