"""What `train` and `diagnose` share: `--set KEY=VALUE` parsing and the demos (the task's cached expert
dataset, or a fixed file given by --data-source and --data)."""

from __future__ import annotations

import argparse
from pathlib import Path

from tasks.datasets import ensure_dataset, load_demos
from tasks.demos import Demos
from tasks.errors import InputError
from tasks.registry import get_task, known_tasks
from tasks.sources import DataRef, resolve, source_names


def add_data_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("task", help=f"task name: {known_tasks()}")
    parser.add_argument("--num-demos", type=int, required=True, help="train on the first N demos (nested subsets)")
    parser.add_argument("--seed", type=int, default=0, help="training seed (default 0)")
    parser.add_argument("--data-seed", type=int, default=0, help="dataset seed (default 0)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a hyperparameter of the method's config (repeatable), e.g. --set quantile=0.8")
    parser.add_argument("--data-source", default="expert", choices=source_names(),
                        help="where the demos come from: the project's expert (default) or a file source")
    parser.add_argument("--data", default="", metavar="PATH",
                        help="the data file of --data-source (a Minari dataset directory or id)")
    parser.add_argument("--results-dir", type=Path, default=Path("results"),
                        help="where cached datasets live (default results/)")


def parse_sets(items: list[str]) -> dict[str, str]:
    values: dict[str, str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise InputError(f"--set {item!r}: expected KEY=VALUE, e.g. --set quantile=0.8")
        values[key.strip()] = value.strip()
    return values


def check_data(task: str, num_demos: int, source: str, path: str) -> DataRef:
    """The checked data (a file: exists, parses, matches the task's env) with room for `num_demos`."""
    ref = resolve(source, path, get_task(task))
    available = ref.num_demos if not ref.is_expert else get_task(task).default_num_demos
    if not 1 <= num_demos <= available:
        raise InputError(f"--num-demos {num_demos}: must be in 1..{available} (the size of {task}'s dataset"
                         f"{'' if ref.is_expert else f' {path}'})")
    return ref


def task_demos(task: str, num_demos: int, data_seed: int, results_dir: Path, data: DataRef | None = None) -> Demos:
    """The first `num_demos` demos of a fixed file, or of the task's cached dataset (collected on first use)."""
    from tasks.sources import load

    if data is not None and not data.is_expert:
        return load(data, get_task(task), num_demos)
    return load_demos(ensure_dataset(task, data_seed, results_dir, num_demos=num_demos), num_demos)
