"""The local process pool: every job's result, thread pinning, a crashed worker isolated."""

from __future__ import annotations

import os

from benchmark.executor import LocalPool, WorkerLost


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
