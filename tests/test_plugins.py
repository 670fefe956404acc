"""Registries are entry-point groups: the harness's own entries come from its installed metadata like a
plugin's; a plugin that cannot be used stops with one line naming its entry point. The plugin packages
here are real installed distributions (a .dist-info on sys.path), made per test."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from tasks import plugins
from tasks.errors import InputError

ROOT = Path(__file__).resolve().parents[1]


def install(site: Path, package: str, entry_points: dict[str, dict[str, str]], modules: dict[str, str]) -> Path:
    """A distribution `package` in `site`, as pip leaves one: its modules and a .dist-info with entry points."""
    site.mkdir(parents=True, exist_ok=True)
    for name, code in modules.items():
        (site / f"{name}.py").write_text(textwrap.dedent(code))
    info = site / f"{package.replace('-', '_')}-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {package}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("".join(
        f"[{group}]\n" + "".join(f"{n} = {v}\n" for n, v in entries.items()) + "\n"
        for group, entries in entry_points.items()))
    return site


@pytest.fixture()
def site(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """A site directory on sys.path; the registries forget what they had read before and after."""
    from baselines.registry import METHODS
    from benchmark.stats.scores import SCORE_KINDS
    from tasks.sources import SOURCES

    path = tmp_path / "site"
    path.mkdir()
    monkeypatch.syspath_prepend(str(path))

    def forget():
        plugins._group.cache_clear()
        for registry in (METHODS, SOURCES, SCORE_KINDS):
            registry._loaded.clear()

    forget()
    yield path
    monkeypatch.undo()
    forget()


BROKEN = {
    "broken_method": "import no_such_dependency_xyz\n",
    "wrong_kind": "METHOD = 'not a method'\n",
    "renamed": "from baselines.bc import METHOD\n",  # BC's declaration under another entry name
}


def test_every_shipped_entry_is_an_entry_point_of_the_harness():
    from baselines.registry import METHODS, shipped_method_names
    from benchmark.execution.executor import EXECUTORS
    from tasks.registry import FAMILIES
    from tasks.sources import SOURCES

    assert shipped_method_names()[:3] == ["bc", "noise_bc", "ccil"]  # by their order: BC, the reference, first
    for registry, names in ((METHODS, {"bc", "noise_bc", "ccil"}), (FAMILIES, {"chopsticks", "gym", "robosuite", "robot"}),
                            (SOURCES, {"ccil_pickle", "minari", "robomimic"}),
                            (EXECUTORS, {"local", "serial", "ray"})):
        assert names <= set(registry.shipped()), registry
        for name in names:
            assert registry.entry_points()[name].dist.name == plugins.DISTRIBUTION
            assert registry[name] is registry[name]  # loaded once per process


def test_a_plugin_is_found_by_its_metadata_in_a_fresh_process(site: Path):
    install(site, "my-plugin", {"ccil_bench.methods": {"bc_again": "bc_again:METHOD"}},
            {"bc_again": "import dataclasses\nfrom baselines.bc import METHOD as BC\n"
                         "METHOD = dataclasses.replace(BC, name='bc_again')\n"})
    code = "from baselines.registry import get_method; print(get_method('bc_again').name)"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), str(ROOT)])}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "bc_again"  # no registration code ran: the metadata alone


@pytest.mark.parametrize(("name", "value", "message"), [
    ("broken", "broken_method:METHOD", "failed to load: ModuleNotFoundError: No module named 'no_such_dependency_xyz'"),
    ("wrong", "wrong_kind:METHOD", "gives a str, not a baselines.method.Method"),
    ("renamed", "renamed:METHOD", "gives a Method named 'bc'; the entry point's name must be the same"),
])
def test_a_plugin_that_cannot_be_used_is_one_line_naming_its_entry_point(site: Path, name, value, message):
    from baselines.registry import get_method, method_names

    install(site, "bad-plugin", {"ccil_bench.methods": {name: value}}, BROKEN)
    with pytest.raises(plugins.PluginError) as caught:
        get_method(name)
    text = str(caught.value)
    assert "\n" not in text
    assert text.startswith(f"entry point {name} = {value} (group ccil_bench.methods, package bad-plugin)")
    assert message in text
    assert isinstance(caught.value, InputError)
    with pytest.raises(plugins.PluginError):
        method_names()  # the listing orders by declaration: it loads every entry


def test_the_command_line_says_which_entry_point_failed(site: Path):
    install(site, "bad-plugin", {"ccil_bench.methods": {"broken": "broken_method:METHOD"}}, BROKEN)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), str(ROOT)])}
    done = subprocess.run([sys.executable, "-m", "benchmark", "list"], capture_output=True, text=True, env=env,
                          cwd=ROOT, timeout=300)
    assert done.returncode == 2, done.stdout + done.stderr
    assert done.stderr.strip().splitlines() == [
        "error: entry point broken = broken_method:METHOD (group ccil_bench.methods, package bad-plugin) failed "
        "to load: ModuleNotFoundError: No module named 'no_such_dependency_xyz'"]


def test_two_packages_declaring_one_name_is_an_error(site: Path):
    from baselines.registry import get_method

    install(site, "plugin-a", {"ccil_bench.methods": {"twin": "twin_a:METHOD"}}, {})
    install(site, "plugin-b", {"ccil_bench.methods": {"twin": "twin_b:METHOD"}}, {})
    with pytest.raises(plugins.PluginError, match="entry point twin of group ccil_bench.methods is declared "
                                                  "twice: twin_.:METHOD \\(package plugin-.\\) and twin_.:METHOD"):
        get_method("bc")


def test_a_data_source_plugin_is_checked_the_same_way(site: Path):
    from tasks.sources import file_source

    install(site, "bad-plugin", {"ccil_bench.data_sources": {"csv": "wrong_kind:METHOD"}}, BROKEN)
    with pytest.raises(plugins.PluginError, match="entry point csv = wrong_kind:METHOD .*gives a str, not a "
                                                  "tasks.sources.FileSource"):
        file_source("csv")


def test_a_checkout_without_installed_metadata_says_how_to_install():
    # what a stale install (metadata from before a group existed) or a bare PYTHONPATH checkout looks like
    with pytest.raises(plugins.PluginError, match="group ccil_bench.no_such_group has no entry of package "
                                                  "ccil-bench: .*run `pip install -e .`"):
        plugins.Registry("no_such_group", "thing").entry_points()


STEPS_KIND = """
    import dataclasses

    import numpy as np

    from benchmark.stats import statistics as st
    from benchmark.stats.scores import Return


    @dataclasses.dataclass(frozen=True)
    class StepsComparison(st.AgentReturnComparison):
        pass


    class Steps(Return):
        # scored by how few steps an episode takes: the statistics of a return, on minus the steps
        name = "steps"
        label = "steps to success"
        agent_type = StepsComparison

        def compare_agents(self, a, b):
            return StepsComparison(**dataclasses.asdict(st.compare_means(-np.ravel(a), -np.ravel(b))))


    STEPS = Steps()
