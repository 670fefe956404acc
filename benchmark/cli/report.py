"""`python -m benchmark report STUDY [--out PATH] [--tracking-uri URI]`: the study's PDF report."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "write a study's PDF report (tables, the paper's figures, statistics) from its MLflow record"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("study", help="the study's name (its MLflow experiment)")
    parser.add_argument("--out", type=Path, default=None,
                        help="PDF path (default results/reports/<study>.pdf; figures go beside it)")
    parser.add_argument("--tracking-uri", default=None,
                        help="MLflow tracking URI (default: the embedded store under results/, or MLFLOW_TRACKING_URI)")


def run(args: argparse.Namespace) -> int:
    from reports import build_report  # matplotlib and MLflow load only for this command

    print(build_report(args.study, args.tracking_uri, args.out))
    return 0
