"""A significance star carries its direction: a significant loss to BC must not read as a win."""

from __future__ import annotations

import numpy as np

from benchmark.stats import statistics as st
from reports.estimates import BELOW, Versus


def test_an_agent_below_bc_gets_minus_stars_one_above_plus() -> None:
    worse = Versus(st.compare_proportions(5, 48, 30, 48), None)
    better = Versus(st.compare_proportions(30, 48, 5, 48), None)
    assert worse.label() == f"z {BELOW}**** / B {BELOW}****" and better.label() == "z +**** / B +****"
    assert Versus(st.compare_proportions(20, 48, 21, 48), None).label() == "z ns / B ns"  # no direction without a star


def test_methods_over_seeds_and_returns_are_signed_too() -> None:
    rng = np.random.default_rng(0)
    low = (rng.random((5, 16, 3)) < 0.2).astype(float)
    high = (rng.random((5, 16, 3)) < 0.8).astype(float)
    assert Versus(None, st.compare_paired_rates(low, high)).label().startswith(f"t {BELOW}*")
    assert Versus(None, st.compare_paired_rates(high, low)).label().startswith("t +*")
    falls, runs = rng.normal(500, 50, 10), rng.normal(3000, 50, 10)
    assert Versus(st.compare_means(falls, runs), None).label() == f"W {BELOW}****"


def test_the_figures_say_what_the_sign_means() -> None:
    from reports.general_figures import STAR_NOTE

    assert f"{BELOW}** below BC" in STAR_NOTE and "+** above BC" in STAR_NOTE
