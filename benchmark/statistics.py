"""Statistics for binary success outcomes: intervals and two-agent comparisons."""

from __future__ import annotations

from statsmodels.stats.proportion import proportion_confint


def wilson_interval(n_success: int, n_trials: int, alpha: float = 0.05) -> tuple[float, float]:
    """Wilson score interval for a success rate (sound at n = 48 near 0 and 1, unlike Wald)."""
    if n_trials <= 0:
        return (0.0, 1.0)
    low, high = proportion_confint(n_success, n_trials, alpha=alpha, method="wilson")
    return float(low), float(high)
