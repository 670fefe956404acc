"""`python -m benchmark run STUDY`: run a study (or show its plan) and record it in MLflow."""

from __future__ import annotations

import argparse
from pathlib import Path

from benchmark.execution.executor import available_cores, executor_names
from tasks.errors import InputError

HELP = "run a study (a shipped name or a .toml path): train and evaluate its unfinished cells, log them to MLflow"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("study", help="a shipped study (see `benchmark list`) or the path of a study file")
    parser.add_argument("--workers", type=int, default=None,
                        help=f"worker processes (default: the cores, here {available_cores()})")
    parser.add_argument("--executor", default="local", choices=executor_names(),
                        help="where jobs run: local (a process pool, default), serial (in this process, for "
                             "debugging), ray (a Ray cluster, see --address)")
    parser.add_argument("--address", default=None,
                        help="--executor ray: 'auto' (the cluster this node is in) or HOST:PORT of its head "
                             "(default: start Ray on this machine with --workers CPUs)")
    parser.add_argument("--tracking-uri", default=None,
                        help="MLflow tracking URI (default: $MLFLOW_TRACKING_URI, else sqlite under --results-dir)")
    parser.add_argument("--results-dir", type=Path, default=Path("results"),
                        help="datasets, caches and the embedded MLflow store (default: results)")
    parser.add_argument("--data", default=None, metavar="PATH",
                        help="the data file of a study whose [data] names a file source (overrides its path)")
    parser.add_argument("--allow-policy-module", action="append", default=[], metavar="MODULE",
                        help="let the study's policies name module:factory of MODULE or a module under it "
                             "(repeatable; recorded on the run); otherwise only installed policies")
    parser.add_argument("--experiment", action="append", default=[], metavar="NAME",
                        help="run only this experiment of the study (repeatable); the record is the whole "
                             "study's, so the other experiments can follow later")
    parser.add_argument("--dry-run", action="store_true",
                        help="list the cells, the shared work, what is finished and the time left; run nothing")
    parser.add_argument("--report", action="store_true", help="write the study's PDF report after the run")


def run(args: argparse.Namespace) -> int:
    from benchmark.study.design import load_study

    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers: got {args.workers}; allowed: an integer >= 1")
    study = load_study(args.study, data_path=args.data, allow_policy_modules=args.allow_policy_module)  # validates everything before any work or write
    if args.experiment:
        study = study.select(args.experiment)
    if args.address is not None and args.executor != "ray":
        raise InputError(f"--address {args.address}: only --executor ray connects to a cluster")
    workers = args.workers or (1 if args.executor == "serial" else available_cores())
    if args.dry_run:
        from benchmark.planning.plan import dry_run
        from benchmark.study.analysis import describe_power
        from benchmark.study.plan import describe_study_power

        plan = dry_run(study, workers=workers, tracking_uri=args.tracking_uri, results_dir=args.results_dir)
        print(plan.describe(workers))
        print(describe_study_power(study, plan.finished))
        print(describe_power(study, plan.finished))  # the declared claims' reach at the planned replicates
        return 0

    from benchmark import api

    summary = api.run_study(study, tracking_uri=args.tracking_uri, results_dir=args.results_dir,
                            executor=args.executor, workers=args.workers if args.address else workers,
                            address=args.address)
    if args.report:  # the reports part sits above the runner: imported only when asked
        print(f"report: {api.build_report(study.name, results_dir=args.results_dir, tracking_uri=args.tracking_uri)}")
        claims = api.claims_text(study.name, results_dir=args.results_dir, tracking_uri=args.tracking_uri)
        if claims:  # the report's first page, in the terminal
            print(f"\n{claims}")
    return 0 if summary.ok else 1
