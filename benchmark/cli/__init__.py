"""`python -m benchmark COMMAND ...`: the command line, on top of every part.

Each command is one module in this package with `HELP: str`, `add_arguments(parser)` and
`run(args) -> int`; registering a command is one line in COMMANDS.
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
from collections.abc import Sequence

from tasks.errors import InputError

# command name -> module in benchmark.cli (one registry line per command)
COMMANDS: dict[str, str] = {
    "demos": "demos",
    "evaluate": "evaluate",
    "compare": "compare",
    "report": "report",
    "run": "run",
    "list": "list",
    "ui": "ui",
    "train": "train",
    "diagnose": "diagnose",
    "agreement": "agreement",
    "plan": "plan",
    "export": "export",
    "import": "import_record",
    "sign": "sign",
    "trials": "trials",
    "schema": "schema",
}


def version() -> str:
    """`ccil-bench 0.1.0 (commit 1a2b3c4d5e6f, python 3.11.7)`: the package version and the code's commit."""
    import platform
    import tomllib
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as installed

    from benchmark.record.tracking import PROJECT_ROOT, git_commit

    try:
        number = installed("ccil-bench")
    except PackageNotFoundError:  # run from a checkout
        number = tomllib.loads((PROJECT_ROOT / "pyproject.toml").read_text())["project"]["version"]
    commit = git_commit()
    return f"ccil-bench {number} (commit {commit[:12]}{'+dirty' if commit.endswith('+dirty') else ''}, " \
           f"python {platform.python_version()})"


class _Version(argparse.Action):
    """--version, computed only when asked (it runs git)."""

    def __init__(self, option_strings: Sequence[str], dest: str, **kwargs: object):
        super().__init__(option_strings, dest, nargs=0, help="print the version and the code's commit, then exit")

    def __call__(self, parser: argparse.ArgumentParser, *args: object) -> None:
        print(version())
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m benchmark", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action=_Version)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module_name in COMMANDS.items():
        module = importlib.import_module(f"benchmark.cli.{module_name}")
        command = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(command)
        command.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    try:
        parser = build_parser()  # lists what the registries hold: a broken plugin fails here
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    args = parser.parse_args(argv)
    from benchmark.record.tracking import quiet_store_logs

    quiet_store_logs()
    try:
        return int(args._run(args) or 0)
    except InputError as exc:
        # Bad input: one line, exit code 2, before any work started (see tasks.errors).
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        # Ctrl-C, or SIGTERM / SIGHUP as the runner handles them (benchmark.running.signals.Interrupted).
        signum = getattr(exc, "signum", signal.SIGINT)
        print("interrupted" if signum == signal.SIGINT else f"terminated ({signal.Signals(signum).name})",
              file=sys.stderr)
        return 128 + signum
    except Exception as exc:
        from benchmark.execution.disk import DiskFull, disk_full_line, is_disk_full

        if not is_disk_full(exc):
            raise
        # A full disk: the machine's state, not a bug: one line (the record is closed, see benchmark.execution.disk).
        print(f"error: {exc if isinstance(exc, DiskFull) else f'disk full: {disk_full_line(exc)}'}", file=sys.stderr)
        return 1
