"""Success estimates and comparisons against BC for a group of agents (one config, one or more seeds).

One seed: the claim is about that trained agent; its interval is Wilson's and it is compared with its
paired BC agent by the paper's z-test and by Boschloo's exact test. Several seeds: the claim is about
the method; the interval is the bootstrap over seeds and initial conditions (descriptive) and the
comparison is the seed t-test on per-seed paired differences, with the sign-flip test beside it
(benchmark.stats.statistics says why). Beside every method comparison, the smallest gain the design could
detect with power 0.8 at the seed variance the record shows (benchmark.stats.power).

A task scored by episode return (`Record.score_kind`) gets the same structure from benchmark.stats.returns:
mean return with a bootstrap interval over episodes (one seed) or seeds and episodes (several), Welch's
t-test per agent, the paired t-test over seeds (sign-flip beside it) per method.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from benchmark import names
from benchmark.stats import power as pw
from benchmark.stats import returns as rs
from benchmark.stats import statistics as st

from .record import Record


@dataclass(frozen=True)
class Estimate:
    """A group's score: the success rate (or mean return, `kind` "return"), mean over seeds, and its 95%
    interval."""

    cell_ids: tuple[str, ...]
    n_success: int  # summed over seeds (for display only; never tested as one sample); 0 for returns
    n_trials: int
    rate: float  # success rate, or mean return
    low: float
    high: float
    seed_rates: tuple[float, ...]  # per seed: success rate, or mean return
    kind: str = "success"

    @property
    def n_seeds(self) -> int:
        return len(self.cell_ids)

    @property
    def interval(self) -> str:
        if self.kind == "return":
            return "bootstrap 95% (episodes)" if self.n_seeds == 1 else "bootstrap 95% (seeds x episodes)"
        return "Wilson 95%" if self.n_seeds == 1 else "bootstrap 95% (seeds x ICs)"


BELOW = "\u2212"  # the minus sign marking a star where the group is below BC


@dataclass(frozen=True)
class Versus:
    """A group against the BC agents paired with it (the same seeds, data and trial noise)."""

    agent: st.AgentComparison | rs.AgentReturnComparison | None  # one seed
    method: st.MethodComparison | None  # several seeds
    per_seed: tuple[st.AgentComparison | rs.AgentReturnComparison, ...] = ()  # each seed's agent against its BC

    @property
    def by_return(self) -> bool:
        first = self.agent if self.agent is not None else (self.per_seed[0] if self.per_seed else None)
        return isinstance(first, rs.AgentReturnComparison)

    @property
    def p(self) -> float:
        """The p-value used to decide significance: the exact test (one seed; Welch's t for returns) or the
        seed t-test (seeds)."""
        if self.agent is not None:
            return self.agent.p if self.by_return else self.agent.p_exact
        return self.method.p_value

    @property
    def test(self) -> str:
        if self.agent is not None:
            return rs.WELCH_TEST if self.by_return else st.EXACT_TEST
        return st.SEED_T_TEST

    def seed_counts(self) -> str:
        """How many seeds' agents their own test (z-test; Welch's t for returns) finds better and worse than
        their BC agent at p < 0.05: 'z/seed 2+ 0- of 5' (docs/results.md's "better / worse" counts)."""
        better, worse = st.better_worse((c.difference, c.p) if isinstance(c, rs.AgentReturnComparison) else (c.z, c.p_z)
                                        for c in self.per_seed)
        return f"{'W' if self.by_return else 'z'}/seed {better}+ {worse}- of {len(self.per_seed)}"

    @property
    def difference(self) -> float:
        """The group's score minus its BC agents' (success rate or mean return): a star's direction."""
        if self.agent is None:
            return self.method.mean_difference
        if self.by_return:
            return self.agent.difference
        return self.agent.success_a / self.agent.trials_a - self.agent.success_b / self.agent.trials_b

    def stars(self, p: float) -> str:
        """The stars of p with the direction of the difference: '+**' above BC, '−**' below (a star alone
        would make a significant loss look like a win); 'ns' has none."""
        mark = st.stars(p)
        if mark == st.NOT_SIGNIFICANT or self.difference == 0:
            return mark
        return ("+" if self.difference > 0 else BELOW) + mark

    def label(self, p_adjusted: float | None = None) -> str:
        """Stars naming their test, with their direction: 'z +**** / B +***' (one seed; 'W −***', Welch's t,
        for returns); 't ns' (the seed t-test) over the per-seed counts, 'z/seed 2+ 0- of 5' (several seeds)."""
        p = self.p if p_adjusted is None else p_adjusted
        if self.agent is not None:
            return f"W {self.stars(p)}" if self.by_return else f"z {self.stars(self.agent.p_z)} / B {self.stars(p)}"
        return f"t {self.stars(p)}\n{self.seed_counts()}"


def _by_return(record: Record, cell_ids: Sequence[str]) -> bool:
    return bool(cell_ids) and record.score_kind(record.cell(cell_ids[0])[names.P_TASK]) == "return"


def estimate(record: Record, cell_ids: Sequence[str]) -> Estimate:
    """The success (or return) estimate of agents that differ only by training seed."""
    cell_ids = tuple(sorted(cell_ids, key=lambda c: (record.seed_of(c), c)))
    if _by_return(record, cell_ids):
        returns = _stack([record.returns(c) for c in cell_ids]).reshape(len(cell_ids), -1)  # [seeds, episodes]
        mean, low, high = rs.agent_interval(returns[0]) if len(cell_ids) == 1 else rs.seed_interval(returns)
        return Estimate(cell_ids, 0, int(returns.size), mean, low, high, tuple(float(r) for r in returns.mean(1)),
                        kind="return")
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


def paired_bc_estimate(record: Record, cell_ids: Sequence[str]) -> Estimate | None:
    """BC with the same data: the estimate of the BC agents paired with these cells (None if none finished)."""
    bc = sorted({b for b in (paired_bc(record, c) for c in cell_ids) if b is not None})
    return estimate(record, bc) if bc else None


def same_seeds(record: Record, groups: Sequence[Sequence[str]]) -> list[list[str]]:
    """Each group of cells cut to the training seeds every group has, so that the points of one figure panel
    (and the BC they are drawn against) average over the same seeds: a config shared with a longer experiment
    (the data ablation's 5 seeds beside a sweep's 3) would otherwise mix seed sets. Unchanged if no seed is
    common to all."""
    seeds = [{record.seed_of(c) for c in g} for g in groups]
    common = set.intersection(*seeds) if seeds else set()
    if not common:
        return [list(g) for g in groups]
    return [[c for c in g if record.seed_of(c) in common] for g in groups]


def versus_bc(record: Record, cell_ids: Sequence[str]) -> Versus | None:
    """The group against its paired BC agents; None when no paired BC agent finished."""
    pairs = [(c, paired_bc(record, c)) for c in sorted(cell_ids, key=lambda c: (record.seed_of(c), c))]
    pairs = [(c, b) for c, b in pairs if b is not None]
    if not pairs:
        return None
    if _by_return(record, [c for c, _ in pairs]):
        a = _stack([record.returns(c) for c, _ in pairs]).reshape(len(pairs), -1)  # [seeds, episodes]
        b = _stack([record.returns(b) for _, b in pairs]).reshape(len(pairs), -1)
        per_seed = tuple(rs.compare_agents(x, y) for x, y in zip(a, b, strict=True))
        if len(pairs) == 1:
            return Versus(per_seed[0], None)
        return Versus(None, rs.compare_methods(a, b), per_seed)
    if len(pairs) == 1:
        a, b = (record.outcomes(c) for c in pairs[0])
        return Versus(st.compare_agents(int(a.sum()), a.size, int(b.sum()), b.size), None)
    a = _stack([record.outcomes(c) for c, _ in pairs])
    b = _stack([record.outcomes(b) for _, b in pairs])
    per_seed = tuple(st.compare_agents(int(x.sum()), x.size, int(y.sum()), y.size) for x, y in zip(a, b, strict=True))
    return Versus(None, st.compare_methods(a, b), per_seed)


@dataclass(frozen=True)
class SeedSpread:
    """The SD of the success probability across training seeds on one task, as the record shows it."""

    sd: float
    dof: int  # 0: not estimable from the record; `sd` is then the planner's assumption

    @property
    def text(self) -> str:
        if self.dof == 0:
            return f"seed SD {self.sd:.2f}, assumed: no config of this task has several seeds"
        return f"seed SD {self.sd:.2f}, estimated from the record with {self.dof} df"


def seed_spread(record: Record, task: str) -> SeedSpread:
    """Pooled over every config of the task trained with several seeds (benchmark.stats.power.seed_sd_estimate)."""
    agents = record.agents[record.agents[names.P_TASK] == task]
    groups, n_trials = [], 0
    for _, g in agents.groupby(["config", names.P_NUM_DEMOS], sort=True):
        outcomes = [record.outcomes(c) for c in sorted(g[names.T_CELL_ID])]
        groups.append([float(o.mean()) for o in outcomes])
        n_trials = max(n_trials, max(o.size for o in outcomes))
    estimate_ = pw.seed_sd_estimate(groups, n_trials) if n_trials else None
    return SeedSpread(*estimate_) if estimate_ is not None else SeedSpread(pw.DEFAULT_SEED_SD, 0)


def detectable_gain(versus: Versus, spread: SeedSpread, n_trials: int) -> float | None:
    """The smallest gain over BC this comparison's design detects with power 0.8 (None: none possible)."""
    m = versus.method
    base = float(np.mean(m.rates_b))
    return pw.detectable_effect(pw.Design(m.n_seeds, n_trials, round(base, 4), round(spread.sd, 4)))
