import pytest
import torch


@pytest.fixture(autouse=True)
def one_torch_thread():
    """Single-threaded by default: on a shared 2-core machine an oversubscribed OpenMP pool is many times
    slower. test_determinism sets 1 and 2 threads itself."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
