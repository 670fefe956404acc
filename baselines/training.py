"""The one training loop (Adam, a fixed number of steps, minibatches sampled with replacement) and the
seed streams that make training reproducible bit for bit."""

from __future__ import annotations

import contextlib
import contextvars
import math
from collections.abc import Callable, Iterable, Iterator

import numpy as np
import torch

# Independent random streams derived from one seed, so that adding a stream never shifts another.
STREAM_POLICY_INIT = 1
STREAM_POLICY_BATCHES = 2
STREAM_DYNAMICS_INIT = 3
STREAM_DYNAMICS_BATCHES = 4
STREAM_LABELS = 5


# (what, step, steps, loss): called after every optimizer step of every `train` inside `observe(...)`
Observer = Callable[[str, int, int, float], None]
_OBSERVERS: contextvars.ContextVar[tuple[Observer, ...]] = contextvars.ContextVar("observers", default=())


@contextlib.contextmanager
def observe(observer: Observer) -> Iterator[None]:
    """Watch every training loop run inside the block (progress bars, loss curves), without any method
    passing a callback along: `observer(what, step, steps, loss)` after each step (step counts from 1).
    Observers only read: what is trained and its numbers do not change."""
    token = _OBSERVERS.set((*_OBSERVERS.get(), observer))
    try:
        yield
    finally:
        _OBSERVERS.reset(token)


class TrainingError(RuntimeError):
    """Training failed (the loss became NaN or infinite): no policy is returned."""


def generator(seed: int, stream: int) -> torch.Generator:
    """A torch generator for one stream of one seed."""
    state = np.random.SeedSequence([int(seed), int(stream)]).generate_state(2, dtype=np.uint32)
    return torch.Generator().manual_seed(int(state[0]) << 32 | int(state[1]))


def train(parameters: Iterable[torch.nn.Parameter], loss_of_batch: Callable[[torch.Tensor], torch.Tensor],
          num_examples: int, *, steps: int, batch_size: int, lr: float, weight_decay: float,
          batches: torch.Generator, what: str, after_step: Callable[[], None] | None = None) -> float:
    """Run `steps` Adam steps on `loss_of_batch(indices)`; returns the last loss.

    `after_step` runs after every optimizer step (the Lipschitz projection), then the observers (see
    `observe`). Raises TrainingError as soon as the loss is not finite (a NaN policy is never returned).
    """
    if num_examples < 1:
        raise ValueError(f"{what}: nothing to train on")
    optimizer = torch.optim.Adam(list(parameters), lr=lr, weight_decay=weight_decay)
    observers = _OBSERVERS.get()
    loss_value = math.nan
    for step in range(steps):
        indices = torch.randint(num_examples, (batch_size,), generator=batches)
        loss = loss_of_batch(indices)
        loss_value = loss.item()
        if not math.isfinite(loss_value):
            raise TrainingError(f"{what}: the training loss became {loss_value} at step {step + 1} of {steps}"
                                f" (lr {lr}); no model was produced")
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        if after_step is not None:
            after_step()
        for observer in observers:
            observer(what, step + 1, steps, loss_value)
    return loss_value
