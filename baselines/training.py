"""The one training loop (Adam; a fixed number of steps of minibatches sampled with replacement, or a
number of epochs, each a shuffled pass of full minibatches without replacement) and the seed streams that
make training reproducible bit for bit."""

from __future__ import annotations

import contextlib
import contextvars
import math
from collections.abc import Callable, Iterable, Iterator

import numpy as np
import torch

from baselines.numerics import single_threaded

# Independent random streams derived from one seed, so that adding a stream never shifts another.
STREAM_POLICY_INIT = 1
STREAM_POLICY_BATCHES = 2
STREAM_DYNAMICS_INIT = 3
STREAM_DYNAMICS_BATCHES = 4
STREAM_LABELS = 5
STREAM_DYNAMICS_PENALTY = 6  # the soft Lipschitz penalty's input perturbations
STREAM_HOLDOUT = 7  # which demos a policy holds out (holdout_fraction)

# A held-out loss is computed at about this many evenly spaced steps of a loop (and its last one): the
# points of the record's loss curves (benchmark.study.progress.CURVE_POINTS), without an evaluation every step.
HELD_OUT_POINTS = 100

# Magnitudes below this are set to zero after every step: far below anything that changes a float32 result
# of the standardised networks, and far enough above float32's smallest normal (1.2e-38) that products of
# such numbers with O(1) activations do not become subnormal either.
FLUSH_BELOW = 1e-30


# (what, step, steps, loss): called after every optimizer step of every `train` inside `observe(...)`.
# An observer that also has a method `held_out(what, step, loss)` gets the held-out loss at its points.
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


