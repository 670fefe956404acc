"""Training speed against its floor, at the paper studies' shapes, as ratios measured in one run.

    python -m perf.training_speed [--steps 300] [--repeats 5] [--group 8] [--pin-rounds 4]
                                  [--fits policy,dynamics,soft]

Three fits, one torch thread each: the policy fit (PolicyConfig's defaults on GraspCube's observation and
action widths), the dynamics fit (CCIL's dynamics defaults, the paper's GraspCube K = 27 cap) and the
soft-penalty dynamics fit (the `locomotion_authors` study's authors' configuration on Hopper's shapes:
14 -> 512 -> 512 -> 11, 24130 rows, penalty K 2, weight 5e-4, eps 3e-4, 5 samples, no hard cap). Each by:
- today: a copy of the single-network loop every fit used before the stacked engine (`today_train`
  below: F.linear layers, per-parameter torch.optim.Adam, a flush that allocates; the soft penalty as it
  was then, the unmoved rows a pass of their own), same network, loss and data;
- the engine before (`ENGINE_BEFORE`, read from git: the stacked engine as it was before its own
  fused step; the soft penalty reusing the batch pass), alone and grouped;
- new, alone: `baselines.stacked.train_network` on that one problem (the policy's and the dynamics fit's
  loss with its gradient by hand, `Problem.loss_grad`, as the fits pose it; the soft penalty by autograd);
- new, grouped: `baselines.stacked.train_stack` on `--group` problems of the same shapes (other seeds),
  the time per agent (and the engine before likewise);
- the GEMM floor: the same matrix products (forward, and the weight and input gradients of the
  backward), same shapes, same thread, timed alone into preallocated outputs.
Each runs alternately, `--repeats` times, the median reported (this machine may be shared: the load
average is printed with the results; single timings vary, ratios within one run far less).

Then the price of the numerics pin (baselines.numerics): a minimal torch loop of the policy's shapes in
fresh processes, pinned and `CCIL_BENCH_NUMERICS=native` alternately (`--pin-rounds` each, 0: skipped),
and what a second worker gives: the GEMM loop in 2 processes at once against 1 (throughput ratio; 2.0 = a
full second core). The pin's ratio multiplies every pinned time here: `new alone / floor` is in pinned
kernels, the native floor is `pin ratio` times faster.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import sys
import time
import types
from collections.abc import Callable
from pathlib import Path

import torch

from baselines import stacked
from baselines.ccil import CCILConfig
from baselines.config import PolicyConfig
from baselines.dynamics import SoftLipschitz
from baselines.losses import ActionLoss, squared_error_with_grad
from baselines.mlp_policy import unit_quaternions, unit_quaternions_with_backward
from baselines.networks import MLP
from baselines.numerics import cpu_model, mode, single_threaded
from baselines.training import FLUSH_BELOW, generator

ROWS = 6000  # about GraspCube-100's transitions
PAPER_TASK = "GraspCube"
PAPER_LIPSCHITZ = 27.0  # benchmark/studies/paper.toml, GraspCube's K
SOFT_ROWS, SOFT_SIZES = 24130, [14, 512, 512, 11]  # Hopper-v5 on the CCIL reference data
SOFT = SoftLipschitz(2.0, 5e-4, 3e-4, 5)  # benchmark/studies/locomotion_authors.toml, the authors' CCIL
# The stacked engine before its fused step (baselines/stacked.py at this commit): the comparison "before".
ENGINE_BEFORE = "c918274"


def engine_before() -> types.ModuleType | None:
    """baselines/stacked.py at ENGINE_BEFORE, as a module of its own (None without git or that commit)."""
    root = Path(__file__).resolve().parents[1]
    done = subprocess.run(["git", "show", f"{ENGINE_BEFORE}:baselines/stacked.py"], cwd=root, capture_output=True,
                          text=True)
    if done.returncode != 0:
        return None
    module = types.ModuleType("_engine_before")
    sys.modules[module.__name__] = module  # dataclasses look their module up
    exec(compile(done.stdout, f"{ENGINE_BEFORE}:baselines/stacked.py", "exec"), module.__dict__)
    return module


def _layouts():
    from tasks.registry import get_task

    task = get_task(PAPER_TASK)
    return task.obs_layout, task.act_layout


class Fit:
    """One network's problem at the paper's shapes; `problem()` and `today()` train a fresh copy."""

    def __init__(self, kind: str, seed: int = 0):
        obs_layout, act_layout = _layouts()
        data = torch.Generator().manual_seed(seed)
        self.rows, self.soft = ROWS, None
        if kind == "policy":
            config = PolicyConfig()
            self.sizes = [obs_layout.dim, *config.hidden_sizes, act_layout.dim]
            self.lr, self.weight_decay, self.batch_size, self.lipschitz = (config.lr, config.weight_decay,
                                                                           config.batch_size, math.inf)
            loss_fn = ActionLoss(act_layout, config.position_weight, config.rotation_weight, config.opening_weight)
            self.target = unit_quaternions(torch.randn(ROWS, act_layout.dim, generator=data), act_layout)
            self.loss_of_rows = lambda y, target: loss_fn(unit_quaternions(y, act_layout), target)

            def grad_of_rows(y: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
                predicted, backward = unit_quaternions_with_backward(y, act_layout)
                value, grad = loss_fn.with_grad(predicted, target)
                return value, backward(grad)

            self.grad_of_rows = grad_of_rows
        else:
            config = CCILConfig()
            self.sizes = [obs_layout.dim + act_layout.dim, *config.dynamics_hidden_sizes, obs_layout.dim]
            self.lr, self.weight_decay, self.batch_size = (config.dynamics_lr, config.dynamics_weight_decay,
                                                           config.dynamics_batch_size)
            self.lipschitz = PAPER_LIPSCHITZ
            if kind == "soft":
                self.rows, self.sizes, self.lipschitz, self.soft = SOFT_ROWS, SOFT_SIZES, math.inf, SOFT
            self.target = torch.randn(self.rows, self.sizes[-1], generator=data)
            self.loss_of_rows = lambda y, target: ((y - target) ** 2).sum(-1).mean() / self.sizes[-1]
            self.grad_of_rows = lambda y, target: squared_error_with_grad(y, target, self.sizes[-1])
        self.kind, self.seed = kind, seed
        self.x = torch.randn(self.rows, self.sizes[0], generator=data)

    def net(self) -> MLP:
        return MLP(self.sizes, generator(self.seed, 1), lipschitz=self.lipschitz)

    def problem(self, steps: int, engine: types.ModuleType = stacked):
        """The problem as fit_policy / fit_dynamics pose it (rows gathered by index_select), for `engine`."""
        settings = dict(steps=steps, batch_size=self.batch_size, lr=self.lr, weight_decay=self.weight_decay,
                        batches=generator(self.seed, 2), what=self.kind, project=math.isfinite(self.lipschitz))
        if self.soft is None:
            if engine is stacked:  # the loss's gradient by hand, as fit_policy and fit_dynamics give it
                settings["loss_grad"] = lambda y, i: self.grad_of_rows(y, self.target.index_select(0, i))
            return engine.Problem(self.net(), lambda i: self.x.index_select(0, i),
                                  lambda y, i: self.loss_of_rows(y, self.target.index_select(0, i)), self.rows,
                                  **settings)
        soft, rng, drawn = self.soft, generator(self.seed, 3), []

        def inputs(i: torch.Tensor) -> tuple[torch.Tensor, ...]:
            rows = self.x.index_select(0, i)
            moved, step = soft.draw(rows, rng)
            drawn[:] = [step]
            return rows, moved

        def loss(outputs: tuple[torch.Tensor, ...], i: torch.Tensor) -> torch.Tensor:
            output, moved = outputs
            return self.loss_of_rows(output, self.target.index_select(0, i)) + soft.of_outputs(moved, output, drawn[0])

        return engine.Problem(self.net(), inputs, loss, self.rows, extra_passes=(soft.samples,), **settings)

    def today(self, steps: int, net: MLP | None = None) -> MLP:
        """Today's loop on a fresh network (or `net`), rows gathered by indexing as it did (the soft penalty:
        its unmoved rows a pass of their own, as then)."""
        net = self.net() if net is None else net
        if self.soft is None:
            def loss_of_batch(i: torch.Tensor) -> torch.Tensor:
                return self.loss_of_rows(net(self.x[i]), self.target[i])
        else:
            soft, rng = self.soft, generator(self.seed, 3)

            def loss_of_batch(i: torch.Tensor) -> torch.Tensor:
                rows = self.x[i]
                moved, step = soft.draw(rows, rng)
                rise = torch.linalg.vector_norm(net(moved) - net(rows.repeat_interleave(soft.samples, dim=0)), dim=-1)
                penalty = soft.weight * torch.relu(rise - soft.bound * torch.linalg.vector_norm(step, dim=-1)).mean()
                return self.loss_of_rows(net(rows), self.target[i]) + penalty
        today_train(list(net.parameters()), loss_of_batch, self.rows, steps, self.batch_size, self.lr,
                    self.weight_decay, generator(self.seed, 2), net.project)
        return net

    def floor(self, steps: int) -> Callable[[], None]:
        """The step's matrix products alone: y = x W^T per layer; dW = dy^T x; dx = dy W (not for layer 1),
        on the step's rows (the soft penalty's: the batch and its moved rows, the passes the new engine runs)."""
        b = self.batch_size * (1 + (self.soft.samples if self.soft is not None else 0))
        layers = list(zip(self.sizes[:-1], self.sizes[1:], strict=True))
        ws = [torch.randn(o, i) for i, o in layers]
        xs = [torch.randn(b, i) for i, _ in layers]
        ys = [torch.empty(b, o) for _, o in layers]
        dws = [torch.empty(o, i) for i, o in layers]
        dxs = [torch.empty(b, i) for i, _ in layers]

        def run() -> None:
            for _ in range(steps):
                for k, w in enumerate(ws):
                    torch.mm(xs[k], w.t(), out=ys[k])
                for k in reversed(range(len(ws))):
                    torch.mm(ys[k].t(), xs[k], out=dws[k])
                    if k:
                        torch.mm(ys[k], ws[k], out=dxs[k])
        return run


def today_train(parameters: list[torch.nn.Parameter], loss_of_batch: Callable[[torch.Tensor], torch.Tensor],
                num_examples: int, steps: int, batch_size: int, lr: float, weight_decay: float,
                batches: torch.Generator, after_step: Callable[[], None]) -> float:
    """The loop `baselines.training.train` ran for every fit before the stacked engine (observers and
    held-out losses left out: none here), kept as the baseline."""
    optimizer = torch.optim.Adam(parameters, lr=lr, weight_decay=weight_decay)
    loss_value = math.nan
    for _ in range(steps):
        indices = torch.randint(num_examples, (batch_size,), generator=batches)
        loss = loss_of_batch(indices)
        loss_value = loss.item()
        if not math.isfinite(loss_value):
            raise RuntimeError("the training loss is not finite")
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        _today_flush([p.grad for p in parameters if p.grad is not None])
        optimizer.step()
        after_step()
        _today_flush(parameters, optimizer)
    return loss_value


@torch.no_grad()
def _today_flush(tensors: list[torch.Tensor], optimizer: torch.optim.Optimizer | None = None) -> None:
    tensors = list(tensors)
    for state in optimizer.state.values() if optimizer is not None else ():
        tensors += [v for v in state.values() if isinstance(v, torch.Tensor) and v.is_floating_point() and v.dim()]
    for t in tensors:
        t.masked_fill_(t.abs() < FLUSH_BELOW, 0.0)


def seconds(fn: Callable[[], object]) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def alternate(runs: dict[str, Callable[[], object]], repeats: int) -> dict[str, list[float]]:
    """Seconds of each run in every repeat, the runs alternating within a repeat (after one warm-up each)."""
    for fn in runs.values():
        fn()
    times: dict[str, list[float]] = {name: [] for name in runs}
    for _ in range(repeats):
        for name, fn in runs.items():
            times[name].append(seconds(fn))
    return times


def ratio_range(numerator: list[float], denominator: list[float]) -> tuple[float, float]:
    """The lowest and highest ratio of two runs within one repeat: how far a single repeat's ratio moves."""
    ratios = [a / b for a, b in zip(numerator, denominator, strict=True)]
    return min(ratios), max(ratios)


