"""Every registered executor runs the same jobs to the same results, each worker in its own scratch
directory, everything returned by value (nothing passes through a disk shared with the driver)."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import pytest

from benchmark.execution.executor import EXECUTORS, Executor, LocalPool, SerialExecutor, make_executor
from tasks.errors import InputError
from tests.runner.executor_jobs import crash_on_two, read_shared, train_tiny

JOBS = list(range(6))
pytestmark = pytest.mark.xdist_group("ray")  # one Ray user at a time (tests/conftest.py)


def executor(name: str, request: pytest.FixtureRequest) -> Executor:
    if name == "ray":
        request.getfixturevalue("ray_session")
    return make_executor(name, workers=1 if name == "serial" else 2)


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> dict[int, dict]:
    with SerialExecutor() as serial:
        return dict(serial.map_unordered(train_tiny, JOBS))


@pytest.mark.parametrize("name", list(EXECUTORS))
def test_same_jobs_same_results_own_scratch(name, request, reference, tmp_path, monkeypatch):
    monkeypatch.setenv("CCIL_BENCH_SCRATCH", str(tmp_path / "scratch"))
    with executor(name, request) as ex:
        results = dict(ex.map_unordered(train_tiny, JOBS))
        assert sorted(results) == JOBS
        for i, r in results.items():
            assert not isinstance(r, BaseException), r
            assert (r["seed"], r["loss"], r["weights"]) == (i, reference[i]["loss"], reference[i]["weights"])
        # the pinned numeric settings in every worker, set before it imported torch
        from baselines.numerics import PINNED

        assert all(r["numerics"] == PINNED for r in results.values())
        # one scratch directory per worker process, never two processes in one
        scratch_of = {r["pid"]: r["scratch"] for r in results.values()}
        assert len(set(scratch_of.values())) == len(scratch_of)
        assert all(Path(s).parent == tmp_path / "scratch" for s in scratch_of.values())
        if name != "serial":
            assert os.getpid() not in scratch_of and all(r["threads"] == 1 for r in results.values())
        assert dict(ex.map_unordered(train_tiny, [])) == {}
        # a driver's file (and its digest sidecar) handed to jobs: the same bytes in every worker
        data = tmp_path / "driver" / "data.bin"
        data.parent.mkdir()
        data.write_bytes(os.urandom(100_000))
        data.with_name("data.bin.sha256").write_text("x")
        shared = ex.share(data, [data.with_name("data.bin.sha256")])
        read = dict(ex.map_unordered(read_shared, [shared] * 3))
        assert {r[0] for r in read.values()} == {hashlib.sha256(data.read_bytes()).hexdigest()}
        assert all(r[2] for r in read.values())
        if name == "ray":  # nothing through the driver's disk: each worker reads its own copy
            assert all(Path(r[1]).is_relative_to(tmp_path / "scratch") for r in read.values())


def test_a_dead_ray_worker_loses_only_its_job(ray_session):  # the local pool's: tests/runner/test_executor.py
    with make_executor("ray", workers=2) as ex:
        results = dict(ex.map_unordered(crash_on_two, [1, 2, 3]))
        assert isinstance(results[1], ray_session.exceptions.RayError)
        assert (results[0], results[2]) == (1, 3)
        assert dict(ex.map_unordered(crash_on_two, [7])) == {0: 7}  # and the executor still works


def test_registry_and_options():
    assert isinstance(make_executor("local", workers=2), LocalPool)
    with pytest.raises(InputError, match="allowed: local, ray, serial"):
        make_executor("dask")
    with pytest.raises(InputError, match="--address"):
        make_executor("local", address="auto")
    with pytest.raises(InputError, match="allowed: 1"):
        make_executor("serial", workers=2)
    from benchmark.execution.executor_ray import check_address

    for bad in ("", "http://x:1", "host", "a b:1"):
        with pytest.raises(InputError, match="--address"):
            check_address(bad)
    assert [check_address(a) for a in ("auto", "10.0.0.1:6379", "ray://head:10001")]
