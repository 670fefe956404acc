"""`python -m benchmark report STUDY [--out PATH] [--tracking-uri URI | --results-dir DIR]`: the study's PDF report."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "write a study's PDF report (tables, the paper's figures, statistics) from its MLflow record"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("study", help="the study's name (its MLflow experiment)")
    parser.add_argument("--out", type=Path, default=None,
                        help="PDF path (default <results-dir>/reports/<study>.pdf; figures go beside it)")
    parser.add_argument("--tracking-uri", default=None,
                        help="MLflow tracking URI (default: $MLFLOW_TRACKING_URI, else sqlite under --results-dir)")
    parser.add_argument("--results-dir", type=Path, default=Path("results"),
                        help="where the embedded MLflow store is, and the default report folder (default: results)")


def run(args: argparse.Namespace) -> int:
    from benchmark.record.tracking import resolve_tracking_uri
    from reports import build_report  # matplotlib and MLflow load only for this command

    out = args.out or args.results_dir / "reports" / f"{args.study}.pdf"
    print(build_report(args.study, resolve_tracking_uri(args.tracking_uri, args.results_dir), out))
    return 0
