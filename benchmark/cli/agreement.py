"""`python -m benchmark agreement TASK --data-source S --data PATH`: does a data file agree with an env?

The one-step replay error of the file's transitions in the task's env (restore the state each observation
allows, apply the recorded action, compare with the recorded next observation; the task's `replay`, e.g.
`tasks.gym.replay`). Run it for each env version a file might come from (Hopper-v4, Hopper-v5): the one
with the smaller error is the one the data was recorded in; equal errors mean the versions simulate the
data alike. `--out FILE` records the figures as JSON.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from tasks.errors import InputError

HELP = "replay a data file's transitions in a task's env: the one-step error says which env version the data matches"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("tasks", nargs="+", help="one or more task names (gym env ids), e.g. Hopper-v4 Hopper-v5")
    parser.add_argument("--data-source", required=True, help="the file's data source, e.g. ccil_pickle")
    parser.add_argument("--data", required=True, metavar="PATH", help="the data file")
    parser.add_argument("--num-demos", type=int, default=0, help="replay the first N trajectories (default all)")
    parser.add_argument("--json", action="store_true", help="print one JSON object per task")
    parser.add_argument("--out", type=Path, default=None, help="also write the figures of every task as JSON")


def agreement(task_name: str, source: str, path: str, num_demos: int = 0) -> dict:
    """The replay figures of the file in one task's env (InputError if the task cannot replay)."""
    from tasks.registry import get_task
    from tasks.sources import load, resolve

    task = get_task(task_name)
    if not hasattr(task, "replay"):
        raise InputError(f"task {task_name!r}: its family has no replay check (the gym family has)")
    ref = resolve(source, path, task)
    if ref.is_expert:
        raise InputError("--data-source expert: the agreement check replays a data file; give a file source")
    if not 0 <= num_demos <= ref.num_demos:
        raise InputError(f"--num-demos {num_demos}: must be in 0..{ref.num_demos} (0: all of {path})")
    demos = load(ref, task, num_demos or ref.num_demos)
    if demos.next_obs is None:
        raise InputError(f"{path}: no next observations to compare with")
    report = task.replay(demos.obs, demos.actions, demos.next_obs)
    return {"task": task.name, "data_source": source, "data_path": path, "dataset_sha256": demos.sha256,
            "num_demos": demos.num_demos, **report.summary()}


def describe(figures: dict) -> str:
    if "error_mean" not in figures:
        return f"{figures['task']}: no transition could be restored exactly ({figures['clipped']} clipped)"
    return (f"{figures['task']}: {figures['transitions']} transitions, {figures['restored_exactly']} restored exactly "
            f"({figures['clipped']} with a clipped velocity left out): one-step error |o'_env - o'_data| mean "
            f"{figures['error_mean']:.3g}, median {figures['error_p50']:.3g}, p95 {figures['error_p95']:.3g}, "
            f"max {figures['error_p100']:.3g}; median step |o' - o| {figures['step_median']:.3g} "
            f"(median relative error {figures['relative_error_median']:.2%})")


def run(args: argparse.Namespace) -> int:
    results = [agreement(name, args.data_source, args.data, args.num_demos) for name in args.tasks]
    for figures in results:
        print(json.dumps(figures) if args.json else describe(figures))
    if not args.json and len(results) > 1:
        best = min(results, key=lambda f: f.get("error_mean", float("inf")))
        ties = [f["task"] for f in results if f.get("error_mean") == best.get("error_mean")]
        print(f"closest: {best['task']}" if len(ties) == 1 else
              f"no difference: {', '.join(ties)} replay the data identically (the same dynamics)")
    if args.out is not None:
        args.out.write_text(json.dumps(results, indent=2) + "\n")
    return 0
