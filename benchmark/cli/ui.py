"""`python -m benchmark ui`: the MLflow UI on the study record, on this machine only by default."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

from tasks.errors import InputError

HELP = "start the MLflow UI on the embedded store (127.0.0.1 unless --host says otherwise)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--host", default="127.0.0.1",
                        help="interface to listen on (default 127.0.0.1: this machine only)")
    parser.add_argument("--port", type=int, default=5000, help="port (default 5000)")
    parser.add_argument("--tracking-uri", default=None,
                        help="the store to show (default: $MLFLOW_TRACKING_URI, else sqlite under --results-dir)")
    parser.add_argument("--results-dir", type=Path, default=Path("results"), help="default: results")


def command(args: argparse.Namespace) -> list[str]:
    """The `mlflow ui` command line for these arguments."""
    from benchmark.tracking import resolve_tracking_uri, sqlite_path, store_exists

    uri = resolve_tracking_uri(args.tracking_uri, args.results_dir)
    if not store_exists(uri):
        raise InputError(f"--tracking-uri: no store at {uri}; run a study first (python -m benchmark run quick)")
    cmd = [sys.executable, "-m", "mlflow", "ui", "--backend-store-uri", uri, "--host", args.host,
           "--port", str(args.port)]
    db = sqlite_path(uri)
    if db is not None:  # runs' artifacts live beside the database (see benchmark.tracking)
        cmd += ["--default-artifact-root", (db.parent / "mlartifacts").as_uri()]
    return cmd


def run(args: argparse.Namespace) -> int:
    if not 0 < args.port < 65536:
        raise InputError(f"--port: got {args.port}; allowed: 1..65535")
    cmd = command(args)
    print(f"MLflow UI on http://{args.host}:{args.port} (store {cmd[cmd.index('--backend-store-uri') + 1]}); "
          f"Ctrl-C stops it. It takes 10-20 s to answer.", flush=True)
    try:
        return subprocess.call(cmd, env=os.environ.copy())
    except KeyboardInterrupt:
        return 0
