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

The step (the methods' versions 3 and 4; issue 35) allocates nothing of a layer's size and has its own
backward: a member whose loss gives its own gradient (`Problem.loss_grad`, by hand: the policy's pose loss,
the dynamics model's MSE) writes it into the output's gradient without autograd, and for any other autograd
runs only from the member's loss back to its outputs; `_Stack._backward` then computes
every weight's gradient as grad^T input in one batched product straight into a flat gradient buffer, the
bias's as a row sum and the input's as grad W masked by relu. Every pass of a step (the soft Lipschitz
penalty's moved rows beside the minibatch) is one pass of all its rows. After one flush of the gradient
buffer, `_Adam` is torch's fused Adam kernel over one flat buffer holding every member's parameters, each
capped member projects its own weights (`MLP.project`, views of the stack: a batched matrix-vector product
is no faster here, and as a product of one vector its kernel changes with the stack size), and one flush
covers the parameters and both moments. These are other operations than autograd's and torch.optim.Adam's:
the same training to float rounding (tests/baselines/test_stacked_step.py), other bits (the golden record
holds them).

Why the bits do not depend on the group: a batched matrix product computes each member's product as
the single one (measured on the pinned kernels for every product here), the gradient of a sum reaches
each member's loss with weight exactly 1 (a hand gradient is computed from the member's own output alone), Adam and the subnormal flush act per element, on buffers padded
so that no element falls in a kernel's scalar tail, and the projection acts per member. Each member draws
its minibatches from its own generator exactly as alone. `tests/baselines/test_stacked.py` and test_stacked_step.py train agents alone
and inside mixed groups and require equal weights.

A member whose loss is not finite fails alone: its TrainingError is its result, its slice of the stack
stops counting (no loss, no gradient), and the others train on with unchanged numbers.
"""

from __future__ import annotations

import contextlib
import contextvars
import itertools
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
    inputs: Callable[[torch.Tensor], torch.Tensor | tuple[torch.Tensor, ...]]  # indices -> the input rows
    loss: Callable[[torch.Tensor | tuple[torch.Tensor, ...], torch.Tensor], torch.Tensor]  # (output, indices)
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
    # The network's other passes of a step, as multiples of the minibatch's rows: `inputs` then returns a
    # tuple (the minibatch's rows, then each pass's) and `loss` gets the tuple of their outputs.
    extra_passes: tuple[int, ...] = ()
    # `loss`'s value and its gradient with respect to the output (output, indices) -> (value, gradient of the
    # output's shape, a tuple for several passes), computed by hand: the stack then takes it instead of
    # autograd's backward of `loss` (which stays the definition: the same numbers to float rounding).
    loss_grad: Callable[[torch.Tensor | tuple[torch.Tensor, ...], torch.Tensor],
                        tuple[torch.Tensor, torch.Tensor | tuple[torch.Tensor, ...]]] | None = None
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
        return (tuple(self.net.sizes), self.rows, self.extra_passes, self.steps, self.lr, self.weight_decay)

    @property
    def pass_rows(self) -> tuple[int, ...]:
        """Rows of each pass of the network in a step (the minibatch's first)."""
        return (self.rows, *(self.rows * k for k in self.extra_passes))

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
        # One flat buffer of every parameter followed by Adam's two moments, and one of the gradients: Adam,
        # the flush and the gradient's flush are one pass each, whatever the number of members and layers.
        # Each is padded with zeros (which Adam keeps zero) to a multiple of _ALIGN, so that no element of
        # any member falls in a vectorised kernel's scalar tail, whose arithmetic may differ.
        padded = -(-total // _ALIGN) * _ALIGN
        self.state = torch.zeros(3 * padded)
        self.flat, moments = self.state[:padded], self.state[padded:]
        self.grad = torch.zeros(padded)
        self.weights, self.biases, self.weight_grads, self.bias_grads = [], [], [], []
        offset = 0
        for shape in shapes:
            for out, grads, tail in ((self.weights, self.weight_grads, shape), (self.biases, self.bias_grads, shape[:2])):
                size = math.prod(tail)
                out.append(self.flat[offset:offset + size].view(tail))
                grads.append(self.grad[offset:offset + size].view(tail))
                offset += size
        with torch.no_grad():
            for g, problem in enumerate(problems):
                for layer, (weight, bias) in enumerate(zip(problem.net.weights, problem.net.biases, strict=True)):
                    self.weights[layer][g].copy_(weight)
                    self.biases[layer][g].copy_(bias)
                    # the member's own parameters become views of the stack (its held-out loss and
                    # observers see the trained values as they change)
                    weight.data, bias.data = self.weights[layer][g], self.biases[layer][g]
        self.adam = _Adam(self.flat, self.grad, moments[:padded], moments[padded:], problems[0].lr,
                          problems[0].weight_decay)
        # Every pass of a step is one pass of all its rows (the minibatch's, then each extra pass's): one
        # matrix product per layer and direction, into these buffers (no allocation per step).
        self.bounds = list(itertools.accumulate(problems[0].pass_rows, initial=0))
        rows = self.bounds[-1]
        self.x = torch.zeros(count, rows, sizes[0])
        self.activations = [torch.empty(count, rows, fan_out) for _, fan_out, _ in shapes[:-1]]
        self.input_grads = [torch.empty(count, rows, fan_in) for _, _, fan_in in shapes[1:]]
        self.output = torch.empty(count, rows, sizes[-1])
        self.output_grad = torch.zeros(count, rows, sizes[-1])

    def run(self) -> list[float | BaseException]:
        problems, steps = self.problems, self.problems[0].steps
        results: list[float | BaseException] = [math.nan] * len(problems)
        live = [True] * len(problems)
        streams = [p.batch_indices() for p in problems]
        spans = list(itertools.pairwise(self.bounds))
        every = max(1, steps // HELD_OUT_POINTS)
        try:
            for step in range(steps):
                indices: list[torch.Tensor | None] = [None] * len(problems)
                for g, problem in enumerate(problems):
                    if live[g]:
                        try:
                            indices[g] = next(streams[g])
                            x = problem.inputs(indices[g])
                            for (start, stop), rows in zip(spans, (x,) if len(spans) == 1 else x, strict=True):
                                self.x[g, start:stop].copy_(rows)
                        except Exception as exc:  # noqa: BLE001 - a member's own failure is its result
                            live[g], results[g] = False, exc
                    if not live[g]:
                        self.x[g].zero_()  # a failed member's slice computes on zeros, its gradient zero
                self._forward()
                # each member's gradient with respect to its outputs: by its own loss_grad, or by autograd
                # from its loss to its outputs only; `_backward` is then the stack's own backward, into fixed
                # buffers
                grads: dict[int, torch.Tensor | tuple[torch.Tensor, ...]] = {}
                leaves, total = {}, None
                for g, problem in enumerate(problems):
                    if not live[g]:
                        continue
                    by_hand = problem.loss_grad is not None
                    output = self.output[g] if by_hand else self.output[g].detach().requires_grad_()
                    try:
                        outputs = output if len(spans) == 1 else tuple(output[a:b] for a, b in spans)
                        loss, grad = (problem.loss_grad(outputs, indices[g]) if by_hand
                                      else (problem.loss(outputs, indices[g]), None))
                        value = loss.item()
                    except Exception as exc:  # noqa: BLE001
                        live[g], results[g] = False, exc
                        continue
                    if not math.isfinite(value):
                        live[g], results[g] = False, non_finite(problem.what, value, step + 1, steps, problem.lr)
                        continue
                    results[g] = value
                    if by_hand:
                        grads[g] = grad
                    else:
                        leaves[g] = output
                        total = loss if total is None else total + loss
                if not grads and not leaves:
                    break
                if total is not None:
                    total.backward()
                    grads |= {g: leaf.grad for g, leaf in leaves.items() if leaf.grad is not None}
                for g in range(len(problems)):
                    grad = grads.get(g)
                    if grad is None:
                        self.output_grad[g].zero_()
                    elif isinstance(grad, tuple):  # a hand gradient of several passes: one per pass
                        for (start, stop), part in zip(spans, grad, strict=True):
                            self.output_grad[g, start:stop].copy_(part)
                    else:
                        self.output_grad[g].copy_(grad)
                self._backward()
                self.adam.step()
                for g, problem in enumerate(problems):
                    if live[g] and problem.project:
                        problem.net.project()  # on the member's own weights (views of the stack), one at a time
                flush(self.state)  # the parameters and Adam's moments
                for g, problem in enumerate(problems):
                    if live[g]:
                        notify(problem.observers, problem.what, step + 1, steps, results[g], problem.held_out,
                               every)
        finally:
            self._release()
        return results

    @torch.no_grad()
    def _forward(self) -> None:
        x, outputs = self.x, [*self.activations, self.output]
        for weight, bias, out in zip(self.weights, self.biases, outputs, strict=True):
            x = torch.baddbmm(bias[:, None, :], x, weight.transpose(1, 2), out=out)
            if out is not self.output:
                torch.relu_(x)

    @torch.no_grad()
    def _backward(self) -> None:
        """Every weight's and bias's gradient, into `self.grad`, then flushed (`flush`): weight = grad^T
        input, bias = grad summed over the rows, the input's = grad weight, zero where relu's output is."""
        inputs, grad = [self.x, *self.activations], self.output_grad
        for layer in reversed(range(len(self.weights))):
            torch.bmm(grad.transpose(1, 2), inputs[layer], out=self.weight_grads[layer])
            torch.sum(grad, 1, out=self.bias_grads[layer])
            if layer:
                below = torch.bmm(grad, self.weights[layer], out=self.input_grads[layer - 1])
                grad = torch.ops.aten.threshold_backward.grad_input(below, inputs[layer], 0, grad_input=below)
        flush(self.grad)

    @torch.no_grad()
    def _release(self) -> None:
        """Give every member its own copy of its parameters back (the stack is freed)."""
        for g, problem in enumerate(self.problems):
            for layer, (weight, bias) in enumerate(zip(problem.net.weights, problem.net.biases, strict=True)):
                weight.data, bias.data = self.weights[layer][g].detach().clone(), self.biases[layer][g].detach().clone()


# The parameter buffers' length is a multiple of this (in floats): a whole number of every vector width.
_ALIGN = 64


class _Adam:
    """torch's fused Adam (`torch.optim.Adam(fused=True)`'s kernel: one pass over the parameters, the
    gradient and both moments; betas 0.9 / 0.999, eps 1e-8, L2 weight decay) on one flat parameter tensor,
    without the optimizer's per-step Python machinery; the moments where the caller keeps them (`state`: one
    flush)."""

    beta1, beta2, eps = 0.9, 0.999, 1e-8

    def __init__(self, param: torch.Tensor, grad: torch.Tensor, exp_avg: torch.Tensor, exp_avg_sq: torch.Tensor,
                 lr: float, weight_decay: float):
        self.param, self.grad, self.exp_avg, self.exp_avg_sq = param, grad, exp_avg, exp_avg_sq
        self.lr, self.weight_decay = lr, weight_decay
        self.steps = torch.zeros((), dtype=torch.float32)  # torch counts steps in a float32 tensor

    @torch.no_grad()
    def step(self) -> None:
        self.steps += 1
        torch._fused_adam_([self.param], [self.grad], [self.exp_avg], [self.exp_avg_sq], [], [self.steps],
                           amsgrad=False, lr=self.lr, beta1=self.beta1, beta2=self.beta2,
                           weight_decay=self.weight_decay, eps=self.eps, maximize=False)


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
