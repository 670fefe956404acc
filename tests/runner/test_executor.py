"""The local process pool: every job's result, thread pinning, a crashed worker isolated."""

from __future__ import annotations

import os

from benchmark.execution.executor import LocalPool, WorkerLost


def _threads_and_square(x: int) -> tuple[int, int, str]:
    import torch

    return torch.get_num_threads(), x * x, os.environ["OMP_NUM_THREADS"]


def _crash_on_two(x: int) -> int:
    if x == 2:
        os._exit(3)  # a worker dying (segfault, OOM killer), not an exception
    return x


def test_pool_results_thread_pinning_and_a_crashed_worker():
    assert LocalPool(workers=1, cores=2).threads == 2 and LocalPool(workers=3, cores=2).threads == 1
    with LocalPool(workers=2, cores=2) as pool:
        results = dict(pool.map_unordered(_threads_and_square, [1, 2, 3, 4]))
        assert {i: r[1] for i, r in results.items()} == {0: 1, 1: 4, 2: 9, 3: 16}
        assert all(r[0] == 1 and r[2] == "1" for r in results.values())  # 2 cores / 2 workers: 1 thread each
        # A worker dying loses its job (reported as an exception), not the job beside it, nor the pool.
        crashed = dict(pool.map_unordered(_crash_on_two, [1, 2, 3]))
        assert isinstance(crashed[1], WorkerLost) and "exit code 3" in str(crashed[1])
        assert (crashed[0], crashed[2]) == (1, 3)
        assert dict(pool.map_unordered(_crash_on_two, [7])) == {0: 7}


def _processes_of_its_own(x: int) -> list[int]:
    """What a cell granted 2 cores does when it evaluates a robosuite task: a process pool of its own."""
    import concurrent.futures as cf
    import multiprocessing as mp

    with cf.ProcessPoolExecutor(2, mp_context=mp.get_context("spawn")) as pool:
        return list(pool.map(abs, [-x, x]))


def test_a_worker_may_start_processes_of_its_own():
    """A daemonic worker may not (multiprocessing refuses): one worker on 2 cores must evaluate in 2."""
    with LocalPool(workers=1, cores=2) as pool:
        assert dict(pool.map_unordered(_processes_of_its_own, [3])) == {0: [3, 3]}


def _scratch_of_this_worker(_: int) -> str:
    from benchmark.execution.executor import scratch_dir

    (scratch_dir() / "left.bin").write_bytes(b"x")
    return str(scratch_dir())


def test_scratch_directories_do_not_outlive_their_processes(tmp_path, monkeypatch):
    import socket
    import subprocess
    import sys

    monkeypatch.setenv("CCIL_BENCH_SCRATCH", str(tmp_path))
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    host = socket.gethostname()
    orphan = tmp_path / f"ccil-bench-worker-{host}-{int(dead.stdout)}-abc"  # a killed worker's leftovers
    (orphan / "jobs").mkdir(parents=True)
    alive = tmp_path / f"ccil-bench-worker-{host}-{os.getpid()}-abc"  # a running process's: kept
    alive.mkdir()
    other_host = tmp_path / f"ccil-bench-worker-{host}x-{int(dead.stdout)}-abc"  # another node's: kept
    other_host.mkdir()
    with LocalPool(workers=1, cores=1) as pool:
        [(_, made)] = list(pool.map_unordered(_scratch_of_this_worker, [0]))
        assert os.path.isdir(made) and not orphan.exists()
    assert not os.path.exists(made)  # the worker removed its own when the pool stopped it
    assert alive.is_dir() and other_host.is_dir()
