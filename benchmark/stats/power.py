"""What a design can detect: the power of the method-level tests, by simulation through benchmark.stats.statistics.

A design is k paired training seeds per method and n trials per agent. The model the simulation draws
from (the one the issue's figures were measured with): seed s's agent of a method succeeds in each trial
with probability p_s = clip(rate + seed_sd * N(0, 1), 0, 1), independently per agent, so its successes
are Binomial(n, p_s); method a's rate is BC's plus the effect. Each replication is tested with the very
functions the report uses (`statistics.seed_t_test`, `statistics.sign_flip_test`); power is the share of
replications rejecting at `alpha` in the effect's direction. Draws are seeded and shared across effects
(common random numbers), so the answers are deterministic and power grows with the effect.

    detectable_effect(Design(seeds=5))        # smallest effect found with power 0.8
    seeds_needed(0.15, n_trials=48)           # seeds per method for +15 points
    seed_sd_estimate([[0.3, 0.4], ...], 48)   # the between-seed SD a record shows
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.stats import binom

from benchmark.stats import statistics as st

REPLICATIONS = 2000
POWER = 0.8
ALPHA = 0.05
DEFAULT_SEED_SD = 0.10  # when a record cannot show it: the assumption
DEFAULT_BASE_RATE = 0.5  # BC's rate when unknown: the binomial variance is largest there
SIMULATION_SEED = 0
MAX_SEEDS = 200
TESTS = (st.SEED_T_TEST, st.SIGN_FLIP_TEST)


@dataclass(frozen=True)
class Design:
    """k paired seeds per method, n trials per agent, BC's success rate, the SD of p across seeds."""

    seeds: int
    n_trials: int = 48
    base_rate: float = DEFAULT_BASE_RATE
    seed_sd: float = DEFAULT_SEED_SD

    def __post_init__(self) -> None:
        if self.seeds < 2 or self.n_trials < 1 or not 0 <= self.base_rate <= 1 or not self.seed_sd >= 0:
            raise ValueError(f"need seeds >= 2, n_trials >= 1, 0 <= base_rate <= 1, seed_sd >= 0: {self}")


def simulate_rates(design: Design, effect: float, replications: int = REPLICATIONS,
                   seed: int = SIMULATION_SEED) -> tuple[np.ndarray, np.ndarray]:
    """Per-seed success rates [replications, seeds] of method a (BC + effect) and of BC."""
    rng = np.random.default_rng(seed)
    shape = (replications, design.seeds)
    noise_a, noise_b = rng.standard_normal(shape), rng.standard_normal(shape)
    u_a, u_b = rng.random(shape), rng.random(shape)  # inverse-CDF draws: the same u for every effect
    p_a = np.clip(design.base_rate + effect + design.seed_sd * noise_a, 0.0, 1.0)
    p_b = np.clip(design.base_rate + design.seed_sd * noise_b, 0.0, 1.0)
    n = design.n_trials
    return binom.ppf(u_a, n, p_a) / n, binom.ppf(u_b, n, p_b) / n


def p_values(test: str, rates_a: np.ndarray, rates_b: np.ndarray, n_trials: int) -> np.ndarray:
    """The named method-level test's p-values, one per row of paired per-seed rates."""
    if test == st.SEED_T_TEST:
        return np.asarray(st.seed_t_test(rates_a, rates_b, n_trials))
    if test == st.SIGN_FLIP_TEST:
        return np.asarray(st.sign_flip_test(rates_a - rates_b))
    raise ValueError(f"unknown test {test!r}; allowed: {', '.join(TESTS)}")


def rejection_rate(design: Design, effect: float, test: str = st.SEED_T_TEST, alpha: float = ALPHA,
                   replications: int = REPLICATIONS, seed: int = SIMULATION_SEED) -> float:
    """Share of replications with p < alpha (and, for effect != 0, the difference in its direction).

    At effect 0 this is the test's false-positive rate (either direction); otherwise its power.
    """
    a, b = simulate_rates(design, effect, replications, seed)
    reject = p_values(test, a, b, design.n_trials) < alpha
    if effect != 0:
        reject &= np.sign((a - b).mean(axis=1)) == np.sign(effect)
    return float(reject.mean())


def _smallest_gain(power_of: Callable[[float], float], base_rate: float, power: float) -> float | None:
    """The smallest gain in (0, 1 - base_rate] whose power reaches `power` (bisection to 0.0025; power
    grows with the gain), or None if even the largest possible gain does not."""
    upper = 1.0 - base_rate
    if upper <= 0 or power_of(upper) < power:
        return None
    low = 0.0
    while upper - low > 0.0025:
        middle = (low + upper) / 2.0
        if power_of(middle) >= power:
            upper = middle
        else:
            low = middle
    return upper


