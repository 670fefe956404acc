"""benchmark.stats.statistics against statsmodels and scipy, and the paper's headline numbers."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.stats import boschloo_exact, ttest_ind, ttest_rel
from scipy.stats import t as t_dist
from statsmodels.stats.multitest import multipletests
from statsmodels.stats.proportion import proportion_confint, proportions_ztest

from benchmark.stats import statistics as st

N = 48


def _star_boundary_cases() -> list[tuple[int, int]]:
    """Pairs (a, b) of 48 whose z-test p-values fall just either side of each star threshold."""
    cases = []
    for threshold, _ in st.STAR_LEVELS:
        best_below = best_above = None
        for a, b in itertools.product(range(N + 1), repeat=2):
            p = proportions_ztest([a, b], [N, N])[1] if 0 < a + b < 2 * N else 1.0
            if p < threshold and (best_below is None or p > best_below[0]):
                best_below = (p, a, b)
            if p >= threshold and (best_above is None or p < best_above[0]):
                best_above = (p, a, b)
        cases += [best_below[1:], best_above[1:]]
    return cases


CASES = [(40, 11), (23, 8), (8, 3), (11, 40), (1, 0), (48, 0), (0, 48), (47, 48), (24, 24), (30, 17)]
CASES += _star_boundary_cases()


@pytest.mark.parametrize(("a", "b"), CASES)
def test_ztest_equals_statsmodels(a: int, b: int) -> None:
    z, p = st.two_proportion_ztest(a, N, b, N)
    z_ref, p_ref = proportions_ztest([a, b], [N, N])
    assert z == pytest.approx(z_ref, rel=1e-12, abs=1e-12)
    assert p == pytest.approx(p_ref, rel=1e-9, abs=1e-300)
    assert st.stars(p) == st.stars(p_ref)


def test_star_boundaries_cover_every_level() -> None:
    """The boundary cases really straddle each threshold, so the table above exercises every star."""
    marks = {st.stars(st.two_proportion_ztest(a, N, b, N)[1]) for a, b in _star_boundary_cases()}
    assert marks == {"****", "***", "**", "*", "ns"}


def test_unequal_sample_sizes_equal_statsmodels() -> None:
    z, p = st.two_proportion_ztest(7, 20, 30, 48)
    z_ref, p_ref = proportions_ztest([7, 30], [20, 48])
    assert (z, p) == pytest.approx((z_ref, p_ref), rel=1e-12)


@pytest.mark.parametrize(("a", "b"), [(0, 0), (48, 48)])
def test_degenerate_tables_are_ns_with_p_one(a: int, b: int) -> None:
    z, p = st.two_proportion_ztest(a, N, b, N)
    assert (z, p) == (0.0, 1.0)
    assert st.stars(p) == "ns"
    comparison = st.compare_proportions(a, N, b, N)
    assert comparison.p_exact == pytest.approx(1.0)
    assert comparison.stars_z == comparison.stars_exact == "ns"


def test_paper_headline_pairs() -> None:
    cube = st.compare_proportions(40, N, 11, N)  # GraspCube 83% vs 23%
    coin = st.compare_proportions(23, N, 8, N)  # GraspCoin 48% vs 17%
    gear = st.compare_proportions(8, N, 3, N)  # GearInsertion 17% vs 6%
    assert cube.stars_z == "****" and cube.z == pytest.approx(5.93, abs=0.005)
    assert coin.stars_z == "***" and coin.p_z == pytest.approx(0.00106, abs=5e-6)
    assert gear.stars_z == "ns" and gear.p_z == pytest.approx(0.109, abs=5e-4)


def test_stars_thresholds_are_strict() -> None:
    assert [st.stars(p) for p in (0.0009, 0.001, 0.0099, 0.01, 0.049, 0.05, 0.099, 0.1, 1.0)] == [
        "****", "***", "***", "**", "**", "*", "*", "ns", "ns"]


@pytest.mark.parametrize(("k", "n"), [(0, 48), (1, 48), (11, 48), (24, 48), (47, 48), (48, 48), (3, 7)])
def test_wilson_equals_statsmodels(k: int, n: int) -> None:
    assert st.wilson_interval(k, n) == pytest.approx(proportion_confint(k, n, method="wilson"), abs=1e-15)


@pytest.mark.parametrize(("a", "b"), [(40, 11), (8, 3), (1, 0), (0, 48)])
def test_exact_test_is_boschloo(a: int, b: int) -> None:
    expected = boschloo_exact([[a, b], [N - a, N - b]], alternative="two-sided").pvalue
    assert st.exact_test(a, N, b, N) == pytest.approx(min(1.0, expected))


def test_exact_test_is_more_cautious_than_z_near_zero() -> None:
    """The reason it is there: 3 of 48 against 0 of 48 is 'significant' for z (p < 0.1) only."""
    comparison = st.compare_proportions(3, N, 0, N)
    assert comparison.stars_z != "ns"
    assert comparison.stars_exact == "ns"


def test_bad_counts_raise() -> None:
    with pytest.raises(ValueError):
        st.two_proportion_ztest(49, 48, 0, 48)
    with pytest.raises(ValueError):
        st.exact_test(1, 0, 0, 48)


def test_holm_equals_statsmodels() -> None:
    p = [0.01, 0.04, 0.03, 0.005, 0.2, 0.04]
    assert st.holm(p) == pytest.approx(list(multipletests(p, method="holm")[1]))
    assert st.holm([]) == []


def _outcomes(rates: list[float], rng: np.random.Generator) -> np.ndarray:
    return (rng.random((len(rates), 16, 3)) < np.array(rates)[:, None, None]).astype(float)


def test_per_seed_rates_and_bootstrap_interval() -> None:
    rng = np.random.default_rng(1)
    outcomes = _outcomes([0.2, 0.5, 0.8], rng)
    rates = st.per_seed_rates(outcomes)
    assert rates == pytest.approx(outcomes.reshape(3, -1).mean(axis=1))
    mean, low, high = st.seed_bootstrap_interval(outcomes)
    assert mean == pytest.approx(rates.mean())
    assert low < mean < high
    # Seeds that disagree widen the interval beyond what pooling 144 trials as independent would give.
    pooled_low, pooled_high = st.wilson_interval(int(outcomes.sum()), outcomes.size)
    assert high - low > pooled_high - pooled_low
    # Deterministic: the same outcomes give the same interval.
    assert st.seed_bootstrap_interval(outcomes) == (mean, low, high)


def test_bootstrap_of_identical_seeds_has_zero_width_at_constant_outcomes() -> None:
    outcomes = np.ones((3, 16, 3))
    assert st.seed_bootstrap_interval(outcomes) == (1.0, 1.0, 1.0)


def test_sign_flip_test_is_exact() -> None:
    assert st.sign_flip_test([0.1, 0.2, 0.3]) == pytest.approx(2 / 8)  # only all-+ and all-- as extreme
    assert st.sign_flip_test([0.0, 0.0]) == 1.0
    assert st.sign_flip_test([0.5, 0.4, 0.3, 0.2, 0.1, 0.3]) == pytest.approx(2 / 64)
    assert st.sign_flip_test([0.1, -0.1]) == 1.0


def test_compare_methods_pairs_by_seed() -> None:
    rng = np.random.default_rng(2)
    a = _outcomes([0.9] * 6, rng)
    b = _outcomes([0.2] * 6, rng)
    result = st.compare_paired_rates(a, b)
    assert result.n_seeds == 6
    assert result.mean_difference == pytest.approx(a.mean() - b.mean())
    assert result.ci_low < result.mean_difference < result.ci_high
    assert result.ci_low > 0 and result.boot_low > 0
    assert result.p_value < 0.001 and result.stars == "****"
    assert result.p_sign_flip == pytest.approx(2 / 64)
    # Two seeds: the sign-flip test can never go below 1/2, the t-test can when the seeds agree.
    two = st.compare_paired_rates(a[:2], b[:2])
    assert two.p_sign_flip == 1.0 / 2
    assert st.seed_t_test([0.9, 0.85], [0.1, 0.12], 48) < 0.05
    assert math.isclose(st.compare_paired_rates(a, a).mean_difference, 0.0)
    assert st.compare_paired_rates(a, a).p_value == 1.0


def test_compare_methods_rejects_unpaired_shapes() -> None:
    with pytest.raises(ValueError):
        st.compare_paired_rates(np.ones((3, 16, 3)), np.ones((2, 16, 3)))
    with pytest.raises(ValueError):
        st.compare_paired_rates(np.ones((1, 16, 3)), np.ones((1, 16, 3)))


# --- the seed t-test and its interval ----------------------------------------------------------------

def test_seed_t_test_is_the_paired_t_test() -> None:
    a, b = [0.5, 0.6, 0.55, 0.7, 0.4], [0.4, 0.45, 0.5, 0.5, 0.42]
    assert st.seed_t_test(a, b, 48) == pytest.approx(ttest_rel(a, b).pvalue, rel=1e-12)
    low, high = st.seed_t_interval(a, b, 48)
    d = np.subtract(a, b)
    ref = t_dist.interval(0.95, len(d) - 1, loc=d.mean(), scale=d.std(ddof=1) / math.sqrt(len(d)))
    assert (low, high) == pytest.approx(ref, rel=1e-12)
    # paired: the unpaired test on the same rates sees the seed spread and finds nothing
    a, b = [0.2, 0.5, 0.9, 0.35], [0.1, 0.42, 0.78, 0.27]
    assert st.seed_t_test(a, b, 48) < 0.01 < 0.5 < ttest_ind(a, b).pvalue
    # one p-value per row of a batch, the same as one by one
    batch = np.array([a, b, a])
    np.testing.assert_allclose(st.seed_t_test(batch, batch[::-1], 48),
                               [st.seed_t_test(x, y, 48) for x, y in zip(batch, batch[::-1], strict=True)])


def test_seed_t_interval_inverts_the_test() -> None:
    rng = np.random.default_rng(5)
    for _ in range(200):
        k = int(rng.integers(2, 8))
        a, b = rng.integers(0, 49, k) / 48, rng.integers(0, 49, k) / 48
        low, high = st.seed_t_interval(a, b, 48)
        assert (st.seed_t_test(a, b, 48) < 0.05) == (not low <= 0 <= high)


def test_seed_t_test_with_equal_differences_uses_the_trials() -> None:
    """Two seeds that both gain exactly 2 of 48 prove no zero variance: the binomial variance stands in."""
    p = st.seed_t_test([0.5, 0.5], [0.5 - 2 / 48, 0.5 - 2 / 48], 48)
    assert 0.5 < p < 1.0
    assert st.seed_t_test([1.0, 1.0, 1.0], [0.0, 0.0, 0.0], 48) < 0.001  # all against none, three times
    assert st.seed_t_test([0.0, 0.0], [0.0, 0.0], 48) == 1.0


def test_comparison_bootstrap_is_paired() -> None:
    """Kills an unpaired bootstrap: b is a with one trial per seed flipped, the seeds far apart. Paired,
    the difference is precisely known; unpaired, the seed-to-seed spread would swamp it."""
    rng = np.random.default_rng(3)
    a = _outcomes([0.1, 0.5, 0.9, 0.3, 0.7], rng)
    b = a.copy()
    for s in range(5):  # one success fewer per seed
        ic, trial = np.argwhere(b[s] == 1)[0]
        b[s, ic, trial] = 0
    m = st.compare_paired_rates(a, b)
    assert m.mean_difference == pytest.approx(1 / 48)
    assert 0 < m.boot_high - m.boot_low < 0.06  # unpaired resampling: about 0.4 wide
    assert m.boot_low > 0


def test_comparison_bootstrap_is_95_percent() -> None:
    """Against a constant b the paired bootstrap draws exactly what the one-method bootstrap draws (same
    generator, same order), so their 95% intervals are equal."""
    rng = np.random.default_rng(4)
    a = _outcomes([0.2, 0.5, 0.7], rng)
    m = st.compare_paired_rates(a, np.zeros_like(a))
    _, low, high = st.seed_bootstrap_interval(a, level=0.95)
    assert (m.boot_low, m.boot_high) == pytest.approx((low, high), abs=1e-12)


def test_seed_bootstrap_resamples_initial_conditions() -> None:
    """Identical seeds, but half the initial conditions always succeed and half never: only resampling the
    initial conditions can show that 16 placements leave the rate uncertain."""
    outcomes = np.zeros((4, 16, 3))
    outcomes[:, :8] = 1.0
    mean, low, high = st.seed_bootstrap_interval(outcomes)
    assert mean == 0.5
    assert high - low > 0.15  # 64 placements drawn per replicate: about 0.375-0.625; without, 0 wide


def test_seed_bootstrap_interval_is_95_percent_by_default() -> None:
    """Coverage at 10 seeds (where the bootstrap is about right): the default level is 95%, not 80%."""
    rng = np.random.default_rng(6)
    covered = []
    for _ in range(150):
        p = np.clip(0.5 + 0.1 * rng.standard_normal(10), 0, 1)
        outcomes = (rng.random((10, 16, 3)) < p[:, None, None]).astype(float)
        _, low, high = st.seed_bootstrap_interval(outcomes, n_boot=1000)
        covered.append(low <= 0.5 <= high)
    assert np.mean(covered) >= 0.88  # an 80% interval covers about 78% here
