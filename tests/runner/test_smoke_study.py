"""The shipped `smoke` study end to end, exactly as a user runs it (the CI-sized end-to-end check)."""

from __future__ import annotations

import json

from benchmark import names
from benchmark.record.tracking import StudyRecord, default_tracking_uri
from benchmark.study.design import load_study


# Not marked slow: this is CI's one end-to-end run of a shipped study (issue: runs once, in CI).
def test_smoke_study_runs_end_to_end(smoke_run):
    results, done = smoke_run  # the run itself: the session's fixture (tests/runner/conftest.py)
    study = load_study("smoke")
    runs = StudyRecord(default_tracking_uri(results), "smoke", create=False).finished_cells()
    assert sorted(runs) == sorted(c.cell_id for c in study.cells)
    assert {r.data.params[names.P_METHOD] for r in runs.values()} == {"bc", "noise_bc", "ccil"}
    assert all(r.data.metrics[names.M_N_TRIALS] == 48 for r in runs.values())
    for r in runs.values():  # what made the numbers: the worker's pinned numerics and hardware
        numerics = json.loads(r.data.tags[names.T_NUMERICS])
        assert numerics["mode"] == "pinned" and numerics["cpu"] and numerics["torch_threads"] == "1"
        assert r.data.tags[names.T_PLATFORM] == numerics["platform"]
    assert done.stdout.count("\ndone ") + done.stdout.startswith("done ") == len(study.cells)
