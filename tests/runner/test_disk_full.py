"""A disk that fills up during a run: one clear line, exit 1, no run left RUNNING, the store intact.
A real tmpfs (tests/small_disk.py), a real `benchmark run` process, a real SQLite store."""

from __future__ import annotations

import sqlite3
import time

from benchmark import names
from tests.runner.conftest import results_with_dataset, write_study
from tests.runner.test_processes import NOVIDEO, runs_by_status, start_run
from tests.small_disk import fill, small_disk


def test_disk_full_during_a_run(tmp_path, small_dataset):
    study = write_study(tmp_path, NOVIDEO, "micro.toml")
    with small_disk(tmp_path / "disk") as disk:
        results = results_with_dataset(disk / "results", small_dataset)
        proc = start_run(study, results)
        deadline, lines = time.monotonic() + 300, []
        for line in proc.stdout:  # once the shared model is cached, the next cells fill the disk
            lines.append(line)
            if "dynamics GraspCube ccil demos=3 seed=0: computed" in line or time.monotonic() > deadline:
                break
        assert any(": computed" in line for line in lines), "".join(lines)
        filler = fill(disk)
        out, err = proc.communicate(timeout=300)
        assert proc.returncode == 1, "".join(lines) + out + err
        last = err.strip().splitlines()[-1]
        assert last.startswith("error: disk full") and "closed as KILLED" in last, err
        assert "autoflush" not in last, err  # the cause, not SQLAlchemy's hint that precedes it
        assert "Traceback" not in err, err
        filler.unlink()

        runs = runs_by_status(results)
        assert "RUNNING" not in runs, {k: len(v) for k, v in runs.items()}
        parents = [r for r in runs["KILLED"] if r.data.tags.get(names.RUN_KIND) == names.RUN_KIND_PARENT]
        assert len(parents) == 1
        with sqlite3.connect(results / "mlflow.db") as db:
            assert db.execute("pragma integrity_check").fetchone() == ("ok",)
