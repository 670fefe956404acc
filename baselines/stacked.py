"""Networks trained as stacks: the training loop of every MLP fitted here (a policy, a dynamics model),
alone or together with others of the same shapes, with the same bits either way.

A `Problem` is one network's training: its MLP, the inputs of a minibatch (`inputs(indices)`) and the
loss of the network's output on them (`loss(output, indices)`), its own generator, steps and optimizer
settings. `train_network(problem)` trains it; inside `grouped()` it instead waits until every other
member of the group (each in its own thread) has submitted its problem or finished, and the problems
that can be trained together (`Problem.key`: layer sizes, minibatch rows, steps, lr, weight decay) are
trained as one stack: every layer's weights of G networks as one [G, out, in] tensor, the forward pass
one `torch.baddbmm` per layer, one backward of the sum of the members' losses, one Adam step over one
flat buffer holding every member's parameters.

Why the bits do not depend on the group: a batched matrix product computes each member's product as
the single one (measured on the pinned kernels: outputs and gradients identical to `F.linear` on the
member alone), the gradient of a sum reaches each member's loss with weight exactly 1, and Adam, the
subnormal flush and the Lipschitz projection act per element or per member. Each member draws its
minibatches from its own generator exactly as alone. `tests/baselines/test_stacked.py` trains agents
alone and inside mixed groups and requires equal weights; the golden record holds the numbers to the
loop this replaced.

A member whose loss is not finite fails alone: its TrainingError is its result, its slice of the stack
stops counting (no loss, no gradient), and the others train on with unchanged numbers.
"""

from __future__ import annotations

import contextlib
import contextvars
import math
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import torch

from baselines.networks import MLP
from baselines.numerics import single_threaded
from baselines.training import (
    _OBSERVERS,
    HELD_OUT_POINTS,
    Observer,
    batch_indices,
    epoch_batches,
    flush,
    non_finite,
    notify,
)


@dataclass(eq=False)
class Problem:
    """One network's training (see the module docstring); `project`: apply `net.project()` after each step."""

    net: MLP
    inputs: Callable[[torch.Tensor], torch.Tensor]  # minibatch indices -> the network's input rows
    loss: Callable[[torch.Tensor, torch.Tensor], torch.Tensor]  # (network output, indices) -> loss
    num_examples: int
    steps: int
    batch_size: int
    lr: float
    weight_decay: float
    batches: torch.Generator
    what: str
    epochs: int = 0
    held_out: Callable[[], float] | None = None
    project: bool = False
    observers: tuple[Observer, ...] = field(default_factory=lambda: _OBSERVERS.get())

    def __post_init__(self) -> None:
        if self.num_examples < 1:
            raise ValueError(f"{self.what}: nothing to train on")
        if self.epochs > 0:
            self.steps = self.epochs * epoch_batches(self.num_examples, self.batch_size)

    @property
    def rows(self) -> int:
        """Rows of each minibatch."""
        return min(self.batch_size, self.num_examples) if self.epochs > 0 else self.batch_size

    @property
    def key(self) -> tuple:
        """Problems with equal keys can be trained as one stack."""
        return (tuple(self.net.sizes), self.rows, self.steps, self.lr, self.weight_decay)

    def batch_indices(self) -> Iterator[torch.Tensor]:
        return batch_indices(self.num_examples, self.batch_size, self.steps, self.epochs, self.batches)


def train_network(problem: Problem) -> float:
    """Train `problem.net` in place; returns the last loss. Raises TrainingError as soon as the loss is
    not finite. Inside `grouped()`, trained together with the group's other problems of the same key."""
    group = _GROUP.get()
    result = group.submit(problem) if group is not None else train_stack([problem])[0]
    if isinstance(result, BaseException):
        raise result
    return result


def train_stack(problems: list[Problem]) -> list[float | BaseException]:
    """Train problems of one key as one stack; each one's last loss, or the exception it failed with."""
    if len({p.key for p in problems}) != 1:
        raise ValueError(f"problems of different shapes or schedules cannot be stacked: {[p.key for p in problems]}")
    with single_threaded():  # the numbers may not depend on the thread count (baselines.numerics)
        return _Stack(problems).run()


