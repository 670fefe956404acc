"""The method-level tests' false-positive rate and power, by simulation through benchmark.stats.statistics.

The issue's design: 48 trials per agent, per-seed success probability varying with SD 0.10 across
training seeds, 2000 replications; equal methods at 50% for the false-positive rate, +15 points (50% ->
65%) for the power. Run with `-s` to see the table. The bounds leave room for Monte Carlo error (the
standard error of a 5% rate over 2000 replications is 0.5 points).
"""

from __future__ import annotations

import numpy as np
import pytest

from benchmark.stats import power as pw
from benchmark.stats import statistics as st

SEED_SD = 0.10
N_TRIALS = 48
GAIN = 0.15


def _rates(seeds: int) -> dict[str, tuple[float, float]]:
    """test -> (false-positive rate at equal methods, power at +15 points)."""
    design = pw.Design(seeds, N_TRIALS, 0.5, SEED_SD)
    return {test: (pw.rejection_rate(design, 0.0, test), pw.rejection_rate(design, GAIN, test)) for test in pw.TESTS}


@pytest.fixture(scope="module")
def table() -> dict[int, dict[str, tuple[float, float]]]:
    rates = {k: _rates(k) for k in (2, 3, 5, 10)}
    print(f"\n{pw.REPLICATIONS} replications, {N_TRIALS} trials per agent, seed SD {SEED_SD}, BC at 50%:")
    for k, by_test in rates.items():
        print(f"  {k:2d} seeds: " + "; ".join(f"{test}: false positives {fp:.3f}, power at +15 pts {power:.3f}"
                                               for test, (fp, power) in by_test.items()))
    return rates


def test_seed_t_test_holds_its_level(table) -> None:
    for k, by_test in table.items():
        false_positives, _ = by_test[st.SEED_T_TEST]
        assert false_positives <= 0.07, f"{k} seeds"
    assert table[10][st.SEED_T_TEST][0] >= 0.035  # not trivially conservative where it has the df


def test_seed_t_test_rejects_with_five_seeds_where_sign_flip_cannot(table) -> None:
    assert table[5][st.SIGN_FLIP_TEST] == (0.0, 0.0)  # its smallest p with 5 seeds is 2/32 = 0.0625
    assert table[5][st.SEED_T_TEST][1] > 0.25
    # with 10 seeds both have the degrees of freedom; the t-test is at least as powerful
    assert table[10][st.SIGN_FLIP_TEST][1] > 0.6
    assert table[10][st.SEED_T_TEST][1] >= table[10][st.SIGN_FLIP_TEST][1] - 0.01
    assert [table[k][st.SEED_T_TEST][1] for k in (2, 3, 5, 10)] == sorted(table[k][st.SEED_T_TEST][1]
                                                                           for k in (2, 3, 5, 10))


def _outcomes(rng: np.random.Generator, replications: int, seeds: int) -> np.ndarray:
    """Trials [replications, seeds, 16 initial conditions, 3] of equal methods at 50%."""
    p = np.clip(0.5 + SEED_SD * rng.standard_normal((replications, seeds)), 0, 1)
    return (rng.random((replications, seeds, 16, 3)) < p[..., None, None]).astype(float)


def test_paired_bootstrap_and_one_agent_z_test_are_not_evidence() -> None:
    """Why the report does not print them as tests: with equal methods they 'find' a difference far more
    often than 5% (the issue measured 13% for the bootstrap at 2 seeds and 25% for the z-test)."""
    rng = np.random.default_rng(0)
    a, b = _outcomes(rng, 400, 2), _outcomes(rng, 400, 2)
    excludes = np.mean([not (m.boot_low <= 0 <= m.boot_high)
                        for m in (st.compare_paired_rates(x, y, n_boot=1000) for x, y in zip(a, b, strict=True))])
    z_rejects = np.mean([st.two_proportion_ztest(int(x[0].sum()), N_TRIALS, int(y[0].sum()), N_TRIALS)[1] < 0.05
                         for x, y in zip(a, b, strict=True)])
    t_rejects = np.mean([st.compare_paired_rates(x, y, n_boot=10).p_value < 0.05 for x, y in zip(a, b, strict=True)])
    print(f"\nequal methods, 2 seeds, 400 replications: paired bootstrap excludes 0 in {excludes:.3f}, "
          f"one agent's z-test rejects in {z_rejects:.3f}, the seed t-test in {t_rejects:.3f}")
    assert excludes > 0.08
    assert z_rejects > 0.15
    assert t_rejects <= 0.06


