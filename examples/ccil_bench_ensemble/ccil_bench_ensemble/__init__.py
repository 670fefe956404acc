"""An example ccil-bench plugin: the `bc_ensemble` method and the `npz` data source.

Installed (`pip install -e examples/ccil_bench_ensemble`), a study file can say `methods = ["bc",
"bc_ensemble"]` and `[data] source = "npz"`: the harness finds both by their entry points (pyproject.toml).
"""
