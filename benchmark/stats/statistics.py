"""The statistics of the benchmark as plain functions over arrays (rliable's model): intervals, two-agent tests
and method comparisons, for 0/1 outcomes (a success rate: proportions) and for continuous scores (an episode
return: means). Nothing here knows what a task is scored by; `benchmark.stats.scores` picks, per score kind, which
of these its comparisons are.

Two kinds of claim, kept apart on purpose:

- About one trained agent (one training seed): its trials (16 initial conditions x 3 for a chopstick task; one
  episode per reset seed of a gym task's plan) are the sample. 0/1 outcomes: `compare_proportions` gives the
  paper's pooled two-proportion z-test and, beside it, Boschloo's exact test, because the z-test's normal
  approximation is unreliable near 0 and 1 at n = 48. Continuous scores: `compare_means`, Welch's t-test (unequal
  variances; returns are continuous and their spread differs a lot between agents; with 10 episodes and returns
  that are often bimodal, the robot falls or it does not, the t-test is approximate), and a percentile bootstrap
  over episodes for the interval (`agent_interval`).
- About a method (several training seeds): the training seed is the unit of replication, so the trials of
  different seeds are not pooled as if independent. `compare_paired_rates` tests the per-seed paired differences
  of success rates with `seed_t_test` (a paired t-test; the trials stand in for the variance where the seeds'
  differences happen to be equal) and gives the matching t interval; `compare_paired_means` does the same on
  per-seed mean returns with `seed_t` (no binomial floor, which means nothing for returns). Beside both the exact
  sign-flip test (distribution-free, but with k seeds its smallest p-value is 2 / 2**k: 5 seeds cannot reach
  p < 0.05). Measured by simulation (tests/test_statistics_simulation.py, through benchmark.stats.power): the seed
  t-test holds its 5% level from 2 to 10 seeds; the paired seed bootstrap (`MethodComparison.boot_low/high`)
  excludes 0 too often with few seeds, and like `seed_bootstrap_interval` (seeds, then initial conditions) it is
  descriptive only. For returns the bootstrap and the sign-flip test are the same functions run on arrays
  [seeds, episodes, 1] (an episode plays the part of an initial condition, its return the part of the outcome).
- Pooled over a factor (the data sizes of an ablation: the declared claims): `compare_pooled_rates`,
  `compare_pooled_means`.

D4RL-normalised return: 100 * (R - random) / (expert - random) with the task's reference returns
(`spec.reference_returns`, e.g. the gym family's D4RL constants): `normalized`.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.stats import boschloo_exact, norm, ttest_ind
from scipy.stats import t as student_t
from statsmodels.stats.proportion import proportion_confint

# The paper's significance levels, strictest first: p < threshold earns the stars.
STAR_LEVELS: tuple[tuple[float, str], ...] = ((0.001, "****"), (0.01, "***"), (0.05, "**"), (0.1, "*"))
NOT_SIGNIFICANT = "ns"
Z_TEST = "z"  # the paper's pooled two-proportion z-test, two-sided
EXACT_TEST = "Boschloo"  # scipy.stats.boschloo_exact, two-sided
SIGN_FLIP_TEST = "sign-flip"  # exact permutation test on per-seed paired differences
SEED_T_TEST = "seed t"  # paired t-test on per-seed rate differences, binomial variance floor
BOOTSTRAP_SEED = 0  # fixed, so that the same record gives the same intervals (and report bytes)


def wilson_interval(n_success: int, n_trials: int, alpha: float = 0.05) -> tuple[float, float]:
    """Wilson score interval for a success rate (sound at n = 48 near 0 and 1, unlike Wald)."""
    if n_trials <= 0:
        return (0.0, 1.0)
    low, high = proportion_confint(n_success, n_trials, alpha=alpha, method="wilson")
    return float(low), float(high)


def stars(p_value: float) -> str:
    """The paper's notation: **** p < 0.001, *** p < 0.01, ** p < 0.05, * p < 0.1, else ns."""
    for threshold, mark in STAR_LEVELS:
        if p_value < threshold:
            return mark
    return NOT_SIGNIFICANT


def better_worse(tests: Iterable[tuple[float, float]], level: float = 0.05) -> tuple[int, int]:
    """Of per-agent tests given as (signed statistic or difference, p), how many find the agent better and
    how many worse than its reference at p < `level` (the per-seed counts of tables and figures)."""
    tests = list(tests)
    return (sum(1 for stat, p in tests if p < level and stat > 0),
            sum(1 for stat, p in tests if p < level and stat < 0))