@lru_cache(maxsize=4096)
def detectable_effect(design: Design, power: float = POWER, test: str = st.SEED_T_TEST,
                      alpha: float = ALPHA, replications: int = REPLICATIONS) -> float | None:
    """The smallest gain over BC (a rate difference, 0..1) a method-level test detects with `power`; None if
    even the largest possible gain (BC's rate to 100%) is not. Simulated on common random numbers."""
    return _smallest_gain(lambda gain: rejection_rate(design, gain, test, alpha, replications), design.base_rate,
                          power)


# --- the pooled test (the declared primary claims): levels of a factor pooled within each replicate --------

@dataclass(frozen=True)
class PooledDesign:
    """k paired replicates, each at every level of the pooled factor (a data size): the reference's rate per
    level, n trials per agent, the SD of p across seeds, and `rho`, the correlation of one seed's effect
    across the levels (0: a seed is as good at one size as chance makes it; near 1: a good seed is good at
    every size, which the per-replicate mean keeps together)."""

    replicates: int
    base_rates: tuple[float, ...]
    n_trials: int = 48
    seed_sd: float = DEFAULT_SEED_SD
    rho: float = 0.0

    def __post_init__(self) -> None:
        if (self.replicates < 2 or not self.base_rates or self.n_trials < 1 or not self.seed_sd >= 0
                or not 0 <= self.rho <= 1 or not all(0 <= r <= 1 for r in self.base_rates)):
            raise ValueError(f"need replicates >= 2, base rates in 0..1, n_trials >= 1, seed_sd >= 0, rho in 0..1: "
                             f"{self}")


def simulate_pooled_rates(design: PooledDesign, effect: float, replications: int = REPLICATIONS,
                          seed: int = SIMULATION_SEED) -> tuple[np.ndarray, np.ndarray]:
    """Rates [replications, replicates, levels] of method a (the reference + effect at every level) and of the
    reference. Each method's seed effect at a level is sqrt(rho) * (the seed's own, shared by its levels) +
    sqrt(1 - rho) * (the level's own), times seed_sd; trials are binomial (common random numbers)."""
    rng = np.random.default_rng(seed)
    levels = len(design.base_rates)
    shared = rng.standard_normal((2, replications, design.replicates, 1))
    own = rng.standard_normal((2, replications, design.replicates, levels))
    u = rng.random((2, replications, design.replicates, levels))
    z = math.sqrt(design.rho) * shared + math.sqrt(1.0 - design.rho) * own
    base = np.asarray(design.base_rates, dtype=float)
    p_a = np.clip(base + effect + design.seed_sd * z[0], 0.0, 1.0)
    p_b = np.clip(base + design.seed_sd * z[1], 0.0, 1.0)
    n = design.n_trials
    return binom.ppf(u[0], n, p_a) / n, binom.ppf(u[1], n, p_b) / n


POOLED_TESTS = (st.POOLED_T_TEST, st.SIGN_FLIP_TEST)


def pooled_p_values(test: str, rates_a: np.ndarray, rates_b: np.ndarray, n_trials: int) -> np.ndarray:
    """The pooled test's p-values (or its sign-flip companion's), one per leading row of [..., k, levels]."""
    if test == st.POOLED_T_TEST:
        return np.asarray(st.pooled_t_test(rates_a, rates_b, n_trials))
    if test == st.SIGN_FLIP_TEST:
        return np.asarray(st.sign_flip_test(st.pooled_differences(rates_a, rates_b)))
    raise ValueError(f"unknown test {test!r}; allowed: {', '.join(POOLED_TESTS)}")


def pooled_rejection_rate(design: PooledDesign, effect: float, test: str = st.POOLED_T_TEST, alpha: float = ALPHA,
                          replications: int = REPLICATIONS, seed: int = SIMULATION_SEED) -> float:
    """Share of replications with p < alpha (in the effect's direction when effect != 0): the level at 0."""
    a, b = simulate_pooled_rates(design, effect, replications, seed)
    reject = pooled_p_values(test, a, b, design.n_trials) < alpha
    if effect != 0:
        reject &= np.sign(st.pooled_differences(a, b).mean(axis=-1)) == np.sign(effect)
    return float(reject.mean())


def pooled_difference_sd(base_rates: Sequence[float], n_trials: int = 48, seed_sd: float = DEFAULT_SEED_SD,
                         rho: float = 0.0, blocks: Sequence[int] | None = None) -> float:
    """The SD of one replicate's pooled difference under `simulate_pooled_rates`' model without clipping: each
    method's seed part 2 seed_sd^2 (1 + (L - 1) rho) / L, plus both agents' binomial noise averaged over the
    L levels. What a planner assumes before a record shows the spread. `blocks`: the levels split into groups
    (a pooled test over tasks: each task's sizes, in order) whose seed effects are correlated rho within a
    group and independent across groups, 2 seed_sd^2 sum_b n_b (1 + (n_b - 1) rho) / L^2; None: one group."""
    rates = np.asarray(base_rates, dtype=float)
    levels = rates.size
    groups = [levels] if blocks is None else list(blocks)
    if sum(groups) != levels or any(b < 1 for b in groups):
        raise ValueError(f"blocks {groups} must be positive and sum to the {levels} levels")
    seed_part = 2.0 * seed_sd ** 2 * sum(b * (1.0 + (b - 1) * rho) for b in groups) / levels ** 2
    binomial = 2.0 * float((rates * (1.0 - rates)).sum()) / n_trials / levels ** 2
    return math.sqrt(seed_part + binomial)


