"""Job functions of the executor tests, in a module every worker can import (Ray pickles functions by
module name: a test module's name is not importable in a Ray worker)."""

from __future__ import annotations

import hashlib
import os

from baselines.numerics import PINNED
from benchmark.execution.executor import scratch_dir


def train_tiny(seed: int) -> dict:
    """A real (tiny) training run through the project's one training loop; its weights written to this
    worker's scratch directory, read back and returned by value."""
    import torch

    from baselines.training import generator, train

    torch.manual_seed(0)
    net = torch.nn.Linear(4, 2)
    with torch.no_grad():
        init = generator(seed, 1)
        for p in net.parameters():
            p.copy_(torch.randn(p.shape, generator=init))
    x = torch.randn(64, 4, generator=generator(seed, 2))
    y = torch.randn(64, 2, generator=generator(seed, 3))
    loss = train(net.parameters(), lambda i: ((net(x[i]) - y[i]) ** 2).mean(), 64, steps=20, batch_size=16,
                 lr=1e-2, weight_decay=0.0, batches=generator(seed, 4), what="contract")
    scratch = scratch_dir()
    path = scratch / f"job{seed}.bin"
    path.write_bytes(b"".join(p.detach().numpy().tobytes() for p in net.parameters()))
    data = path.read_bytes()
    path.unlink()
    return {"seed": seed, "loss": loss, "weights": hashlib.sha256(data).hexdigest(), "pid": os.getpid(),
            "scratch": str(scratch), "threads": torch.get_num_threads(),
            "numerics": {k: os.environ.get(k) for k in PINNED}}


def crash_on_two(x: int) -> int:
    if x == 2:
        os._exit(3)  # a worker dying (segfault, OOM killer, node lost), not an exception
    return x


def read_shared(shared) -> tuple[str, str, bool]:
    """A job that reads a file the driver shared: its digest, where the job found it, its sidecar."""
    path = shared.local_path()
    return hashlib.sha256(path.read_bytes()).hexdigest(), str(path), path.with_name(path.name + ".sha256").exists()