def _check_counts(n_success: int, n_trials: int) -> None:
    if n_trials <= 0 or not 0 <= n_success <= n_trials:
        raise ValueError(f"need 0 <= n_success <= n_trials and n_trials > 0, got {n_success} of {n_trials}")


def two_proportion_ztest(success_a: int, trials_a: int, success_b: int, trials_b: int) -> tuple[float, float]:
    """Pooled two-proportion z-test, two-sided: (z, p), z > 0 when a's rate is higher.

    Equals statsmodels' `proportions_ztest([success_a, success_b], [trials_a, trials_b])`. A degenerate
    table (both all failures or both all successes: the pooled variance is 0) has no evidence of a
    difference, so it gives z = 0, p = 1 instead of a division by zero.
    """
    _check_counts(success_a, trials_a)
    _check_counts(success_b, trials_b)
    pooled = (success_a + success_b) / (trials_a + trials_b)
    variance = pooled * (1.0 - pooled) * (1.0 / trials_a + 1.0 / trials_b)
    if variance == 0.0:
        return 0.0, 1.0
    z = (success_a / trials_a - success_b / trials_b) / math.sqrt(variance)
    return z, float(2.0 * norm.sf(abs(z)))


def exact_test(success_a: int, trials_a: int, success_b: int, trials_b: int) -> float:
    """Boschloo's exact unconditional test, two-sided (more powerful than Fisher's, exact at any n)."""
    _check_counts(success_a, trials_a)
    _check_counts(success_b, trials_b)
    table = [[success_a, success_b], [trials_a - success_a, trials_b - success_b]]
    p = float(boschloo_exact(table, alternative="two-sided").pvalue)
    return min(1.0, p)  # scipy's numerical integration may overshoot 1 by rounding


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values (controls the family-wise error across one family)."""
    m = len(p_values)
    order = sorted(range(m), key=lambda i: (p_values[i], i))
    adjusted = [0.0] * m
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p_values[i]))
        adjusted[i] = running
    return adjusted


@dataclass(frozen=True)
class AgentComparison:
    """One agent (a) against its paired reference (b, BC): both tests on the same 2 x 2 table."""

    success_a: int
    trials_a: int
    success_b: int
    trials_b: int
    z: float
    p_z: float
    p_exact: float

    @property
    def stars_z(self) -> str:
        return stars(self.p_z)

    @property
    def stars_exact(self) -> str:
        return stars(self.p_exact)


def compare_proportions(success_a: int, trials_a: int, success_b: int, trials_b: int) -> AgentComparison:
    """The z-test (the paper's) and the exact test (Boschloo) of agent a against agent b."""
    z, p_z = two_proportion_ztest(success_a, trials_a, success_b, trials_b)
    p_exact = exact_test(success_a, trials_a, success_b, trials_b)
    return AgentComparison(success_a, trials_a, success_b, trials_b, z, p_z, p_exact)


# --- several training seeds --------------------------------------------------------------------------

def _as_outcomes(outcomes: np.ndarray | Sequence) -> np.ndarray:
    """Outcomes as a float array [seeds, initial conditions, trials] of 0/1."""
    array = np.asarray(outcomes, dtype=float)
    if array.ndim != 3 or array.size == 0:
        raise ValueError(f"outcomes must be [seeds, initial conditions, trials], got shape {array.shape}")
    return array


def _bootstrap_means(outcomes: np.ndarray, rng: np.random.Generator, n_boot: int,
                     seed_idx: np.ndarray | None = None, ic_idx: np.ndarray | None = None) -> np.ndarray:
    """Two-stage bootstrap of the mean rate: resample seeds, then initial conditions within each seed.

    The initial condition carries its trials with it (trials at one placement are not independent).
    Passing the same indices for two methods gives a paired bootstrap.
    """
    n_seeds, n_ics, _ = outcomes.shape
    if seed_idx is None:
        seed_idx = rng.integers(0, n_seeds, size=(n_boot, n_seeds))
    if ic_idx is None:
        ic_idx = rng.integers(0, n_ics, size=(n_boot, n_seeds, n_ics))
    per_ic = outcomes.mean(axis=2)  # [seeds, ics]
    sampled = per_ic[seed_idx[:, :, None], ic_idx]  # [boot, seeds, ics]
    return sampled.mean(axis=(1, 2))


def per_seed_rates(outcomes: np.ndarray | Sequence) -> np.ndarray:
    """Success rate of each seed's agent, from outcomes [seeds, initial conditions, trials]."""
    return _as_outcomes(outcomes).mean(axis=(1, 2))


def seed_bootstrap_interval(outcomes: np.ndarray | Sequence, level: float = 0.95, n_boot: int = 4000,
                            seed: int = BOOTSTRAP_SEED) -> tuple[float, float, float]:
    """(mean rate over seeds, low, high): percentile bootstrap over seeds and initial conditions."""
    array = _as_outcomes(outcomes)
    means = _bootstrap_means(array, np.random.default_rng(seed), n_boot)
    tail = (1.0 - level) / 2.0
    low, high = np.quantile(means, [tail, 1.0 - tail])
    return float(per_seed_rates(array).mean()), float(low), float(high)


def sign_flip_test(differences: np.ndarray | Sequence[float]) -> float | np.ndarray:
    """Exact two-sided sign-flip permutation test that the mean paired difference is 0.

    Under the null each seed's difference is as likely positive as negative; all 2**k sign patterns
    are enumerated (k seeds), so the smallest possible p-value is 2 / 2**k. `differences` is [k] or
    [..., k] (a batch of designs, as the power simulation passes): one p-value per row.
    """
    d = np.asarray(differences, dtype=float)
    if d.ndim == 0 or d.shape[-1] == 0:
        raise ValueError("need at least one paired difference")
    observed = np.abs(d.mean(axis=-1))
    signs = np.array(list(itertools.product((1.0, -1.0), repeat=d.shape[-1])))
    flipped = np.abs(d @ signs.T) / d.shape[-1]  # [..., 2**k]
    # A tolerance, so that patterns equal to the observed statistic up to rounding count as extreme.
    p = np.mean(flipped >= observed[..., None] - 1e-12, axis=-1)
    return float(p) if p.ndim == 0 else p


def _rate_t(rates_a: np.ndarray, rates_b: np.ndarray, n_trials: int) -> tuple[np.ndarray, np.ndarray, int]:
    """(mean difference, its standard error, degrees of freedom) of the seed t-test, over the last axis.

    The variance is the sample variance of the k differences, as in any paired t-test. Where it is 0
    (all differences equal, which the 1/n steps of success rates make likely with few seeds) the binomial
    variance of the trials stands in, estimated with (x + 1/2) / (n + 1) rates so that it is not 0 either
    at 0 or n successes: equal differences are no proof of zero variance.
    """
    a, b = np.asarray(rates_a, dtype=float), np.asarray(rates_b, dtype=float)
    if a.shape != b.shape or a.ndim == 0 or a.shape[-1] < 2:
        raise ValueError(f"need paired per-seed rates of at least 2 seeds, got shapes {a.shape} and {b.shape}")
    if n_trials < 1:
        raise ValueError(f"n_trials must be >= 1, got {n_trials}")
    k = a.shape[-1]
    d = a - b
    smoothed = [(r * n_trials + 0.5) / (n_trials + 1) for r in (a, b)]
    binomial = sum(r * (1 - r) for r in smoothed).mean(axis=-1) / n_trials
    sample = d.var(axis=-1, ddof=1)
    variance = np.where(sample > 1e-15, sample, binomial)
    return d.mean(axis=-1), np.sqrt(variance / k), k - 1


def seed_t_test(rates_a: np.ndarray | Sequence[float], rates_b: np.ndarray | Sequence[float],
                n_trials: int) -> float | np.ndarray:
    """Two-sided p-value that method a's and b's mean success rates over paired seeds are equal.

    `rates_a[s]`, `rates_b[s]`: the success rates of seed s's agents, each from `n_trials` trials;
    [k] or [..., k] (a batch). A paired t-test on the k differences with k - 1 degrees of freedom (see
    `_rate_t` for equal differences); unlike the sign-flip test it can reject at 0.05 from 2 seeds on.
    """
    mean, se, df = _rate_t(np.asarray(rates_a, dtype=float), np.asarray(rates_b, dtype=float), n_trials)
    p = 2.0 * student_t.sf(np.abs(mean) / se, df)
    return float(p) if np.ndim(p) == 0 else p


def seed_t_interval(rates_a: Sequence[float], rates_b: Sequence[float], n_trials: int,
                    level: float = 0.95) -> tuple[float, float]:
    """The interval of the mean paired difference that inverts `seed_t_test` (excludes 0 iff p < 1 - level)."""
    mean, se, df = _rate_t(np.asarray(rates_a, dtype=float), np.asarray(rates_b, dtype=float), n_trials)
    half = float(student_t.ppf(0.5 + level / 2.0, df) * se)
    return float(mean) - half, float(mean) + half


@dataclass(frozen=True)
class MethodComparison:
    """A method against BC over paired training seeds (seed s of each shares data and trial noise)."""

    n_seeds: int
    rates_a: tuple[float, ...]
    rates_b: tuple[float, ...]
    mean_difference: float
    ci_low: float  # 95% interval of the mean paired difference, inverting the seed t-test
    ci_high: float
    p_value: float  # the seed t-test on per-seed differences (the method-level test)
    p_sign_flip: float  # exact sign-flip test on the same differences (distribution-free, >= 2/2**k)
    boot_low: float  # paired cluster bootstrap (seeds, then initial conditions), 95%: descriptive only,
    boot_high: float  # it excludes 0 too often when the methods are equal and seeds are few

    @property
    def stars(self) -> str:
        return stars(self.p_value)


def compare_paired_rates(outcomes_a: np.ndarray | Sequence, outcomes_b: np.ndarray | Sequence,
                    n_boot: int = 4000, seed: int = BOOTSTRAP_SEED) -> MethodComparison:
    """Method a against method b; row s of both is training seed s (a paired design).

    The test and its interval treat the seed, not the trial, as the unit. The bootstrap draws the same
    seeds and the same initial conditions for a and b (they were evaluated at the same placements with
    the same trial noise), so its interval is of the paired difference.
    """
    a, b = _as_outcomes(outcomes_a), _as_outcomes(outcomes_b)
    if a.shape != b.shape:
        raise ValueError(f"paired outcomes need equal seeds, initial conditions and trials: {a.shape} vs {b.shape}")
    if a.shape[0] < 2:
        raise ValueError("a method comparison needs at least 2 paired seeds (one seed: compare_proportions)")
    rng = np.random.default_rng(seed)
    n_seeds, n_ics, n_trials = a.shape
    seed_idx = rng.integers(0, n_seeds, size=(n_boot, n_seeds))
    ic_idx = rng.integers(0, n_ics, size=(n_boot, n_seeds, n_ics))
    diffs = _bootstrap_means(a, rng, n_boot, seed_idx, ic_idx) - _bootstrap_means(b, rng, n_boot, seed_idx, ic_idx)
    boot_low, boot_high = np.quantile(diffs, [0.025, 0.975])
    rates_a, rates_b = per_seed_rates(a), per_seed_rates(b)
    ci_low, ci_high = seed_t_interval(rates_a, rates_b, n_ics * n_trials)
    return MethodComparison(
        n_seeds=n_seeds,
        rates_a=tuple(float(r) for r in rates_a),
        rates_b=tuple(float(r) for r in rates_b),
        mean_difference=float((rates_a - rates_b).mean()),
        ci_low=ci_low,
        ci_high=ci_high,
        p_value=seed_t_test(rates_a, rates_b, n_ics * n_trials),
        p_sign_flip=sign_flip_test(rates_a - rates_b),
        boot_low=float(boot_low),
        boot_high=float(boot_high),
    )


# --- pooled over a factor (the data sizes of an ablation): the declared primary claims ------------------

POOLED_T_TEST = "pooled t"  # paired t over replicates of the per-replicate mean difference over a factor


def pooled_differences(a: np.ndarray | Sequence, b: np.ndarray | Sequence) -> np.ndarray:
    """Per replicate, the mean over the pooled factor of the paired differences a - b.

    `a[..., r, l]`, `b[..., r, l]`: the scores (success rates, mean returns) of replicate r at level l of the
    factor (a data size; or task and size pooled together), paired: the same replicate at the same level
    shares its data and trial noise. Returns [..., replicates]. The mean is taken within each replicate, so
    whatever ties a replicate's agents together across levels (a seed whose effect persists over the sizes)
    stays inside one number, and the replicates stay independent: the test over them holds its level under
    any dependence across the factor.
    """
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if x.shape != y.shape or x.ndim < 2 or x.shape[-1] < 1:
        raise ValueError(f"need paired scores [..., replicates, levels], got shapes {x.shape} and {y.shape}")
    return (x - y).mean(axis=-1)


def pooled_t_test(rates_a: np.ndarray | Sequence, rates_b: np.ndarray | Sequence, n_trials: int) -> float | np.ndarray:
    """Two-sided p of the pooled test on success rates [..., replicates, levels]: the seed t-test
    (`seed_t_test`) on each replicate's mean over the levels (a mean rate of levels x n_trials trials, which
    sets the binomial variance floor where all replicates' differences happen to be equal)."""
    a, b = np.asarray(rates_a, dtype=float), np.asarray(rates_b, dtype=float)
    pooled_differences(a, b)  # the shape check
    return seed_t_test(a.mean(axis=-1), b.mean(axis=-1), n_trials * a.shape[-1])


@dataclass(frozen=True)
class PooledComparison:
    """Method a against its reference b, pooled over a factor within each replicate, tested over replicates."""

    n_replicates: int
    n_levels: int
    differences: tuple[float, ...]  # per replicate: the mean over the levels of a - b
    mean_difference: float
    ci_low: float  # 95% interval inverting the t-test over replicates
    ci_high: float
    p_value: float  # paired t over replicates
    p_sign_flip: float  # its exact sign-flip companion (smallest possible p: 2 / 2**replicates)

    @property
    def sd(self) -> float:
        """The SD of the per-replicate pooled differences (what the design's power depends on)."""
        return float(np.std(self.differences, ddof=1))


def compare_pooled_rates(rates_a: np.ndarray | Sequence, rates_b: np.ndarray | Sequence, n_trials: int,
                   level: float = 0.95) -> PooledComparison:
    """The pooled test on success rates [replicates, levels] of a and of its reference b (see
    `pooled_differences`), its interval and its sign-flip companion."""
    a, b = np.asarray(rates_a, dtype=float), np.asarray(rates_b, dtype=float)
    d = pooled_differences(a, b)
    if d.ndim != 1 or d.size < 2:
        raise ValueError(f"a pooled comparison needs at least 2 replicates, got shape {a.shape}")
    mean_a, mean_b, n = a.mean(axis=-1), b.mean(axis=-1), n_trials * a.shape[-1]
    low, high = seed_t_interval(mean_a, mean_b, n, level)
    return PooledComparison(int(d.size), int(a.shape[-1]), tuple(float(x) for x in d), float(d.mean()), low, high,
                            float(seed_t_test(mean_a, mean_b, n)), float(sign_flip_test(d)))


# --- continuous scores (episode returns): means ------------------------------------------------------

WELCH_TEST = "Welch"  # two-sided Welch's t-test on two agents' episode returns


def _returns(values: np.ndarray | Sequence[float]) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.ndim != 1 or array.size == 0 or not np.isfinite(array).all():
        raise ValueError(f"need a non-empty 1-d array of finite returns, got shape {array.shape}")
    return array


def _per_seed(returns: np.ndarray | Sequence) -> np.ndarray:
    """[seeds, episodes] -> [seeds, episodes, 1], the shape of 0/1 outcomes the bootstrap works on."""
    array = np.asarray(returns, dtype=float)
    if array.ndim != 2 or array.size == 0 or not np.isfinite(array).all():
        raise ValueError(f"need finite returns [seeds, episodes], got shape {array.shape}")
    return array[:, :, None]


def normalized(returns: np.ndarray | float, reference: tuple[float, float]) -> np.ndarray | float:
    """D4RL's normalised score: 100 * (R - random) / (expert - random)."""
    low, high = reference
    if not high > low:
        raise ValueError(f"reference returns need expert > random, got {reference}")
    scaled = 100.0 * (np.asarray(returns, dtype=float) - low) / (high - low)
    return float(scaled) if np.ndim(scaled) == 0 else scaled


def agent_interval(returns: Sequence[float], level: float = 0.95, n_boot: int = 4000,
                   seed: int = BOOTSTRAP_SEED) -> tuple[float, float, float]:
    """(mean return, low, high): percentile bootstrap over one agent's episodes."""
    return seed_bootstrap_interval(_per_seed([_returns(returns)]), level, n_boot, seed)


def seed_interval(returns: np.ndarray | Sequence, level: float = 0.95, n_boot: int = 4000,
                  seed: int = BOOTSTRAP_SEED) -> tuple[float, float, float]:
    """(mean over seeds of the mean return, low, high): bootstrap over seeds, then episodes."""
    return seed_bootstrap_interval(_per_seed(returns), level, n_boot, seed)


def welch_test(a: Sequence[float], b: Sequence[float]) -> tuple[float, float]:
    """Welch's two-sided t-test: (t, p), t > 0 when a's mean return is higher.

    Two agents whose returns do not vary at all (a deterministic env and policy repeat one episode) have
    no sampling spread: equal means give t = 0, p = 1, different ones t = +-inf, p = 0.
    """
    x, y = _returns(a), _returns(b)
    if x.size < 2 or y.size < 2:
        raise ValueError("Welch's test needs at least 2 episodes per agent")
    if x.var() == 0.0 and y.var() == 0.0:
        if x.mean() == y.mean():
            return 0.0, 1.0
        return math.copysign(math.inf, x.mean() - y.mean()), 0.0
    result = ttest_ind(x, y, equal_var=False)
    return float(result.statistic), float(result.pvalue)


@dataclass(frozen=True)
class AgentReturnComparison:
    """One agent (a) against its paired reference (b, BC), by Welch's t-test on episode returns."""

    mean_a: float
    mean_b: float
    n_a: int
    n_b: int
    t: float
    p: float

    @property
    def difference(self) -> float:
        return self.mean_a - self.mean_b

    @property
    def stars(self) -> str:
        return stars(self.p)


def compare_means(a: Sequence[float], b: Sequence[float]) -> AgentReturnComparison:
    """Agent a against agent b (episode returns of each)."""
    x, y = _returns(a), _returns(b)
    t, p = welch_test(x, y)
    return AgentReturnComparison(float(x.mean()), float(y.mean()), x.size, y.size, t, p)


def seed_t(means_a: Sequence[float], means_b: Sequence[float], level: float = 0.95) -> tuple[float, float, float]:
    """Paired t-test on per-seed mean returns: (p, low, high), two-sided, with the interval of the mean
    difference that inverts it. All differences equal (no spread to estimate): p = 1 and a point interval
    if they are 0, else p = 0."""
    d = np.asarray(means_a, dtype=float) - np.asarray(means_b, dtype=float)
    if d.ndim != 1 or d.size < 2:
        raise ValueError("a method comparison needs at least 2 paired seeds (one seed: compare_means)")
    mean, se = float(d.mean()), float(d.std(ddof=1) / math.sqrt(d.size))
    if se == 0.0:
        return (1.0 if mean == 0.0 else 0.0), mean, mean
    p = float(2.0 * student_t.sf(abs(mean) / se, d.size - 1))
    half = float(student_t.ppf(0.5 + level / 2.0, d.size - 1) * se)
    return p, mean - half, mean + half


def compare_paired_means(a: np.ndarray | Sequence, b: np.ndarray | Sequence, n_boot: int = 4000,
                         seed: int = BOOTSTRAP_SEED) -> MethodComparison:
    """Method a against method b, returns [seeds, episodes] each, row s = training seed s of both (paired:
    the same data and reset seeds). As for success, the seed is the unit: `rates_*` are the per-seed mean
    returns, `p_value` and `ci_*` the paired t-test over seeds (`seed_t`), `p_sign_flip` the exact sign-flip
    test, `boot_*` the paired bootstrap over seeds and episodes (descriptive)."""
    x, y = _per_seed(a), _per_seed(b)
    comparison = compare_paired_rates(x, y, n_boot, seed)  # the sign-flip test and the paired bootstrap
    p, low, high = seed_t(comparison.rates_a, comparison.rates_b)
    return dataclasses.replace(comparison, p_value=p, ci_low=low, ci_high=high)


def compare_pooled_means(a: np.ndarray | Sequence, b: np.ndarray | Sequence, level: float = 0.95) -> PooledComparison:
    """The pooled test on mean returns [replicates, levels] of a and of its reference b: per replicate the mean
    over the levels of the paired differences (`pooled_differences`), then the paired t over
    replicates (`seed_t`, no binomial floor) with its interval, and the exact sign-flip test beside it."""
    d = pooled_differences(a, b)
    if d.ndim != 1 or d.size < 2:
        raise ValueError(f"a pooled comparison needs at least 2 replicates, got {d.size}")
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    p, low, high = seed_t(x.mean(axis=-1), y.mean(axis=-1), level)
    return PooledComparison(int(d.size), int(x.shape[-1]), tuple(float(v) for v in d), float(d.mean()), low, high,
                            p, float(sign_flip_test(d)))