def t_detectable_difference(replicates: int, sd: float, alpha: float = ALPHA, power: float = POWER) -> float:
    """The smallest mean paired difference a two-sided t-test over `replicates` paired replicates finds with
    `power` when the replicates' differences have SD `sd` (exact, by the noncentral t)."""
    from statsmodels.stats.power import TTestPower

    if replicates < 2:
        raise ValueError(f"a paired t-test needs at least 2 replicates, got {replicates}")
    return float(TTestPower().solve_power(effect_size=None, nobs=replicates, alpha=alpha, power=power)) * sd


def t_replicates_needed(difference: float, sd: float, alpha: float = ALPHA, power: float = POWER,
                        max_replicates: int = MAX_SEEDS) -> int | None:
    """The fewest paired replicates whose t-test finds a mean difference `difference` at SD `sd` with `power`;
    None beyond max_replicates."""
    if difference <= 0:
        raise ValueError(f"the difference must be > 0, got {difference}")
    if sd <= 0 or t_detectable_difference(2, sd, alpha, power) <= difference:
        return 2
    if t_detectable_difference(max_replicates, sd, alpha, power) > difference:
        return None
    low, high = 2, max_replicates  # low does not reach `difference`, high does: bisection (it shrinks with k)
    while high - low > 1:
        middle = (low + high) // 2
        if t_detectable_difference(middle, sd, alpha, power) <= difference:
            high = middle
        else:
            low = middle
    return high


# --- one agent against its BC agent (the per-agent tables) -----------------------------------------------

@lru_cache(maxsize=16)
def _fisher_rejects(n_a: int, n_b: int, alpha: float) -> np.ndarray:
    """[n_a + 1, n_b + 1]: whether Fisher's exact test (two-sided, as scipy's) rejects at `alpha` with a's
    rate the higher, for every table; from the hypergeometric law of each margin, all tables at once."""
    from scipy.stats import hypergeom

    p = np.ones((n_a + 1, n_b + 1))
    for total in range(n_a + n_b + 1):
        xs = np.arange(max(0, total - n_b), min(n_a, total) + 1)
        pmf = hypergeom.pmf(xs, n_a + n_b, total, n_a)
        p[xs, total - xs] = [pmf[pmf <= q * (1 + 1e-7)].sum() for q in pmf]
    a, b = np.meshgrid(np.arange(n_a + 1) / n_a, np.arange(n_b + 1) / n_b, indexing="ij")
    return (p < alpha) & (a > b)


def fisher_power(n_a: int, n_b: int, base_rate: float, gain: float, alpha: float = ALPHA) -> float:
    """Exact power of Fisher's test for a gain over `base_rate` (binomial trials, no simulation)."""
    pmf_a = binom.pmf(np.arange(n_a + 1), n_a, min(1.0, base_rate + gain))
    pmf_b = binom.pmf(np.arange(n_b + 1), n_b, base_rate)
    return float(pmf_a @ _fisher_rejects(n_a, n_b, alpha) @ pmf_b)


@lru_cache(maxsize=4096)
def agent_detectable_effect(n_a: int, n_b: int, base_rate: float, power: float = POWER,
                            alpha: float = ALPHA) -> float | None:
    """The gain over a BC agent at `base_rate` that one agent's exact test surely detects with `power`: computed
    for Fisher's test, which Boschloo's (the report's) is uniformly more powerful than, so an upper bound."""
    return _smallest_gain(lambda gain: fisher_power(n_a, n_b, base_rate, gain, alpha), base_rate, power)


