"""A sequential comparison of two policies on one task, run through the protocol pair by pair (or a few
pairs at a time) and stopped as soon as the test decides (benchmark.stats.sequential).

The pairs follow `trial_order`: the plan's (initial condition, trial) slots in a seeded random order, the
same for both policies, so pair i is both policies at the same slot (same reset seed, same noise). After
each pair the test sees every outcome so far; the first decision ends the comparison. Pairs of a batch
evaluated past the decision stay in the record, after the stopping point (`Comparison.stopped_at`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

from benchmark.stats.sequential import Decision, SequentialDesign, design_problems, make_test, trial_order
from benchmark.study.protocol import NO_NOISE, Trial, evaluate_slots, plan_shape
from tasks.errors import InputError
from tasks.family import TaskSpec
from tasks.policy import Policy
from tasks.registry import get_task

RECORD_KIND = "ccil_bench.sequential_comparison"
RECORD_SCHEMA = 1


@dataclass(frozen=True)
class Comparison:
    """A finished (decided or budget-spent) comparison: every evaluated pair in order and the decision."""

    task: str
    task_version: int
    eval_seed: int
    noise: tuple[str, float]
    design: SequentialDesign
    policies: tuple[str, str]  # how a and b were named (the command line's A and B)
    trials_a: tuple[Trial, ...]  # in pair order: trials_a[i], trials_b[i] are pair i + 1, same slot
    trials_b: tuple[Trial, ...]
    states: tuple[Decision, ...]  # the test's state after each pair, up to and including the decision
    decision: Decision

    @property
    def stopped_at(self) -> int:
        """Pairs the decision used (the record may hold a few more, evaluated in the same batch)."""
        return self.decision.n_pairs

    def to_dict(self) -> dict[str, Any]:
        """The record (JSON): the design, every pair in order with its state, and the stopping point."""
        pairs = []
        for i, (ta, tb) in enumerate(zip(self.trials_a, self.trials_b, strict=True)):
            row = {"pair": i + 1, "ic": ta.ic, "trial": ta.trial, "a": int(bool(ta.success)),
                   "b": int(bool(tb.success)), "a_steps": ta.steps, "b_steps": tb.steps}
            if i < len(self.states):
                row.update(state=self.states[i].state, statistic=self.states[i].statistic)
            else:
                row.update(state="after_decision")
            pairs.append(row)
        return {"kind": RECORD_KIND, "schema": RECORD_SCHEMA, "task": self.task, "task_version": self.task_version,
                "eval_seed": self.eval_seed, "eval_noise": self.noise[0], "eval_noise_size": self.noise[1],
                "design": dataclasses.asdict(self.design), "policies": {"a": self.policies[0], "b": self.policies[1]},
                "pairs": pairs, "stopped_at": self.stopped_at, "decision": self.decision.to_dict()}


def sequential_design(fields: Mapping[str, Any], where: str = "sequential") -> SequentialDesign:
    """A design from plain fields (a study table, keyword arguments), InputError naming `where`.field."""
    allowed = [f.name for f in dataclasses.fields(SequentialDesign)]
    unknown = [k for k in fields if k not in allowed]
    if unknown:
        raise InputError(f"{where}.{unknown[0]}: unknown field; allowed: {', '.join(allowed)}")
    defaults = {"alternative": "two-sided", "order_seed": 0}
    missing = [k for k in allowed if k not in fields and k not in defaults]
    if missing:
        raise InputError(f"{where}.{missing[0]}: missing; a sequential design needs {', '.join(allowed)}")
    problems = design_problems(SimpleNamespace(**{**defaults, **fields}))
    if problems:
        raise InputError(f"{where}.{problems[0]}")
    return SequentialDesign(**{**defaults, **fields})


def check_task(task: str) -> TaskSpec:
    """The task's spec, if its trials report success (a sequential comparison needs binary outcomes)."""
    from benchmark.stats.scores import get_score_kind

    spec = get_task(task)
    if not get_score_kind(spec.score_kind).binary:
        raise InputError(f"task {spec.name}: scored by {spec.score_kind}; a sequential comparison needs binary "
                         "success (allowed: a task that reports success)")
    return spec


def compare(policy_a: Policy, policy_b: Policy, task: str, design: SequentialDesign, *, eval_seed: int = 0,
            noise: tuple[str, float] = NO_NOISE, batch: int = 1, names: tuple[str, str] = ("a", "b"),
            on_pair: Callable[[int, Trial, Trial, Decision], None] | None = None) -> Comparison:
    """Evaluate a and b pair by pair (`batch` pairs at a time) in the design's trial order until the test
    decides; `on_pair(i, trial_a, trial_b, state)` after each pair (1-based i) up to the decision."""
    spec = check_task(task)
    if batch < 1:
        raise InputError(f"batch {batch}: pairs evaluated at a time must be at least 1")
    test = make_test(design)
    slots = trial_order(*plan_shape(spec), design.max_pairs, design.order_seed)
    trials_a: list[Trial] = []
    trials_b: list[Trial] = []
    states: list[Decision] = []
    while not (states and states[-1].decided) and len(trials_a) < len(slots):
        chunk = slots[len(trials_a):len(trials_a) + batch]
        new_a = evaluate_slots(policy_a, spec.name, eval_seed, chunk, noise)
        new_b = evaluate_slots(policy_b, spec.name, eval_seed, chunk, noise)
        for ta, tb in zip(new_a, new_b, strict=True):
            trials_a.append(ta)
            trials_b.append(tb)
            if states and states[-1].decided:
                continue  # evaluated in the decision's batch: kept in the record, after the stopping point
            state = test.decide([bool(t.success) for t in trials_a], [bool(t.success) for t in trials_b])
            states.append(state)
            if on_pair is not None:
                on_pair(len(trials_a), ta, tb, state)
    return Comparison(spec.name, spec.version, eval_seed, (str(noise[0]), float(noise[1])), design, names,
                      tuple(trials_a), tuple(trials_b), tuple(states), states[-1])