def measure_fit(kind: str, steps: int, repeats: int, group: int, before: types.ModuleType | None) -> dict[str, float]:
    fits = [Fit(kind, seed) for seed in range(group)]
    grouped = f"grouped x{group} (per agent)"
    runs = {"today": lambda: fits[0].today(steps)}
    if before is not None:
        runs |= {"engine before, alone": lambda: before.train_stack([fits[0].problem(steps, before)]),
                 f"engine before, {grouped}": lambda: before.train_stack([f.problem(steps, before) for f in fits])}
    runs |= {"new alone": lambda: stacked.train_network(fits[0].problem(steps)),
             f"new {grouped}": lambda: stacked.train_stack([f.problem(steps) for f in fits]),
             "GEMM floor": fits[0].floor(steps)}
    with single_threaded():
        times = alternate(runs, repeats)
    return {name: [t / group for t in ts] if grouped in name else ts for name, ts in times.items()}


_MINIMAL = """
import sys, time, torch
import baselines  # pins, unless CCIL_BENCH_NUMERICS=native
torch.set_num_threads(1)
sizes, b, steps, kind = {sizes}, {batch}, {steps}, sys.argv[1]
torch.manual_seed(0)
x, y = torch.randn(6000, sizes[0]), torch.randn(6000, sizes[-1])
if kind == "gemm":
    a, w, out = torch.randn(b, 256), torch.randn(256, 256), torch.empty(b, 256)
    start = time.perf_counter()
    for _ in range(steps * 8):
        torch.mm(a, w, out=out)
else:
    layers = []
    for i, o in zip(sizes[:-1], sizes[1:]):
        layers += [torch.nn.Linear(i, o), torch.nn.ReLU()]
    net = torch.nn.Sequential(*layers[:-1])
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    start = time.perf_counter()
    for _ in range(steps):
        idx = torch.randint(6000, (b,))
        loss = ((net(x[idx]) - y[idx]) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
print(time.perf_counter() - start)
"""