def seeds_needed(effect: float, n_trials: int = 48, base_rate: float = DEFAULT_BASE_RATE,
                 seed_sd: float = DEFAULT_SEED_SD, power: float = POWER, test: str = st.SEED_T_TEST,
                 alpha: float = ALPHA, max_seeds: int = MAX_SEEDS) -> int | None:
    """The fewest paired seeds per method that detect a gain of `effect` with `power`; None beyond max_seeds."""
    if not 0 < effect <= 1 - base_rate:
        raise ValueError(f"effect must be in (0, 1 - base_rate] = (0, {1 - base_rate:g}], got {effect}")

    def enough(k: int) -> bool:
        return rejection_rate(Design(k, n_trials, base_rate, seed_sd), effect, test, alpha) >= power

    high = 2
    while not enough(high):  # doubling, then bisection: power grows with the seeds
        if high >= max_seeds:
            return None
        high = min(2 * high, max_seeds)
    low = max(1, high // 2)
    while high - low > 1:
        middle = (low + high) // 2
        if middle >= 2 and enough(middle):
            high = middle
        else:
            low = middle
    return high


def seed_sd_estimate(groups: Sequence[Sequence[float]], n_trials: int) -> tuple[float, int] | None:
    """(SD of the success probability across seeds, degrees of freedom) pooled over groups of per-seed rates.

    Each group is one method config's seeds (same task and data size). The spread of its rates is seed
    variance plus binomial noise: the binomial part (r (1 - r) / (n - 1), unbiased) is subtracted, the
    rest pooled over groups weighted by k - 1, and floored at 0. None without a group of 2 or more seeds.
    """
    def binomial(r: np.ndarray) -> float:
        return float((r * (1 - r)).mean()) / (n_trials - 1) if n_trials > 1 else 0.0

    return _pooled_sd(groups, binomial)


def _pooled_sd(groups: Sequence[Sequence[float]], noise: Callable[[np.ndarray], float] = lambda v: 0.0
               ) -> tuple[float, int] | None:
    """(sqrt of the pooled within-group variance minus each group's `noise` variance, floored at 0,
    degrees of freedom), weighted by k - 1; groups of fewer than 2 values are skipped; None if none is left."""
    numerator, dof = 0.0, 0
    for values in groups:
        v = np.asarray(values, dtype=float)
        if v.size >= 2:
            numerator += (v.size - 1) * (float(v.var(ddof=1)) - noise(v))
            dof += v.size - 1
    return (math.sqrt(max(0.0, numerator / dof)), dof) if dof else None


def format_effect(effect: float | None, base_rate: float) -> str:
    """'+23 pts' or, when no gain up to 100% is detectable, '> +50 pts (none possible)'."""
    if effect is None:
        return f"> +{100 * (1 - base_rate):.0f} pts (none possible)"
    return f"+{100 * effect:.0f} pts"


def return_detectable_difference(seeds: int, seed_sd: float, alpha: float = ALPHA, power: float = POWER) -> float:
    """The smallest difference of mean returns the paired seed t-test (`benchmark.stats.statistics.seed_t`) finds
    with `power` over `seeds` paired seeds, when each method's per-seed mean return varies with SD
    `seed_sd` independently (paired differences: SD sqrt(2) seed_sd). Exact, by the noncentral t."""
    from statsmodels.stats.power import TTestPower

    if seeds < 2:
        raise ValueError(f"a paired seed test needs at least 2 seeds, got {seeds}")
    d = TTestPower().solve_power(effect_size=None, nobs=seeds, alpha=alpha, power=power)
    return float(d) * math.sqrt(2.0) * seed_sd


def return_seeds_needed(difference_in_sd: float, alpha: float = ALPHA, power: float = POWER) -> int:
    """The fewest paired seeds per method whose seed t-test finds a difference of `difference_in_sd` seed SDs."""
    from statsmodels.stats.power import TTestPower

    k = TTestPower().solve_power(effect_size=difference_in_sd / math.sqrt(2.0), nobs=None, alpha=alpha, power=power)
    return max(2, math.ceil(float(k)))


def return_seed_sd(groups: Sequence[Sequence[float]]) -> tuple[float, int] | None:
    """(SD of the per-seed mean return across seeds, degrees of freedom), pooled over groups (each one
    method config's seeds); None without a group of 2 or more seeds."""
    return _pooled_sd(groups)


def describe_design(n_trials: int, base_rate: float, seed_sd: float, effect: float,
                    seeds: Sequence[int] = (2, 3, 5, 10, 20)) -> str:
    """Text for `plan` without a study: what each number of seeds detects, and what `effect` needs."""
    lines = [f"design: {n_trials} trials per agent, BC at {100 * base_rate:.0f}%, seed SD {seed_sd:.2f}; seed t-test "
             f"at p < {ALPHA} with power {POWER} ({REPLICATIONS} simulated replications)",
             "smallest detectable gain over BC:"]
    for k in seeds:
        lines.append(f"  {k:3d} seeds per method: "
                     f"{format_effect(detectable_effect(Design(k, n_trials, base_rate, seed_sd)), base_rate)}")
    lines.append(f"seeds per method for a gain of +{100 * effect:.0f} pts:")
    for trials in (n_trials, 2 * n_trials, 4 * n_trials):
        needed = seeds_needed(effect, trials, base_rate, seed_sd)
        lines.append(f"  {trials:4d} trials per agent: " + (str(needed) if needed else f"more than {MAX_SEEDS}"))
    return "\n".join(lines)
