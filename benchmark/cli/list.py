"""`python -m benchmark list`: the tasks, methods, data sources, executors and shipped studies (plugins'
entries included, with the package each comes from)."""

from __future__ import annotations

import argparse

HELP = "list the tasks, the methods with every hyperparameter, the data sources, executors and shipped studies"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    pass


def run(args: argparse.Namespace) -> int:
    from baselines.registry import METHODS, get_method
    from benchmark.execution.executor import EXECUTORS
    from benchmark.study.design import load_study, shipped_studies
    from tasks.errors import InputError
    from tasks.registry import FAMILIES, families, get_task, task_names
    from tasks.sources import EXPERT, SOURCES

    print("tasks:")
    for name in task_names():
        task = get_task(name)
        print(f"  {name:16s} v{task.version}  {task.family}, scored by {task.score_kind}, "
              f"{task.default_num_demos} demos, {task.max_steps} steps at {task.control_hz} Hz")
    for fam in families():
        if fam.resolves:
            print(f"  and {fam.resolves} ({fam.name})")
    print("methods:")
    for name in METHODS:
        method = get_method(name)
        doc = method.config_cls.summary()
        stages = f" (shared stages: {', '.join(s.name for s in method.stages)})" if method.stages else ""
        print(f"  {name:16s} v{method.version}  {doc}{stages}{_origin(METHODS, name)}")
        for field, text in method.config_cls.help().items():
            print(f"      {field:24s} {text}")
    print("task families: " + ", ".join(f"{n}{_origin(FAMILIES, n)}" for n in FAMILIES))
    print(f"data sources: {EXPERT} (default), " + ", ".join(f"{n}{_origin(SOURCES, n)}" for n in SOURCES))
    print("executors: " + ", ".join(f"{n}{_origin(EXECUTORS, n)}" for n in EXECUTORS))
    print("studies (benchmark/studies/):")
    for name in shipped_studies():
        try:
            study = load_study(name)
        except InputError as exc:  # e.g. a study on a data file this machine does not have: say so, go on
            print(f"  {name:16s}   -- cells  not expandable here: {exc}")
            continue
        print(f"  {name:16s} {len(study.cells):4d} cells  {study.description.strip().splitlines()[0]}")
    return 0


def _origin(registry: object, name: str) -> str:
    """" (plugin: <package>)" for an entry a plugin package adds, "" for the harness's own."""
    from tasks.plugins import DISTRIBUTION

    package = registry.entry_points()[name].dist.name  # type: ignore[attr-defined]
    return "" if package == DISTRIBUTION else f" (plugin: {package})"
