"""`python -m benchmark export STUDY --out DIR`: a study's finished cells as plain files."""

from __future__ import annotations

import argparse
from pathlib import Path

from benchmark.record.transfer import CELLS, DIAGNOSTICS

HELP = ("write a study's finished cells (params, metrics, tags, trial rows, diagnostics) as plain files to "
        "commit or send; `import` reads them into any MLflow store")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("study", help="the study's name (its MLflow experiment)")
    parser.add_argument("--out", type=Path, required=True,
                        help="the export directory (new, empty, or an earlier export, which is replaced)")
    parser.add_argument("--diagnostics", default="all", choices=DIAGNOSTICS,
                        help="whose label diagnostics (the large artifact) to write: all cells', those at each "
                             "task's smallest data size and lowest seed (what the report's label figures show), "
                             "or none")
    parser.add_argument("--cells", default="all", choices=CELLS,
                        help="every finished cell of the study's record, or only the cells of its study file as "
                             "last run (leaves out an older design's cells, e.g. those imported to reuse the ones "
                             "both share)")
    parser.add_argument("--tracking-uri", default=None,
                        help="MLflow tracking URI (default: $MLFLOW_TRACKING_URI, else sqlite under --results-dir)")
    parser.add_argument("--results-dir", type=Path, default=Path("results"),
                        help="where the embedded MLflow store is (default: results)")


def run(args: argparse.Namespace) -> int:
    from benchmark.record.tracking import resolve_tracking_uri
    from benchmark.record.transfer import MANIFEST, export_study, read_export

    out = export_study(args.study, resolve_tracking_uri(args.tracking_uri, args.results_dir), args.out,
                       args.diagnostics, args.cells)
    manifest = read_export(out)[0]
    print(f"exported {len(manifest['cells'])} finished cell(s) of {args.study} to {out} ({MANIFEST} lists them "
          f"and their digests); export sha256 {manifest['sha256']} (an import prints it: give it to whoever "
          "receives the export)")
    return 0
