"""benchmark.stats.statistics of episode returns (means) against scipy and by construction."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import ttest_ind, ttest_rel

from benchmark.stats import statistics as st
from benchmark.stats.scores import RETURN


def _agents(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.normal(3000, 300, 10), np.concatenate([rng.normal(2500, 900, 7), rng.normal(60, 5, 3)])


def test_welch_equals_scipy() -> None:
    a, b = _agents()
    t, p = st.welch_test(a, b)
    expected = ttest_ind(a, b, equal_var=False)
    assert (t, p) == pytest.approx((expected.statistic, expected.pvalue), rel=1e-12)
    assert t > 0 and st.welch_test(b, a)[0] == pytest.approx(-t)


def test_welch_without_spread() -> None:
    assert st.welch_test([5.0, 5.0, 5.0], [5.0, 5.0]) == (0.0, 1.0)
    assert st.welch_test([6.0, 6.0], [5.0, 5.0]) == (math.inf, 0.0)
    assert st.welch_test([4.0, 4.0], [5.0, 5.0]) == (-math.inf, 0.0)


@pytest.mark.parametrize("bad", [[], [1.0], [1.0, math.nan], [[1.0, 2.0]]])
def test_bad_returns_are_refused(bad) -> None:
    with pytest.raises(ValueError):
        st.welch_test(bad, [1.0, 2.0, 3.0])


def test_agent_comparison() -> None:
    a, b = _agents()
    c = st.compare_means(a, b)
    assert (c.mean_a, c.mean_b, c.n_a, c.n_b) == (pytest.approx(a.mean()), pytest.approx(b.mean()), 10, 10)
    assert c.difference == pytest.approx(a.mean() - b.mean())
    assert c.stars == st.stars(c.p)


def test_agent_interval_brackets_the_mean_and_is_reproducible() -> None:
    a, _ = _agents()
    mean, low, high = st.agent_interval(a)
    assert mean == pytest.approx(a.mean()) and low < mean < high
    assert st.agent_interval(a) == (mean, low, high)
    # a bootstrap of the mean: about 2 standard errors either side
    se = a.std(ddof=1) / math.sqrt(a.size)
    assert 1.2 * se < (high - low) / 2 < 3 * se


def test_method_comparison_is_the_paired_t_test_over_seeds() -> None:
    rng = np.random.default_rng(1)
    a = rng.normal(3000, 400, (5, 10)) + rng.normal(0, 300, (5, 1))
    b = rng.normal(2000, 800, (5, 10))
    m = st.compare_paired_means(a, b)
    expected = ttest_rel(a.mean(1), b.mean(1))
    assert m.p_value == pytest.approx(expected.pvalue, rel=1e-10)
    assert m.rates_a == pytest.approx(tuple(a.mean(1))) and m.n_seeds == 5
    assert m.ci_low < m.mean_difference < m.ci_high
    assert m.p_sign_flip == pytest.approx(st.sign_flip_test(a.mean(1) - b.mean(1)))
    assert m.p_sign_flip >= 2 / 2**5
    # the t interval excludes 0 exactly when p < 0.05
    assert (m.ci_low > 0 or m.ci_high < 0) == (m.p_value < 0.05)


def test_method_comparison_with_equal_differences() -> None:
    a = np.full((3, 4), 10.0)
    assert st.compare_paired_means(a, a).p_value == 1.0
    assert st.compare_paired_means(a + 1.0, a).p_value == 0.0
    with pytest.raises(ValueError):
        st.compare_paired_means(a[:1], a[:1])


def test_seed_interval_over_seeds_and_episodes() -> None:
    rng = np.random.default_rng(2)
    returns = rng.normal(1000, 200, (4, 10))
    mean, low, high = st.seed_interval(returns)
    assert mean == pytest.approx(returns.mean()) and low < mean < high


def test_d4rl_normalisation() -> None:
    hopper = (-20.272305, 3234.3)
    assert st.normalized(3234.3, hopper) == pytest.approx(100.0)
    assert st.normalized(-20.272305, hopper) == pytest.approx(0.0)
    assert st.normalized(np.array([1607.0]), hopper) == pytest.approx([50.0], abs=0.01)
    with pytest.raises(ValueError):
        st.normalized(1.0, (1.0, 1.0))


def test_cell_metrics() -> None:
    from benchmark import names

    returns = [3000.0, 3100.0, 2900.0, 3200.0]
    metrics = RETURN.cell_metrics(returns, (-20.272305, 3234.3))
    assert metrics[names.M_MEAN_RETURN] == pytest.approx(3050.0)
    assert metrics[names.M_RETURN_STD] == pytest.approx(np.std(returns))
    assert metrics[names.M_RETURN_CI_LOW] < 3050.0 < metrics[names.M_RETURN_CI_HIGH]
    assert metrics[names.M_D4RL_SCORE] == pytest.approx(st.normalized(3050.0, (-20.272305, 3234.3)))
    assert names.M_D4RL_SCORE not in RETURN.cell_metrics(returns, None)
