"""Pin the numeric settings before any test touches torch (as every entry point does)."""

import baselines  # noqa: F401  (importing it pins baselines.numerics)
