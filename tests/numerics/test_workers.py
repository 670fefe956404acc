"""The pinned numerics reach every worker process the runner starts, before torch computes anything."""

from baselines import numerics
from benchmark.execution.executor import LocalPool


def _worker_numerics(_: int) -> dict[str, str]:
    return numerics.describe()


def test_local_pool_workers_are_pinned():
    with LocalPool(workers=2) as pool:
        results = [result for _, result in pool.map_unordered(_worker_numerics, [0, 1])]
    for described in results:
        assert not isinstance(described, BaseException), described
        assert described["mode"] == "pinned"
        if "avx2" in numerics.cpu_flags():
            assert described["torch_cpu_capability"] == "AVX2"
            assert described["mkl_cbwr"] == numerics.pinned_mkl_branch()
        assert described["torch_threads"] == "1"  # 2 cores // 2 workers
