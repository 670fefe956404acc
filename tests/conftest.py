"""Pin the numeric settings before any test touches torch (as every entry point does), and group the tests
for `pytest -n 2 --dist loadgroup` (tox -e test)."""

import pytest

import baselines  # noqa: F401  (importing it pins baselines.numerics)

# Tests that share one expensive session fixture run on one worker, so it is built once, not once per worker.
SHARED_FIXTURE_GROUPS = {
    "smoke_run": "smoke_run",  # the shipped smoke study, run end to end (tests/runner/conftest.py)
    "synthetic_store": "synthetic_store",  # a synthetic study in a store (tests/reports/conftest.py)
}


# xdist hands out the groups in collection order (tox.ini: --no-loadscope-reorder): these, which run studies
# and start processes, first, so that the many short tests fill the end of the run on both workers.
LONG_FIRST = ("tests/runner/", "tests/numerics/", "tests/golden/", "tests/reports/")


def _long_first(item: pytest.Item) -> int:
    return next((i for i, prefix in enumerate(LONG_FIRST) if item.nodeid.startswith(prefix)), len(LONG_FIRST))


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Every test gets an xdist group: its own `xdist_group` mark (the tests that start a Ray instance are
    group "ray": one kills "a busy Ray worker" and must find only its own), else the group of a shared
    session fixture it uses, else its module (so a module's module-scoped fixtures are built once, as with
    --dist loadfile). Without -n the marks change nothing."""
    for item in items:
        if item.get_closest_marker("xdist_group"):
            continue
        shared = [group for fixture, group in SHARED_FIXTURE_GROUPS.items() if fixture in item.fixturenames]
        item.add_marker(pytest.mark.xdist_group(shared[0] if shared else item.nodeid.split("::")[0]))
    items.sort(key=_long_first)  # stable: a module's tests keep their order