def test_planner_answers_are_deterministic_and_consistent() -> None:
    design = pw.Design(5, N_TRIALS, 0.5, SEED_SD)
    effect = pw.detectable_effect(design)
    assert effect is not None and 0.2 < effect < 0.4
    assert pw.rejection_rate(design, effect) >= pw.POWER > pw.rejection_rate(design, effect - 0.01)
    needed = pw.seeds_needed(GAIN, N_TRIALS, 0.5, SEED_SD)
    assert pw.rejection_rate(pw.Design(needed, N_TRIALS, 0.5, SEED_SD), GAIN) >= pw.POWER
    assert pw.rejection_rate(pw.Design(needed - 1, N_TRIALS, 0.5, SEED_SD), GAIN) < pw.POWER
    # More trials per agent shrink only the binomial part of the variance: fewer seeds, never more.
    assert pw.seeds_needed(GAIN, 4 * N_TRIALS, 0.5, SEED_SD) <= needed
    # Two seeds cannot detect even the largest gain with power 0.8.
    assert pw.detectable_effect(pw.Design(2, N_TRIALS, 0.5, SEED_SD)) is None
    assert pw.detectable_effect.__wrapped__(design) == effect  # same answer without the cache


def test_agent_planner_is_exact_for_fisher_and_bounds_boschloo() -> None:
    """The per-agent 'detects (80%)' column: Fisher's rejection region computed all at once equals scipy's
    test table by table, its power equals a direct sum, and Boschloo never rejects less than Fisher."""
    from scipy.stats import binom, boschloo_exact, fisher_exact

    region = pw._fisher_rejects(N_TRIALS, N_TRIALS, pw.ALPHA)
    rng = np.random.default_rng(1)
    for x, y in rng.integers(0, N_TRIALS + 1, (150, 2)):
        p = fisher_exact([[x, y], [N_TRIALS - x, N_TRIALS - y]]).pvalue
        assert region[x, y] == (p < pw.ALPHA and x > y)
    for x, y in ((20, 10), (12, 4), (30, 19), (5, 0)):
        if region[x, y]:
            assert boschloo_exact([[x, y], [N_TRIALS - x, N_TRIALS - y]]).pvalue < pw.ALPHA
    direct = sum(binom.pmf(x, N_TRIALS, 0.45) * binom.pmf(y, N_TRIALS, 0.2)
                 for x in range(N_TRIALS + 1) for y in range(N_TRIALS + 1) if region[x, y])
    assert pw.fisher_power(N_TRIALS, N_TRIALS, 0.2, 0.25) == pytest.approx(direct, rel=1e-12)
    gain = pw.agent_detectable_effect(N_TRIALS, N_TRIALS, 0.2)
    assert pw.fisher_power(N_TRIALS, N_TRIALS, 0.2, gain) >= pw.POWER > pw.fisher_power(N_TRIALS, N_TRIALS, 0.2,
                                                                                          gain - 0.005)
    print(f"\none agent of {N_TRIALS} trials against BC at 20%: detects +{100 * gain:.0f} pts with power 0.8 "
          f"(at BC 6%: +{100 * pw.agent_detectable_effect(N_TRIALS, N_TRIALS, 0.06):.0f}, at 50%: "
          f"+{100 * pw.agent_detectable_effect(N_TRIALS, N_TRIALS, 0.5):.0f})")


# --- the pooled test of the declared claims (benchmark.stats.statistics.pooled_t_test) --------------------------