def _child(code: str, kind: str, numerics: str) -> subprocess.Popen:
    env = dict(os.environ, CCIL_BENCH_NUMERICS=numerics)
    for name in ("MKL_CBWR", "ATEN_CPU_CAPABILITY", "MKL_DYNAMIC", "OMP_DYNAMIC"):
        env.pop(name, None)  # a native child must not inherit this process's pins
    return subprocess.Popen([sys.executable, "-c", code, kind], env=env, stdout=subprocess.PIPE, text=True)


def _wait(*children: subprocess.Popen) -> list[float]:
    return [float(child.communicate()[0].split()[-1]) for child in children]


def measure_processes(steps: int, rounds: int) -> dict[str, float]:
    obs_layout, act_layout = _layouts()
    config = PolicyConfig()
    code = _MINIMAL.format(sizes=[obs_layout.dim, *config.hidden_sizes, act_layout.dim], batch=config.batch_size,
                           steps=steps)
    pinned, native, one, two = [], [], [], []
    for _ in range(rounds):
        pinned += _wait(_child(code, "loop", "pinned"))
        native += _wait(_child(code, "loop", "native"))
        one += _wait(_child(code, "gemm", "pinned"))
        two.append(max(_wait(_child(code, "gemm", "pinned"), _child(code, "gemm", "pinned"))))
    return {"minimal loop pinned": statistics.median(pinned), "minimal loop native": statistics.median(native),
            "GEMM loop, 1 process": statistics.median(one), "GEMM loop, 2 processes at once": statistics.median(two),
            "pinned range": (min(pinned), max(pinned)), "native range": (min(native), max(native))}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--group", type=int, default=8, help="agents per stack (grouped()'s default max_stack)")
    parser.add_argument("--pin-rounds", type=int, default=4)
    parser.add_argument("--fits", default="policy,dynamics,soft", help="which fits, of: policy, dynamics, soft")
    args = parser.parse_args(argv)
    print(f"CPU: {cpu_model()}, {os.cpu_count()} cores; numerics {mode()}; torch {torch.__version__}")
    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    before = engine_before()
    if before is None:
        print(f"(no git history with {ENGINE_BEFORE}: the engine before is left out)")
    for kind in [k.strip() for k in args.fits.split(",") if k.strip()]:
        fit = Fit(kind)
        print(f"\n{kind} fit: {' -> '.join(map(str, fit.sizes))}, batch {fit.batch_size}"
              f"{f' + {fit.soft.samples} x {fit.batch_size} moved rows' if fit.soft else ''}, {args.steps} steps, "
              f"K = {fit.lipschitz}, median of {args.repeats}")
        with single_threaded():
            alone, pair = fit.problem(args.steps), [fit.problem(args.steps), Fit(kind, 1).problem(args.steps)]
            stacked.train_network(alone)
            stacked.train_stack(pair)
            same = all(torch.equal(a, b) for a, b in zip(alone.net.parameters(), pair[0].net.parameters(), strict=True))
            drift = max(float((a - b).detach().abs().max()) for a, b in zip(fit.today(args.steps).parameters(),
                                                                    alone.net.parameters(), strict=True))
        print(f"  new: alone and beside another seed the same weights: {same}; against today's loop the weights "
              f"differ by at most {drift:.2g} (other operations, the same training)")
        times = measure_fit(kind, args.steps, args.repeats, args.group, before)
        result = {name: statistics.median(ts) for name, ts in times.items()}
        floor = result["GEMM floor"]
        for name, value in result.items():
            low, high = ratio_range(times[name], times["GEMM floor"])
            print(f"  {name:40s} {value:7.3f} s   {value / floor:5.2f}x floor ({low:.2f}-{high:.2f})   "
                  f"{result['today'] / value:5.2f}x today's throughput"
                  + (f"   {result[name.replace('new', 'engine before,')] / value:5.2f}x the engine before's"
                     if name.startswith("new") and before is not None else ""))
        print("  (x floor: the ratio of the medians; in brackets the lowest and highest ratio within one repeat)")
    if args.pin_rounds < 1:
        print(f"load average after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
        return 0
    print(f"\nprocesses (policy shapes, {args.steps} steps, {args.pin_rounds} rounds, median):")
    proc = measure_processes(args.steps, args.pin_rounds)
    for name in ("minimal loop pinned", "minimal loop native", "GEMM loop, 1 process", "GEMM loop, 2 processes at once"):
        print(f"  {name:32s} {proc[name]:7.3f} s")
    print(f"  the pin's price: pinned / native = {proc['minimal loop pinned'] / proc['minimal loop native']:.2f}x "
          f"(pinned {proc['pinned range'][0]:.2f}-{proc['pinned range'][1]:.2f} s, "
          f"native {proc['native range'][0]:.2f}-{proc['native range'][1]:.2f} s)")
    print(f"  a second worker: {2 * proc['GEMM loop, 1 process'] / proc['GEMM loop, 2 processes at once']:.2f}x "
          "the throughput of one (2.00 = a full second core)")
    print(f"load average after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
