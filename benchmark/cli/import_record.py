"""`python -m benchmark import DIR`: an exported study record into an MLflow store (idempotent)."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = ("import an exported study record (`export`) into an MLflow store; cells already finished there are "
        "skipped, so importing twice adds nothing")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("directory", type=Path, help="the export directory (holds manifest.json)")
    parser.add_argument("--tracking-uri", default=None,
                        help="MLflow tracking URI (default: $MLFLOW_TRACKING_URI, else sqlite under --results-dir)")
    parser.add_argument("--results-dir", type=Path, default=Path("results"),
                        help="where the embedded MLflow store is (default: results)")


def run(args: argparse.Namespace) -> int:
    from benchmark.record.tracking import resolve_tracking_uri
    from benchmark.record.transfer import import_record

    print(import_record(args.directory, resolve_tracking_uri(args.tracking_uri, args.results_dir)).text())
    return 0