def epoch_batches(num_examples: int, batch_size: int) -> int:
    """Minibatches per epoch: floor(n / batch_size) full ones, the remainder left out of that epoch
    (d3rlpy's RoundIterator, the CCIL reference's `fit_model`); one batch of all n if n < batch_size."""
    return max(1, num_examples // batch_size)


def schedule_steps(num_examples: int, batch_size: int, steps: int, epochs: int) -> int:
    """The optimizer steps of a schedule: `steps`, or with `epochs` > 0 that many epochs."""
    return epochs * epoch_batches(num_examples, batch_size) if epochs > 0 else steps


def train(parameters: Iterable[torch.nn.Parameter], loss_of_batch: Callable[[torch.Tensor], torch.Tensor],
          num_examples: int, *, steps: int, batch_size: int, lr: float, weight_decay: float,
          batches: torch.Generator, what: str, after_step: Callable[[], None] | None = None,
          epochs: int = 0, held_out: Callable[[], float] | None = None) -> float:
    """Run `steps` Adam steps on `loss_of_batch(indices)`; returns the last loss. With `epochs` > 0
    instead: `epochs` passes, each over a fresh permutation of the examples in `epoch_batches` full
    minibatches (without replacement within an epoch); `steps` is then unused.

    `after_step` runs after every optimizer step (the Lipschitz projection); near-subnormal weights,
    gradients and Adam moments are set to zero (see `flush_subnormals`); then the observers run (see
    `observe`). `held_out()` (the loss on held-out data, no gradient) is computed every
    steps // HELD_OUT_POINTS steps and at the last, and passed to the observers' `held_out`.
    Raises TrainingError as soon as the loss is not finite (a NaN policy is never returned).
    """
    if num_examples < 1:
        raise ValueError(f"{what}: nothing to train on")
    parameters = list(parameters)
    optimizer = torch.optim.Adam(parameters, lr=lr, weight_decay=weight_decay)
    observers = _OBSERVERS.get()
    with single_threaded():  # the numbers may not depend on the thread count (baselines.numerics)
        steps = schedule_steps(num_examples, batch_size, steps, epochs)
        indices = batch_indices(num_examples, batch_size, steps, epochs, batches)
        return _train_loop(parameters, optimizer, observers, loss_of_batch, indices, steps, lr, what, after_step,
                           held_out)


def batch_indices(num_examples: int, batch_size: int, steps: int, epochs: int,
                  batches: torch.Generator) -> Iterator[torch.Tensor]:
    """Each step's minibatch indices, drawn lazily just before its step (a loss that draws from the same
    generator, NoiseBC's noise, interleaves with them): `steps` batches sampled with replacement, or with
    `epochs` > 0 that many shuffled passes (`_epoch_indices`)."""
    if epochs > 0:
        return _epoch_indices(num_examples, batch_size, epochs, batches)
    return (torch.randint(num_examples, (batch_size,), generator=batches) for _ in range(steps))


def non_finite(what: str, value: float, step: int, steps: int, lr: float) -> TrainingError:
    """The error of a loop whose loss became `value` (NaN or infinite) at `step` (from 1)."""
    return TrainingError(f"{what}: the training loss became {value} at step {step} of {steps} (lr {lr}); "
                         "no model was produced")


def notify(observers: tuple, what: str, step: int, steps: int, loss: float,
           held_out: Callable[[], float] | None, every: int) -> None:
    """Tell the observers about step `step` (from 1), and at the held-out points its held-out loss."""
    for observer in observers:
        observer(what, step, steps, loss)
    if held_out is not None and (step % every == 0 or step == steps):
        value = held_out()
        for observer in observers:
            if hasattr(observer, "held_out"):
                observer.held_out(what, step, value)


def _epoch_indices(num_examples: int, batch_size: int, epochs: int, batches: torch.Generator) -> Iterator[torch.Tensor]:
    size = min(batch_size, num_examples)
    for _ in range(epochs):
        order = torch.randperm(num_examples, generator=batches)
        for b in range(epoch_batches(num_examples, batch_size)):
            yield order[b * size:(b + 1) * size]


def _train_loop(parameters: list[torch.nn.Parameter], optimizer: torch.optim.Optimizer, observers: tuple,
                loss_of_batch: Callable[[torch.Tensor], torch.Tensor], batch_indices: Iterable[torch.Tensor],
                steps: int, lr: float, what: str, after_step: Callable[[], None] | None,
                held_out: Callable[[], float] | None = None) -> float:
    loss_value = math.nan
    every = max(1, steps // HELD_OUT_POINTS)
    # The minibatch indices are drawn lazily, each just before its step: a loss that draws from the same
    # generator (NoiseBC's noise) interleaves with them exactly as before.
    for step, indices in enumerate(batch_indices):
        loss = loss_of_batch(indices)
        loss_value = loss.item()
        if not math.isfinite(loss_value):
            raise non_finite(what, loss_value, step + 1, steps, lr)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        flush_subnormals([p.grad for p in parameters if p.grad is not None])
        optimizer.step()
        if after_step is not None:
            after_step()
        flush_subnormals(parameters, optimizer)
        notify(observers, what, step + 1, steps, loss_value, held_out, every)
    return loss_value


@torch.no_grad()
def flush_subnormals(tensors: list[torch.Tensor], optimizer: torch.optim.Optimizer | None = None) -> None:
    """Zero the near-subnormal floats (< FLUSH_BELOW) among `tensors` and the optimiser's moments.

    A tight Lipschitz cap shrinks weights, and Adam's squared moments of small gradients, below float32's
    smallest normal number; x86 CPUs compute on subnormals about 15x slower (measured: K = 0.5 fitted in
    79.7 s instead of 5.2 s). Flushing them here, rather than by the CPU's FTZ/DAZ modes, keeps every other
    computation of the process (MuJoCo's among them) IEEE-exact and the result independent of threads.
    """
    tensors = list(tensors)
    for state in optimizer.state.values() if optimizer is not None else ():
        tensors += [v for v in state.values() if isinstance(v, torch.Tensor) and v.is_floating_point() and v.dim()]
    for t in tensors:
        flush(t)


# The largest float32 below float32(FLUSH_BELOW): hardshrink zeroes |x| <= this, i.e. exactly |x| < FLUSH_BELOW.
_SHRINK = float(np.nextafter(np.float32(FLUSH_BELOW), np.float32(0)))


@torch.no_grad()
def flush(t: torch.Tensor, out: torch.Tensor | None = None) -> None:
    """`t.masked_fill_(t.abs() < FLUSH_BELOW, 0.0)` in one pass and no allocation (measured 25x faster): the
    same bits, NaN and infinities kept, -0.0 made +0.0 (hardshrink's kernel: 0 where -l <= x <= l). With
    `out`: the flushed values of `t` written there instead (a copy and the flush in one pass)."""
    torch.hardshrink(t, _SHRINK, out=t if out is None else out)
