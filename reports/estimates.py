"""Success estimates and comparisons against BC for a group of agents (one config, one or more seeds).

One seed: the claim is about that trained agent; its interval is Wilson's and it is compared with its
paired BC agent by the paper's z-test and by Boschloo's exact test. Several seeds: the claim is about
the method; the interval is the bootstrap over seeds and initial conditions (descriptive) and the
comparison is the seed t-test on per-seed paired differences, with the sign-flip test beside it
(benchmark.stats.statistics says why). Beside every method comparison, the smallest gain the design could
detect with power 0.8 at the seed variance the record shows (benchmark.stats.power).

The task's score kind (`Record.scores`, benchmark.stats.scores) supplies the estimate and the tests: a task
scored by episode return gets the same structure, mean return with a bootstrap interval over episodes (one
seed) or seeds and episodes (several), Welch's t-test per agent, the paired t-test over seeds (sign-flip
beside it) per method.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from benchmark import names
from benchmark.stats import power as pw
from benchmark.stats import statistics as st
from benchmark.stats.scores import ScoreKind, get_score_kind, kind_of_comparison, stack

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
    kind: str = "success"  # the score kind's name (benchmark.stats.scores)

    @property
    def n_seeds(self) -> int:
        return len(self.cell_ids)

    @property
    def interval(self) -> str:
        return get_score_kind(self.kind).interval_name(self.n_seeds)


BELOW = "\u2212"  # the minus sign marking a star where the group is below BC


@dataclass(frozen=True)
class Versus:
    """A group against the BC agents paired with it (the same seeds, data and trial noise)."""

    agent: st.AgentComparison | st.AgentReturnComparison | None  # one seed
    method: st.MethodComparison | None  # several seeds
    per_seed: tuple[st.AgentComparison | st.AgentReturnComparison, ...] = ()  # each seed's agent against its BC

    @property
    def kind(self) -> ScoreKind:
        """The score kind of the agents' comparisons (success where there is none)."""
        return kind_of_comparison(self.agent if self.agent is not None else (self.per_seed[0] if self.per_seed
                                                                              else None))

    @property
    def p(self) -> float:
        """The p-value used to decide significance: the exact test (one seed; Welch's t for returns) or the
        seed t-test (seeds)."""
        if self.agent is not None:
            return self.kind.agent_p(self.agent)
        return self.method.p_value

    @property
    def test(self) -> str:
        if self.agent is not None:
            return self.kind.agent_test
        return st.SEED_T_TEST

    def seed_counts(self) -> str:
        """How many seeds' agents their own test (z-test; Welch's t for returns) finds better and worse than
        their BC agent at p < 0.05: 'z/seed 2+ 0- of 5' (docs/results.md's "better / worse" counts)."""
        kind = self.kind
        better, worse = st.better_worse(kind.agent_signed(c) for c in self.per_seed)
        return f"{kind.agent_letter}/seed {better}+ {worse}- of {len(self.per_seed)}"

    @property
    def difference(self) -> float:
        """The group's score minus its BC agents' (success rate or mean return): a star's direction."""
        if self.agent is None:
            return self.method.mean_difference
        return self.kind.agent_difference(self.agent)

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
            return self.kind.agent_label(self.agent, self.stars, p)
        return f"t {self.stars(p)}\n{self.seed_counts()}"


def _kind(record: Record, cell_ids: Sequence[str]) -> ScoreKind:
    """The score kind of the cells' task (success for none)."""
    return record.scores(record.cell(cell_ids[0])[names.P_TASK]) if cell_ids else get_score_kind("success")


def estimate(record: Record, cell_ids: Sequence[str]) -> Estimate:
    """The success (or return) estimate of agents that differ only by training seed."""
    cell_ids = tuple(sorted(cell_ids, key=lambda c: (record.seed_of(c), c)))
    kind = _kind(record, cell_ids)
    return Estimate(cell_ids, *kind.estimate([record.trial_scores(c, kind) for c in cell_ids]), kind=kind.name)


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
    kind = _kind(record, [c for c, _ in pairs])
    if len(pairs) == 1:
        a, b = (record.trial_scores(c, kind) for c in pairs[0])
        return Versus(kind.compare_agents(a, b), None)
    a = stack([record.trial_scores(c, kind) for c, _ in pairs])
    b = stack([record.trial_scores(b, kind) for _, b in pairs])
    per_seed = tuple(kind.compare_agents(x, y) for x, y in zip(a, b, strict=True))
    return Versus(None, kind.compare_methods(a, b), per_seed)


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
