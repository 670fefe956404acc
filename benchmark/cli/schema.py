"""`python -m benchmark schema [--out FILE]`: the JSON Schema of a study file, for editors (docs/studies.md)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

HELP = ("print the JSON Schema of a study file (every field with its help; each installed method's "
        "hyperparameters with their types and defaults), for an editor's completion and checking")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, help="write it to this file instead of printing it")


def run(args: argparse.Namespace) -> int:
    from benchmark.study.schema import json_schema

    text = json.dumps(json_schema(), indent=2) + "\n"
    if args.out is None:
        print(text, end="")
    else:
        args.out.write_text(text)
        print(f"wrote the study file's JSON Schema to {args.out}")
    return 0