class _Stack:
    def __init__(self, problems: list[Problem]):
        self.problems = problems
        count, sizes = len(problems), problems[0].net.sizes
        shapes = [(count, fan_out, fan_in) for fan_in, fan_out in zip(sizes[:-1], sizes[1:], strict=True)]
        total = sum(math.prod(s) + s[0] * s[1] for s in shapes)
        # One flat buffer of every parameter (and one of their gradients): Adam, the flush and zeroing the
        # gradients are one operation each, whatever the number of members and layers.
        self.flat, self.grad = torch.empty(total), torch.zeros(total)
        self.weights, self.biases = [], []
        offset = 0
        for shape in shapes:
            for out, tail in ((self.weights, shape), (self.biases, shape[:2])):
                size = math.prod(tail)
                leaf = self.flat[offset:offset + size].view(tail).requires_grad_()
                leaf.grad = self.grad[offset:offset + size].view(tail)
                out.append(leaf)
                offset += size
        with torch.no_grad():
            for g, problem in enumerate(problems):
                for layer, (weight, bias) in enumerate(zip(problem.net.weights, problem.net.biases, strict=True)):
                    self.weights[layer][g].copy_(weight)
                    self.biases[layer][g].copy_(bias)
                    # the member's own parameters become views of the stack (its projection, held-out
                    # loss and observers see the trained values as they change)
                    weight.data, bias.data = self.weights[layer][g], self.biases[layer][g]
        # torch's default Adam (one tensor: one pass per operation); fused=True is not bit-identical to it
        # (measured: weight decay 0 differs in the last bit after some 20 steps)
        self.optimizer = torch.optim.Adam([self.flat], lr=problems[0].lr, weight_decay=problems[0].weight_decay,
                                          foreach=False)
        self.flat.grad = self.grad

    def run(self) -> list[float | BaseException]:
        problems, steps = self.problems, self.problems[0].steps
        results: list[float | BaseException] = [math.nan] * len(problems)
        live = [True] * len(problems)
        streams = [p.batch_indices() for p in problems]
        rows, width = problems[0].rows, problems[0].net.sizes[0]
        every = max(1, steps // HELD_OUT_POINTS)
        idle = torch.zeros(rows, width)  # a failed member's input rows
        try:
            for step in range(steps):
                indices: list[torch.Tensor | None] = [None] * len(problems)
                inputs = []
                for g, problem in enumerate(problems):
                    x = idle
                    if live[g]:
                        try:
                            indices[g] = next(streams[g])
                            x = problem.inputs(indices[g])
                        except Exception as exc:  # noqa: BLE001 - a member's own failure is its result
                            live[g], results[g] = False, exc
                            x = idle
                    inputs.append(x)
                output = self._forward(inputs[0][None] if len(inputs) == 1 else torch.stack(inputs))
                total = None
                for g, problem in enumerate(problems):
                    if not live[g]:
                        continue
                    try:
                        loss = problem.loss(output[g], indices[g])
                        value = loss.item()
                    except Exception as exc:  # noqa: BLE001
                        live[g], results[g] = False, exc
                        continue
                    if not math.isfinite(value):
                        live[g], results[g] = False, non_finite(problem.what, value, step + 1, steps, problem.lr)
                        continue
                    results[g] = value
                    total = loss if total is None else total + loss
                if total is None:
                    break
                self.grad.zero_()
                total.backward()
                flush(self.grad)
                self.optimizer.step()
                for g, problem in enumerate(problems):
                    if live[g] and problem.project:
                        problem.net.project()
                flush(self.flat)
                for moment in self.optimizer.state[self.flat].values():
                    if moment.dim():
                        flush(moment)
                for g, problem in enumerate(problems):
                    if live[g]:
                        notify(problem.observers, problem.what, step + 1, steps, results[g], problem.held_out,
                               every)
        finally:
            self._release()
        return results

    def _forward(self, x: torch.Tensor) -> torch.Tensor:
        last = len(self.weights) - 1
        for layer, (weight, bias) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = torch.baddbmm(bias[:, None, :], x, weight.transpose(1, 2))
            if layer < last:
                x = torch.relu_(x)  # in place: baddbmm's backward needs its inputs, not its output
        return x

    @torch.no_grad()
    def _release(self) -> None:
        """Give every member its own copy of its parameters back (the stack is freed)."""
        for g, problem in enumerate(self.problems):
            for layer, (weight, bias) in enumerate(zip(problem.net.weights, problem.net.biases, strict=True)):
                weight.data, bias.data = self.weights[layer][g].detach().clone(), self.biases[layer][g].detach().clone()


_GROUP: contextvars.ContextVar[_Rendezvous | None] = contextvars.ContextVar("stack_group", default=None)


class _Rendezvous:
    """Where the members of a group (one thread each) meet: when every running member waits in
    `submit`, the waiting problems are trained, one stack per key, by the thread that arrived last."""

    def __init__(self, max_stack: int):
        self.max_stack = max_stack
        self.condition = threading.Condition()
        self.running = 0  # members whose thread has not finished
        self.waiting: dict[int, Problem] = {}
        self.results: dict[int, float | BaseException] = {}
        self.tickets = 0
        self.open = True  # members are still being started: nobody trains yet
        self.stacks: list[int] = []

    def close(self) -> None:
        with self.condition:
            self.open = False
            self._train_if_all_wait()

    def join(self) -> None:
        with self.condition:
            self.running += 1

    def leave(self) -> None:
        with self.condition:
            self.running -= 1
            self._train_if_all_wait()

    def submit(self, problem: Problem) -> float | BaseException:
        with self.condition:
            ticket = self.tickets
            self.tickets += 1
            self.waiting[ticket] = problem
            self._train_if_all_wait()
            while ticket not in self.results:
                self.condition.wait()
            return self.results.pop(ticket)

    def _train_if_all_wait(self) -> None:
        # called with the lock held; training under it is fine: every other member is waiting anyway
        if self.open or not self.waiting or len(self.waiting) < self.running:
            return
        waiting, self.waiting = self.waiting, {}
        by_key: dict[tuple, list[int]] = {}
        for ticket, problem in waiting.items():
            by_key.setdefault(problem.key, []).append(ticket)
        for tickets in by_key.values():
            for start in range(0, len(tickets), self.max_stack):
                chunk = tickets[start:start + self.max_stack]
                self.stacks.append(len(chunk))
                try:
                    results = train_stack([waiting[t] for t in chunk])
                except Exception as exc:  # noqa: BLE001 - the stack itself failed: each of its members did
                    results = [exc] * len(chunk)
                self.results.update(zip(chunk, results, strict=True))
        self.condition.notify_all()


class Group:
    """The handle `grouped()` yields: `start(fn)` runs `fn()` in a new thread as a member of the group;
    `stacks` lists the size of every stack trained so far (1: a problem that found no partner)."""

    def __init__(self, rendezvous: _Rendezvous):
        self._rendezvous = rendezvous
        self._threads: list[threading.Thread] = []

    @property
    def stacks(self) -> list[int]:
        return list(self._rendezvous.stacks)

    def start(self, fn: Callable[[], object]) -> threading.Thread:
        context = contextvars.copy_context()
        context.run(_GROUP.set, self._rendezvous)
        self._rendezvous.join()
        thread = threading.Thread(target=context.run, args=(self._member, fn), daemon=True)
        self._threads.append(thread)
        thread.start()
        return thread

    def _member(self, fn: Callable[[], object]) -> None:
        try:
            fn()
        finally:
            self._rendezvous.leave()

    def _wait(self) -> None:
        self._rendezvous.close()
        for thread in self._threads:
            thread.join()


@contextlib.contextmanager
def grouped(max_stack: int = 8) -> Iterator[Group]:
    """Train the networks of several independent computations together, at most `max_stack` per stack:
    `group.start(fn)` runs `fn()` in a new thread as a member (its `train_network` calls meet the
    others'); the block waits for every member's thread to end. An exception of `fn` ends its thread
    only (catch it in `fn`). The numbers are those of each `fn` run alone (see the module docstring)."""
    group = Group(_Rendezvous(max_stack))
    with single_threaded():  # set once for all members: their own nested settings then restore 1 thread
        try:
            yield group
        finally:
            group._wait()
