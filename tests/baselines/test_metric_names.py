"""baselines must not import benchmark, so it spells the CCIL metric names itself: they must agree."""

from baselines import ccil
from benchmark import names


def test_ccil_metric_names_match_the_record():
    assert ccil.METRICS == names.CCIL_METRICS
