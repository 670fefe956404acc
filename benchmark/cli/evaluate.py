"""`python -m benchmark evaluate TASK --policy expert|PATH|module:factory [--seed S] [--json]`: the task's
evaluation plan. A factory (`benchmark.study.policy_factory`) is a policy from elsewhere: `factory(task)`, or with
`--policy-file PATH` `factory(task, PATH)`, returns an object with the Policy interface.

Besides what it prints, it writes an eval file in LeRobot's `eval_info.json` layout (`per_episode`,
`aggregated` with `pc_success`, `video_paths`; for a task scored by return also LeRobot's `sum_reward` per
episode and `avg_sum_reward`, with the bootstrap interval of the mean return beside them, so that
evaluations spread over several files can be read back and pooled) with what makes it a record: the Wilson
interval, the
policy file's SHA-256 (a factory's module, function, module file and given file with their SHA-256s), the
task's version and the code's git commit. By default beside a policy file (`<stem>.seed<S>.eval_info.json`,
replaced by a re-evaluation; a factory's: beside its --policy-file); `--eval-file PATH` puts it anywhere
(also for the expert and a factory without a file, which write none by default).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import time
from pathlib import Path

from benchmark import names
from benchmark.cli._checks import check_output, check_seed
from benchmark.study.inputs import is_factory_policy, named_policy
from benchmark.study.protocol import (
    Evaluation,
    check_episodes,
    eval_plan,
    evaluate,
    record_rollout,
    video_trials,
)
from tasks.eval_noise import EVAL_NOISES, check_eval_noise
from tasks.family import TaskSpec
from tasks.registry import get_task, known_tasks

HELP = ("evaluate a policy (the task's scripted expert, a trained policy file, or module:factory for one from "
        "elsewhere) on the task's evaluation plan (chopstick tasks: 16 initial conditions x 3 trials)")
VIDEO_TRIALS = 4


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("task", help=f"task name: {known_tasks()}")
    parser.add_argument("--policy", required=True,
                        help="'expert', the path of a trained policy file, or module:factory (a function that "
                             "returns a policy for the task: factory(task), or factory(task, path) with --policy-file), or an "
                             "installed policy's name (entry points ccil_bench.policies)")
    parser.add_argument("--policy-file", type=Path, default=None,
                        help="a file the --policy factory loads (a checkpoint): factory(task, path); recorded "
                             "with its SHA-256")
    parser.add_argument("--seed", type=int, default=0, help="evaluation seed (default 0)")
    parser.add_argument("--episodes", type=int, default=None,
                        help="episodes in the plan, for a task whose plan is a list of episodes (gym tasks: "
                             "default 10; episode e's reset seed is the same for any N)")
    parser.add_argument("--json", action="store_true", help="print one JSON object with every trial")
    parser.add_argument("--eval-noise", default="none", choices=EVAL_NOISES,
                        help="evaluation noise (default none; mix: the CCIL reference's, see tasks/eval_noise.py)")
    parser.add_argument("--eval-noise-size", type=float, default=0.0, help="its size n (mix: e.g. 0.01)")
    parser.add_argument("--video", type=Path, default=None,
                        help=f"also write an mp4 of {VIDEO_TRIALS} trials (trial 0 of conditions spread over the plan)")
    parser.add_argument("--eval-file", type=Path, default=None,
                        help="where to write the eval file (eval_info.json layout; default: beside a policy "
                             "file as <stem>.seed<S>.eval_info.json, none for the expert)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --video or --eval-file")


def run(args: argparse.Namespace) -> int:
    task = get_task(args.task)
    seed = check_seed(args.seed)
    noise = (args.eval_noise, args.eval_noise_size)
    check_eval_noise(*noise)
    episodes = check_episodes(task, args.episodes)
    if args.video is not None:
        check_output(args.video, "--video", args.overwrite)
    # module:factory on the command line is the user's own choice (a study file's needs --allow-policy-module);
    # an installed policy's name (entry points ccil_bench.policies) is a factory too, but not 'expert' or a file
    factory = is_factory_policy(args.policy)
    policy, external = named_policy(task, args.policy, args.policy_file)
    eval_file = args.eval_file
    beside = args.policy_file if factory else (None if args.policy == "expert" else Path(args.policy))
    if eval_file is not None:
        check_output(eval_file, "--eval-file", args.overwrite, create_parent=True)
    elif beside is not None:  # beside the policy file: a re-evaluation replaces it
        eval_file = beside.with_name(f"{beside.stem}.seed{seed}.eval_info.json")
        check_output(eval_file, "--eval-file", overwrite=True)
    start = time.perf_counter()
    result = evaluate(policy, task.name, seed, policy_name=args.policy, noise=noise, episodes=episodes)
    seconds = time.perf_counter() - start
    if args.json:
        print(json.dumps(result.to_dict()))
    else:
        print(f"{task.name} v{task.version} policy={args.policy} seed={seed}: "
              f"{result.n_success}/{result.n_trials} = {result.success_rate:.1%}")
        from benchmark.stats.scores import get_score_kind

        summary = get_score_kind(result.score_kind).summary(result.returns)
        if summary:
            print(summary)
        print("per initial condition:", " ".join(str(r["n_success"]) for r in result.per_ic))
    if args.video is not None:
        record_rollout(policy, task.name, seed, video_trials(task.name, seed, VIDEO_TRIALS, episodes), args.video,
                       noise=noise, episodes=episodes)
        if not args.json:
            print(f"wrote {args.video}")
    if eval_file is not None:
        info = eval_info(result, task, args.policy, getattr(policy, "meta", None) or {}, seconds, args.video,
                         external)
        eval_file.write_text(json.dumps(info, indent=2) + "\n")
        if not args.json:
            print(f"wrote {eval_file}")
    return 0


def eval_info(result: Evaluation, task: TaskSpec, policy: str, meta: dict, seconds: float,
              video: Path | None, external: dict | None = None) -> dict:
    """The eval file: LeRobot's eval_info.json keys, and what this benchmark's record needs beside them.
    `external`: a factory's identity (benchmark.study.policy_factory.identity), recorded as the policy."""
    from benchmark.record.tracking import environment_tags
    from benchmark.stats.scores import get_score_kind
    from benchmark.stats.statistics import wilson_interval

    low, high = wilson_interval(result.n_success, result.n_trials)
    plan = eval_plan(task, result.seed, result.episodes)
    episodes = [{"episode_ix": i, "ic": t.ic, "trial": t.trial, "success": bool(t.success), "steps": t.steps,
                 "seed": trial.reset_seed} for i, (t, trial) in enumerate(zip(result.trials, plan, strict=True))]
    aggregated = {"pc_success": 100.0 * result.success_rate, "n_success": result.n_success,
                  "n_episodes": result.n_trials, "success_ci_low": low, "success_ci_high": high, "ci": "Wilson 95%"}
    kind = get_score_kind(result.score_kind)  # its fields beside the success ones (LeRobot's names for a return)
    for row, t in zip(episodes, result.trials, strict=True):
        row |= kind.episode_fields(t.ret)
    aggregated |= kind.aggregated_fields(result.returns)
    made = {"method": meta.get("method"), "method_version": meta.get("method_version")}
    if external is not None:
        described = {"kind": "factory", **external, **made}
    else:
        path = None if policy == "expert" else Path(policy).resolve()
        described = {"name": policy, "path": None if path is None else str(path),
                     "sha256": None if path is None else hashlib.sha256(path.read_bytes()).hexdigest(), **made}
    env = environment_tags()
    return {
        "per_episode": episodes,
        "aggregated": {**aggregated, "eval_s": seconds, "eval_ep_s": seconds / result.n_trials},
        "per_ic": result.per_ic,
        "video_paths": [] if video is None else [str(Path(video).resolve())],
        "task": task.name, "task_version": task.version, "eval_seed": result.seed,
        "eval_noise": result.noise[0], "eval_noise_size": result.noise[1],
        "policy": described,
        "git_commit": env[names.T_GIT_COMMIT], "package_versions": json.loads(env[names.T_PACKAGE_VERSIONS]),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
