"""`python -m benchmark plan [STUDY]`: what a design can detect, and the seeds a wanted gain needs."""

from __future__ import annotations

import argparse
from pathlib import Path

from tasks.errors import InputError

HELP = ("the power of the method-level test: the smallest gain over BC each comparison of a study (or a design) "
        "detects with power 0.8, and the seeds and trials a wanted gain needs; for a study's declared claims, the "
        "pooled gain their replicates detect and the replicates a wanted pooled gain needs; with a record, its "
        "time per phase")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from benchmark.stats import power as pw

    parser.add_argument("study", nargs="?", default=None,
                        help="a shipped study or a study file: its comparisons, at the seed SD its record shows")
    parser.add_argument("--effect", type=float, default=0.15,
                        help="the wanted gain over BC, as a rate difference (default 0.15 = +15 points)")
    parser.add_argument("--trials", type=int, default=48, help="trials per agent (default 48: 16 ICs x 3)")
    parser.add_argument("--base-rate", type=float, default=pw.DEFAULT_BASE_RATE,
                        help=f"without a study: BC's success rate (default {pw.DEFAULT_BASE_RATE})")
    parser.add_argument("--seed-sd", type=float, default=pw.DEFAULT_SEED_SD,
                        help=f"without a study: the SD of the success rate across training seeds "
                             f"(default {pw.DEFAULT_SEED_SD})")
    parser.add_argument("--allow-policy-module", action="append", default=[], metavar="MODULE",
                        help="let the study's policies name module:factory of MODULE or a module under it "
                             "(repeatable); otherwise only installed policies")
    parser.add_argument("--return-effect", type=float, default=None,
                        help="for claims on tasks scored by return: the wanted gain, in return (default: 1 SD of the "
                             "claim's per-replicate pooled difference)")
    parser.add_argument("--return-sd", type=float, default=None,
                        help="for claims on tasks scored by return without a record: the SD of the per-replicate "
                             "pooled difference to plan with (e.g. an earlier record's)")
    parser.add_argument("--pooled-sd", type=float, default=None,
                        help="for claims on tasks scored by success without a record: the SD of the per-replicate "
                             "pooled difference to plan with, as a rate (e.g. an earlier record's: `plan` of it "
                             "prints it in points); default: an assumed spread")
    parser.add_argument("--tracking-uri", default=None,
                        help="MLflow tracking URI of the study's record (default: $MLFLOW_TRACKING_URI, else sqlite "
                             "under --results-dir)")
    parser.add_argument("--results-dir", type=Path, default=Path("results"),
                        help="where the embedded MLflow store is (default: results)")


def run(args: argparse.Namespace) -> int:
    from benchmark.stats import power as pw

    if args.trials < 1:
        raise InputError(f"--trials: got {args.trials}; allowed: an integer >= 1")
    if not 0.0 <= args.base_rate < 1.0:
        raise InputError(f"--base-rate: got {args.base_rate}; allowed: 0 <= rate < 1")
    if not 0.0 <= args.seed_sd <= 0.5:
        raise InputError(f"--seed-sd: got {args.seed_sd}; allowed: 0..0.5")
    if not 0.0 < args.effect <= 1.0 - (0.0 if args.study else args.base_rate):
        raise InputError(f"--effect: got {args.effect}; allowed: a gain in (0, {1.0 - args.base_rate:g}] "
                         "(at most up to a 100% success rate)")
    for name in ("return_effect", "return_sd"):
        value = getattr(args, name)
        if value is not None and not 0 < value < float("inf"):
            raise InputError(f"--{name.replace('_', '-')}: got {value}; allowed: a finite number > 0")
    if args.pooled_sd is not None and not 0 < args.pooled_sd <= 1:
        raise InputError(f"--pooled-sd: got {args.pooled_sd}; allowed: a rate in (0, 1] (0.05 = 5 points)")
    if args.study is None:
        print(pw.describe_design(args.trials, args.base_rate, args.seed_sd, args.effect))
        return 0

    from benchmark.record.tracking import StudyRecord, resolve_tracking_uri, store_exists
    from benchmark.study.design import load_study
    from benchmark.study.plan import describe_study_power

    study = load_study(args.study, allow_policy_modules=args.allow_policy_module)
    uri = resolve_tracking_uri(args.tracking_uri, args.results_dir)
    record = StudyRecord(uri, study.name, create=False) if store_exists(uri) else None
    finished = record.finished_cells() if record is not None else {}
    print(describe_study_power(study, finished, args.trials, args.effect))
    from benchmark.study.analysis import describe_power

    print(describe_power(study, finished, args.trials, args.effect, args.return_effect, args.return_sd,
                         args.pooled_sd))
    if finished:
        from benchmark.record.timing import describe_times

        print(describe_times(finished, record.invocations()))
    return 0
