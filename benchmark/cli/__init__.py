"""`python -m benchmark COMMAND ...`: the command line, on top of every part.

Each command is one module in this package with `HELP: str`, `add_arguments(parser)` and
`run(args) -> int`; registering a command is one line in COMMANDS.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from tasks.errors import InputError

# command name -> module in benchmark.cli (one registry line per command)
COMMANDS: dict[str, str] = {
    "demos": "demos",
    "evaluate": "evaluate",
    "report": "report",
    "run": "run",
    "list": "list",
    "ui": "ui",
    "train": "train",
    "diagnose": "diagnose",
    "plan": "plan",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m benchmark", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module_name in COMMANDS.items():
        module = importlib.import_module(f"benchmark.cli.{module_name}")
        command = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(command)
        command.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except InputError as exc:
        # Bad input: one line, exit code 2, before any work started (see tasks.errors).
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