POOLED_BASE = (0.58, 0.60, 0.65, 0.60, 0.62)  # BC's rates at GraspCube's five sizes in the paper record
POOLED_GAIN = 0.054  # a uniform gain at every size, the issue's +5.4 points


def _naive_pooled_p(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The mutation the pooled test must not be: a t-test over all replicates x levels differences as if
    independent (it ignores which replicate each difference belongs to)."""
    from scipy.stats import t as student_t

    d = (a - b).reshape(a.shape[0], -1)
    se = d.std(axis=1, ddof=1) / np.sqrt(d.shape[1])
    return 2 * student_t.sf(np.abs(d.mean(axis=1)) / np.where(se > 0, se, np.inf), d.shape[1] - 1)


@pytest.fixture(scope="module")
def pooled_table() -> dict[tuple[int, float], dict[str, float]]:
    out = {}
    for k in (5, 10):
        for rho in (0.0, 0.5, 0.8):
            design = pw.PooledDesign(k, POOLED_BASE, N_TRIALS, SEED_SD, rho)
            a, b = pw.simulate_pooled_rates(design, 0.0)
            out[(k, rho)] = {
                "level": pw.pooled_rejection_rate(design, 0.0),
                "level sign-flip": pw.pooled_rejection_rate(design, 0.0, st.SIGN_FLIP_TEST),
                "power": pw.pooled_rejection_rate(design, POOLED_GAIN),
                "power sign-flip": pw.pooled_rejection_rate(design, POOLED_GAIN, st.SIGN_FLIP_TEST),
                "level ignoring replicates": float(np.mean(_naive_pooled_p(a, b) < pw.ALPHA)),
            }
    print(f"\npooled test over {len(POOLED_BASE)} sizes (BC at {', '.join(f'{r:.0%}' for r in POOLED_BASE)}), "
          f"{pw.REPLICATIONS} replications, {N_TRIALS} trials per agent, seed SD {SEED_SD}, "
          f"gain +{100 * POOLED_GAIN:.1f} pts at every size; rho = persistence of a seed's effect across sizes:")
    for (k, rho), row in out.items():
        print(f"  {k:2d} replicates, rho {rho:.1f}: " + "; ".join(f"{name} {v:.3f}" for name, v in row.items()))
    return out


def test_pooled_test_holds_its_level_with_and_without_persistence(pooled_table) -> None:
    for (k, rho), row in pooled_table.items():
        assert row["level"] <= 0.07, f"{k} replicates, rho {rho}"
        assert row["level sign-flip"] <= 0.07, f"{k} replicates, rho {rho}"
    assert pooled_table[(10, 0.0)]["level"] >= 0.035  # not trivially conservative


def test_pooled_test_has_power_and_ignoring_replicates_does_not_hold_the_level(pooled_table) -> None:
    for rho in (0.0, 0.5, 0.8):
        assert pooled_table[(10, rho)]["power"] > pooled_table[(5, rho)]["power"] > 0.1
        assert pooled_table[(5, rho)]["power sign-flip"] == 0.0  # 5 replicates: smallest p 2/32 > 0.05
    # persistence makes the replicate mean vary more: less power, never a broken level
    assert pooled_table[(10, 0.0)]["power"] > pooled_table[(10, 0.8)]["power"]
    assert pooled_table[(10, 0.8)]["level ignoring replicates"] > 0.12


def test_pooled_planner_matches_the_simulation() -> None:
    """The planner's analytic spread and noncentral t give the simulated power 0.8 (within Monte Carlo error)."""
    for k, rho in ((5, 0.5), (10, 0.0)):
        sd = pw.pooled_difference_sd(POOLED_BASE, N_TRIALS, SEED_SD, rho)
        gain = pw.t_detectable_difference(k, sd)
        power = pw.pooled_rejection_rate(pw.PooledDesign(k, POOLED_BASE, N_TRIALS, SEED_SD, rho), gain)
        assert 0.75 <= power <= 0.86, (k, rho, power)
        needed = pw.t_replicates_needed(gain, sd)
        assert needed == k
