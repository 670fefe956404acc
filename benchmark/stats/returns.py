"""Statistics for episode returns (tasks scored by return): means, intervals, agent and method tests.

The same two kinds of claim as for success (`benchmark.stats.statistics`), kept apart:

- About one trained agent: its episodes (one per reset seed of the task's fixed plan) are the sample.
  Interval: percentile bootstrap over episodes. Test against another agent: Welch's t-test (unequal
  variances; returns are continuous and their spread differs a lot between agents). With 10 episodes
  and returns that are often bimodal (the robot falls or it does not) the t-test is approximate.
- About a method (several training seeds): the seed is the unit. Test: a paired t-test on the
  per-seed mean returns (the seed t-test of `benchmark.stats.statistics` without its binomial variance floor,
  which means nothing for returns) with the interval that inverts it; beside it the exact sign-flip test
  (smallest p with k seeds: 2 / 2**k). Descriptive interval: the two-stage bootstrap over seeds, then
  episodes within a seed. The bootstrap and the sign-flip test are `benchmark.stats.statistics`' own, run on
  arrays [seeds, episodes, 1] (an episode plays the part of an initial condition, its return the part
  of the outcome).

D4RL-normalised return: 100 * (R - random) / (expert - random) with the task's reference returns
(`spec.reference_returns`, e.g. the gym family's D4RL constants).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.stats import t as student_t
from scipy.stats import ttest_ind

from benchmark.stats import statistics as st

WELCH_TEST = "Welch"  # two-sided Welch's t-test on two agents' episode returns


def _returns(values: np.ndarray | Sequence[float]) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.ndim != 1 or array.size == 0 or not np.isfinite(array).all():
        raise ValueError(f"need a non-empty 1-d array of finite returns, got shape {array.shape}")
    return array


def _per_seed(returns: np.ndarray | Sequence) -> np.ndarray:
    """[seeds, episodes] -> [seeds, episodes, 1], the shape benchmark.stats.statistics works on."""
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
                   seed: int = st.BOOTSTRAP_SEED) -> tuple[float, float, float]:
    """(mean return, low, high): percentile bootstrap over one agent's episodes."""
    return st.seed_bootstrap_interval(_per_seed([_returns(returns)]), level, n_boot, seed)


def seed_interval(returns: np.ndarray | Sequence, level: float = 0.95, n_boot: int = 4000,
                  seed: int = st.BOOTSTRAP_SEED) -> tuple[float, float, float]:
    """(mean over seeds of the mean return, low, high): bootstrap over seeds, then episodes."""
    return st.seed_bootstrap_interval(_per_seed(returns), level, n_boot, seed)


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
        return st.stars(self.p)


def compare_agents(a: Sequence[float], b: Sequence[float]) -> AgentReturnComparison:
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
        raise ValueError("a method comparison needs at least 2 paired seeds (one seed: compare_agents)")
    mean, se = float(d.mean()), float(d.std(ddof=1) / math.sqrt(d.size))
    if se == 0.0:
        return (1.0 if mean == 0.0 else 0.0), mean, mean
    p = float(2.0 * student_t.sf(abs(mean) / se, d.size - 1))
    half = float(student_t.ppf(0.5 + level / 2.0, d.size - 1) * se)
    return p, mean - half, mean + half


def compare_methods(a: np.ndarray | Sequence, b: np.ndarray | Sequence, n_boot: int = 4000,
                    seed: int = st.BOOTSTRAP_SEED) -> st.MethodComparison:
    """Method a against method b, returns [seeds, episodes] each, row s = training seed s of both (paired:
    the same data and reset seeds). As for success, the seed is the unit: `rates_*` are the per-seed mean
    returns, `p_value` and `ci_*` the paired t-test over seeds (`seed_t`), `p_sign_flip` the exact sign-flip
    test, `boot_*` the paired bootstrap over seeds and episodes (descriptive)."""
    x, y = _per_seed(a), _per_seed(b)
    comparison = st.compare_methods(x, y, n_boot, seed)  # the sign-flip test and the paired bootstrap
    p, low, high = seed_t(comparison.rates_a, comparison.rates_b)
    return dataclasses.replace(comparison, p_value=p, ci_low=low, ci_high=high)


def compare_pooled(a: np.ndarray | Sequence, b: np.ndarray | Sequence, level: float = 0.95) -> st.PooledComparison:
    """The pooled test on mean returns [replicates, levels] of a and of its reference b: per replicate the mean
    over the levels of the paired differences (`statistics.pooled_differences`), then the paired t over
    replicates (`seed_t`, no binomial floor) with its interval, and the exact sign-flip test beside it."""
    d = st.pooled_differences(a, b)
    if d.ndim != 1 or d.size < 2:
        raise ValueError(f"a pooled comparison needs at least 2 replicates, got {d.size}")
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    p, low, high = seed_t(x.mean(axis=-1), y.mean(axis=-1), level)
    return st.PooledComparison(int(d.size), int(x.shape[-1]), tuple(float(v) for v in d), float(d.mean()), low, high,
                               p, float(st.sign_flip_test(d)))


def cell_metrics(returns: Sequence[float], reference: tuple[float, float] | None) -> dict[str, float]:
    """A return-scored cell's metrics (names.RETURN_METRICS; the D4RL score only with reference returns)."""
    from benchmark import names

    values = _returns(returns)
    mean, low, high = agent_interval(values)
    out = {names.M_MEAN_RETURN: mean, names.M_RETURN_STD: float(values.std()), names.M_RETURN_CI_LOW: low,
           names.M_RETURN_CI_HIGH: high}
    if reference is not None:
        out[names.M_D4RL_SCORE] = float(normalized(mean, reference))
    return out