"""


def test_a_third_score_kind_is_one_object_of_a_plugin(site: Path):
    """A plugin task family scored some third way declares one ScoreKind; the harness finds it by name and the
    reports' comparisons read it, with no edit of the harness."""
    from benchmark.stats import statistics as st
    from benchmark.stats.scores import SCORE_KINDS, get_score_kind
    from reports.estimates import Versus

    install(site, "my-kind", {"ccil_bench.score_kinds": {"steps": "steps_kind:STEPS",
                                                         "wrong": "steps_kind:Steps"}}, {"steps_kind": STEPS_KIND})
    steps = get_score_kind("steps")
    assert type(steps).__module__ == "steps_kind" and list(SCORE_KINDS)[:2] == ["return", "success"]
    assert "steps" in SCORE_KINDS and SCORE_KINDS.shipped() == ["return", "success"]
    fast, slow = np.full((10, 1), 40.0) + np.arange(10)[:, None], np.full((10, 1), 90.0) + np.arange(10)[:, None]
    versus = Versus(steps.compare_agents(fast, slow), None)
    assert versus.kind is steps and versus.test == st.WELCH_TEST and versus.label() == "W +****"
    assert Versus(st.compare_means(fast.ravel(), slow.ravel()), None).kind is get_score_kind("return")
    with pytest.raises(plugins.PluginError, match="entry point wrong = steps_kind:Steps.*not a benchmark.stats.scores"):
        get_score_kind("wrong")
