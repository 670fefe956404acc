"""`python -m benchmark demos TASK --num N --seed S [--out PATH]`: collect expert demonstrations."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from tqdm import tqdm

from benchmark.cli._checks import check_output, check_seed
from tasks.datasets import dataset_path, make_dataset
from tasks.errors import InputError
from tasks.registry import get_task, known_tasks

HELP = ("collect N successful scripted-expert demos of TASK from random placements into an HDF5 file "
        "(robomimic layout); failures are dropped and counted")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("task", help=f"task name: {known_tasks()}")
    parser.add_argument("--num", type=int, default=None, help="demos to keep (default: the task's paper size)")
    parser.add_argument("--seed", type=int, default=0, help="data seed (default 0)")
    parser.add_argument("--out", type=Path, default=None,
                        help="output file (default: the cache results/datasets/<Task>-v<version>-seed<S>.hdf5)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    parser.add_argument("--results-dir", type=Path, default=Path("results"), help="results root (default results)")


def run(args: argparse.Namespace) -> int:
    task = get_task(args.task)
    num = task.default_num_demos if args.num is None else args.num
    if num < 1:
        raise InputError(f"--num {num}: the number of demos must be at least 1")
    seed = check_seed(args.seed)
    default_out = args.out is None
    out = dataset_path(task.name, seed, args.results_dir) if default_out else args.out
    out = check_output(out, "--out", args.overwrite, create_parent=default_out)

    start = time.perf_counter()
    with tqdm(total=num, desc=f"{task.name} demos", unit="demo", file=sys.stderr) as bar:
        kept, attempts = make_dataset(task.name, num, seed, out, progress=lambda n: bar.update(n - bar.n))
    seconds = time.perf_counter() - start
    print(f"wrote {out}: kept {kept} of {attempts} attempts ({attempts - kept} failed) in {seconds:.1f} s")
    return 0
