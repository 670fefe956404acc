"""Success estimates and comparisons against BC for a group of agents (one config, one or more seeds).

One seed: the claim is about that trained agent; its interval is Wilson's and it is compared with its
paired BC agent by the paper's z-test and by Boschloo's exact test. Several seeds: the claim is about
the method; the interval is the bootstrap over seeds and initial conditions and the comparison is the
sign-flip test on per-seed paired differences (benchmark.statistics says why).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from benchmark import names
from benchmark import statistics as st

from .record import Record


@dataclass(frozen=True)
class Estimate:
    """A group's success: the rate (mean over seeds) and its 95% interval."""

    cell_ids: tuple[str, ...]
    n_success: int  # summed over seeds (for display only; never tested as one sample)
    n_trials: int
    rate: float
    low: float
    high: float
    seed_rates: tuple[float, ...]

    @property
    def n_seeds(self) -> int:
        return len(self.cell_ids)

    @property
    def interval(self) -> str:
        return "Wilson 95%" if self.n_seeds == 1 else "bootstrap 95% (seeds x ICs)"


@dataclass(frozen=True)
class Versus:
    """A group against the BC agents paired with it (the same seeds, data and trial noise)."""

    agent: st.AgentComparison | None  # one seed
    method: st.MethodComparison | None  # several seeds
    per_seed: tuple[st.AgentComparison, ...] = ()  # several seeds: each seed's agent against its BC

    @property
    def p(self) -> float:
        """The p-value used to decide significance: the exact test (one seed) or sign-flip (seeds)."""
        return self.agent.p_exact if self.agent is not None else self.method.p_value

    @property
    def test(self) -> str:
        return st.EXACT_TEST if self.agent is not None else st.SIGN_FLIP_TEST

    def label(self, p_adjusted: float | None = None) -> str:
        """Stars naming their test: 'z **** / B ***' (one seed); 'sf ns' over a line of each seed's z-test
        stars, 'z/seed **** ***' (several seeds)."""
        p = self.p if p_adjusted is None else p_adjusted
        if self.agent is not None:
            return f"z {self.agent.stars_z} / B {st.stars(p)}"
        return f"sf {st.stars(p)}\nz/seed {' '.join(c.stars_z for c in self.per_seed)}"


def estimate(record: Record, cell_ids: Sequence[str]) -> Estimate:
    """The success estimate of agents that differ only by training seed."""
    cell_ids = tuple(sorted(cell_ids, key=lambda c: (record.seed_of(c), c)))
    outcomes = [record.outcomes(c) for c in cell_ids]
    n_success = int(sum(o.sum() for o in outcomes))
    n_trials = int(sum(o.size for o in outcomes))
    if len(outcomes) == 1:
        low, high = st.wilson_interval(n_success, n_trials)
        rate = n_success / n_trials
    else:
        rate, low, high = st.seed_bootstrap_interval(_stack(outcomes))
    rates = tuple(float(o.mean()) for o in outcomes)
    return Estimate(cell_ids, n_success, n_trials, rate, low, high, rates)


def _stack(outcomes: list[np.ndarray]) -> np.ndarray:
    shapes = {o.shape for o in outcomes}
    if len(shapes) != 1:
        raise ValueError(f"agents of one group were evaluated on different protocols: {sorted(shapes)}")
    return np.stack(outcomes)


def paired_bc(record: Record, cell_id: str) -> str | None:
    """The BC cell the runner paired with this one (tag), if it finished."""
    paired = record.cell(cell_id)[names.T_PAIRED_BC_CELL_ID]
    return paired if paired and paired in set(record.cells[names.T_CELL_ID]) else None


def versus_bc(record: Record, cell_ids: Sequence[str]) -> Versus | None:
    """The group against its paired BC agents; None when no paired BC agent finished."""
    pairs = [(c, paired_bc(record, c)) for c in sorted(cell_ids, key=lambda c: (record.seed_of(c), c))]
    pairs = [(c, b) for c, b in pairs if b is not None]
    if not pairs:
        return None
    if len(pairs) == 1:
        a, b = (record.outcomes(c) for c in pairs[0])
        return Versus(st.compare_agents(int(a.sum()), a.size, int(b.sum()), b.size), None)
    a = _stack([record.outcomes(c) for c, _ in pairs])
    b = _stack([record.outcomes(b) for _, b in pairs])
    per_seed = tuple(st.compare_agents(int(x.sum()), x.size, int(y.sum()), y.size) for x, y in zip(a, b, strict=True))
    return Versus(None, st.compare_methods(a, b), per_seed)
