"""`python -m benchmark list`: the tasks, methods and shipped studies."""

from __future__ import annotations

import argparse

HELP = "list the tasks, the methods with every hyperparameter, and the shipped studies"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    pass


def run(args: argparse.Namespace) -> int:
    from baselines.registry import METHODS, get_method
    from benchmark.study import load_study, shipped_studies
    from tasks.errors import InputError
    from tasks.registry import get_task, task_names

    print("tasks:")
    for name in task_names():
        task = get_task(name)
        print(f"  {name:16s} v{task.version}  {task.family}, scored by {task.score_kind}, "
              f"{task.default_num_demos} demos, {task.max_steps} steps at {task.control_hz} Hz")
    print("methods:")
    for name in METHODS:
        method = get_method(name)
        doc = (method.config_cls.__doc__ or "").strip().splitlines()[0]
        stages = f" (shared stages: {', '.join(s.name for s in method.stages)})" if method.stages else ""
        print(f"  {name:16s} v{method.version}  {doc}{stages}")
        for field, text in method.config_cls.help().items():
            print(f"      {field:24s} {text}")
    print("studies (benchmark/studies/):")
    for name in shipped_studies():
        try:
            study = load_study(name)
        except InputError as exc:  # e.g. a study on a data file this machine does not have: say so, go on
            print(f"  {name:16s}   -- cells  not expandable here: {exc}")
            continue
        print(f"  {name:16s} {len(study.cells):4d} cells  {study.description.strip().splitlines()[0]}")
    return 0
