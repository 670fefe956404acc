"""What `train` and `diagnose` share: `--set KEY=VALUE` parsing and the task's cached demos."""

from __future__ import annotations

import argparse
from pathlib import Path

from tasks.datasets import Demos, ensure_dataset, load_demos
from tasks.errors import InputError
from tasks.registry import get_task


def add_data_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("task", help="task name (GraspCube, GraspCoin, GearInsertion)")
    parser.add_argument("--num-demos", type=int, required=True, help="train on the first N demos (nested subsets)")
    parser.add_argument("--seed", type=int, default=0, help="training seed (default 0)")
    parser.add_argument("--data-seed", type=int, default=0, help="dataset seed (default 0)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a hyperparameter of the method's config (repeatable), e.g. --set quantile=0.8")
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


def check_num_demos(task: str, num_demos: int) -> None:
    available = get_task(task).default_num_demos
    if not 1 <= num_demos <= available:
        raise InputError(f"--num-demos {num_demos}: must be in 1..{available} (the size of {task}'s dataset)")


def task_demos(task: str, num_demos: int, data_seed: int, results_dir: Path) -> Demos:
    """The first `num_demos` demos of the task's cached dataset (collected on first use)."""
    return load_demos(ensure_dataset(task, data_seed, results_dir, num_demos=num_demos), num_demos)
