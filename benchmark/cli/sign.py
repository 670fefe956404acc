"""`python -m benchmark sign DIR`: sign an export edited on purpose, so that `import` takes it, marked."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = ("sign an exported record edited on purpose: check it as `import` does (all but the digests), write "
        "its digests anew and list the files changed; an import then tags its runs ccil_bench.imported_edited")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("directory", type=Path, help="the export directory (holds manifest.json)")


def run(args: argparse.Namespace) -> int:
    from benchmark.record.transfer import MANIFEST, T_IMPORTED_EDITED, read_export, sign_export

    changed = sign_export(args.directory)
    if not changed:
        print(f"{args.directory}: nothing changed since it was signed; left as it is")
        return 0
    sha256 = read_export(args.directory)[0]["sha256"]
    print(f"signed {args.directory}: {len(changed)} file(s) changed ({', '.join(changed[:5])}"
          f"{', ...' if len(changed) > 5 else ''}), listed in {MANIFEST} as edited; an import tags its runs "
          f"{T_IMPORTED_EDITED}; export sha256 {sha256}")
    return 0
