"""Speed benchmarks (`python -m benchmark.perf.<name>`): ratios against baselines measured in the same run."""
