"""`python -m benchmark evaluate TASK --policy expert|PATH [--seed S] [--json]`: the 16 x 3 protocol."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from benchmark.cli._checks import check_output, check_seed
from benchmark.protocol import evaluate, record_rollout
from tasks.errors import InputError
from tasks.policy import Policy
from tasks.registry import get_task
from tasks.task import Task

HELP = "evaluate a policy (the task's scripted expert or a trained policy file) on 16 initial conditions x 3 trials"
VIDEO_TRIALS = ((0, 0), (5, 0), (10, 0), (15, 0))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("task", help="task name (GraspCube, GraspCoin, GearInsertion)")
    parser.add_argument("--policy", required=True, help="'expert' or the path of a trained policy file")
    parser.add_argument("--seed", type=int, default=0, help="evaluation seed (default 0)")
    parser.add_argument("--json", action="store_true", help="print one JSON object with every trial")
    parser.add_argument("--video", type=Path, default=None,
                        help=f"also write an mp4 of trials (ic, trial) {list(VIDEO_TRIALS)}")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --video file")


def load(task: Task, policy: str) -> Policy:
    if policy == "expert":
        return task.make_expert()
    path = Path(policy)
    if not path.is_file():
        raise InputError(f"--policy {policy}: no such file (allowed: 'expert' or a policy file path)")
    from baselines.policy_file import load_policy  # lazily: the baselines sit above the tasks

    loaded = load_policy(path)
    meta = getattr(loaded, "meta", None) or {}
    trained = (meta.get("task"), meta.get("task_version"))
    if trained[0] is not None and trained != (task.name, task.version):
        raise InputError(f"--policy {policy}: trained on {trained[0]} v{trained[1]}, "
                         f"not on {task.name} v{task.version}")
    layout = getattr(loaded, "obs_layout", None)
    if layout is not None and layout.to_json() != task.obs_layout.to_json():
        raise InputError(f"--policy {policy}: its observation layout does not match task {task.name}'s")
    return loaded


def run(args: argparse.Namespace) -> int:
    task = get_task(args.task)
    seed = check_seed(args.seed)
    if args.video is not None:
        check_output(args.video, "--video", args.overwrite)
    policy = load(task, args.policy)
    result = evaluate(policy, task.name, seed, policy_name=args.policy)
    if args.json:
        print(json.dumps(result.to_dict()))
    else:
        print(f"{task.name} v{task.version} policy={args.policy} seed={seed}: "
              f"{result.n_success}/{result.n_trials} = {result.success_rate:.1%}")
        print("per initial condition:", " ".join(str(r["n_success"]) for r in result.per_ic))
    if args.video is not None:
        record_rollout(policy, task.name, seed, VIDEO_TRIALS, args.video)
        if not args.json:
            print(f"wrote {args.video}")
    return 0
