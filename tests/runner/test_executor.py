"""The local process pool: every job's result, thread pinning, a crashed worker isolated."""

from __future__ import annotations

import os

from benchmark.executor import LocalPool


def _threads_and_square(x: int) -> tuple[int, int, str]:
    import torch

    return torch.get_num_threads(), x * x, os.environ["OMP_NUM_THREADS"]


def _crash_on_two(x: int) -> int:
    if x == 2:
        os._exit(3)  # a worker dying (segfault, OOM killer), not an exception
    return x


def test_pool_returns_every_result_and_pins_threads_to_its_share():
    with LocalPool(workers=2, cores=2) as pool:
        results = dict(pool.map_unordered(_threads_and_square, [1, 2, 3, 4]))
    assert {i: r[1] for i, r in results.items()} == {0: 1, 1: 4, 2: 9, 3: 16}
    assert all(r[0] == 1 and r[2] == "1" for r in results.values())  # 2 cores / 2 workers
    with LocalPool(workers=1, cores=2) as pool:
        ((_, (threads, _, _)),) = list(pool.map_unordered(_threads_and_square, [5]))
    assert threads == 2


def test_a_crashed_worker_loses_its_jobs_not_the_pool():
    with LocalPool(workers=1, cores=1) as pool:
        results = dict(pool.map_unordered(_crash_on_two, [1, 2]))
        assert isinstance(results[1], BaseException)
        again = dict(pool.map_unordered(_crash_on_two, [7]))
    assert again == {0: 7}
