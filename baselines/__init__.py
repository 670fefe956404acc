"""Imitation-learning methods: BC, NoiseBC and CCIL, and what they share.

Importing the package pins the numeric settings of this process (`baselines.numerics`) before any torch
kernel runs: every process that trains, labels or evaluates a policy imports it first.
"""

from baselines.numerics import pin as _pin

_pin()
