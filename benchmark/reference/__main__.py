"""`python -m benchmark.reference labels --checkout DIR --data FILE [--epochs N] [--seed S] [--out FILE]`: the CCIL
authors' dynamics model and labels (their code, from the checkout) beside this harness's on the same transitions.
`python -m benchmark.reference bc --checkout DIR --data FILE --seed S --out DIR [--epochs N]`: their plain BC trained
by their code (run it where d3rlpy 1.1.1 is installed: `tox -e d3rlpy`), its TorchScript policy.pt for the
harness's `d3rlpy_torchscript` policy.
`python -m benchmark.reference returns EVAL_FILE...`: each eval file's mean return and the authors' statistic over
them (mean +- np.std, ddof 0; ddof 1 beside it)."""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path

from tasks.errors import InputError

CHECKOUT_HELP = ("a checkout of https://github.com/personalrobotics/CCIL at a pinned commit (main 5a9e3c1 or "
                 "label-filtering dc7068a)")
DATA_HELP = "the data file (CCIL's pickle, e.g. hopper-expert-v2_25.pkl), read by the harness"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmark.reference", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    labels = commands.add_parser("labels", help="their labels against the harness's, transition by transition")
    labels.add_argument("--checkout", type=Path, required=True, help=CHECKOUT_HELP)
    labels.add_argument("--data", type=Path, required=True, help=DATA_HELP)
    labels.add_argument("--epochs", type=int, default=None,
                        help="dynamics epochs on both sides (default: their config's 200; fewer for a short look)")
    labels.add_argument("--seed", type=int, default=0, help="training seed of both models (default 0)")
    labels.add_argument("--selection", default="raw_quantile", choices=("raw_quantile", "absolute"),
                        help="the harness's selection to compare with theirs (default raw_quantile: the branch's)")
    labels.add_argument("--out", type=Path, default=None, help="also write the figures as JSON")
    bc = commands.add_parser("bc", help="their plain BC (d3rlpy 1.1.1) trained by their train_bc_policy; writes "
                                        "their policy.pt")
    bc.add_argument("--checkout", type=Path, required=True, help=CHECKOUT_HELP)
    bc.add_argument("--data", type=Path, required=True, help=DATA_HELP)
    bc.add_argument("--seed", type=int, required=True, help="their config's seed (utils.seed and d3rlpy.seed)")
    bc.add_argument("--out", type=Path, required=True,
                    help="their output.location: policy.pt lands at OUT/seed<S>/<env>/policy/naive/policy.pt")
    bc.add_argument("--epochs", type=int, default=None,
                    help="policy epochs (default: their config's 200; fewer for a short look)")
    returns = commands.add_parser("returns", help="eval files' mean returns and the authors' statistic over them")
    returns.add_argument("eval_files", type=Path, nargs="+",
                         help="eval files of `evaluate` (eval_info.json layout), one per agent (a training seed)")
    args = parser.parse_args(argv)
    if args.command == "bc":
        return _bc(args)
    if args.command == "returns":
        return _returns(args.eval_files)
    try:
        from benchmark.reference import authors

        if args.epochs is not None and args.epochs < 1:
            raise InputError(f"--epochs {args.epochs}: allowed an int >= 1")
        authors.checkout_commit(args.checkout)
        demos = authors.transitions(args.data)
        import baselines  # noqa: F401  (the pinned numerics before any torch kernel runs, as every cell)

        theirs = authors.their_labels(args.checkout, demos, args.seed, args.epochs)
        ours = authors.harness_labels(demos, args.seed, args.epochs, args.selection)
        figures = {"checkout_commit": authors.checkout_commit(args.checkout), "data": str(args.data),
                   "epochs": args.epochs, "seed": args.seed, "selection": args.selection,
                   **authors.compare(theirs, ours)}
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(authors.describe(figures))
    if args.out is not None:
        args.out.write_text(json.dumps(figures, indent=2) + "\n")
    return 0


def _bc(args: argparse.Namespace) -> int:
    try:
        import baselines  # noqa: F401  (the pinned numerics before any torch kernel runs, as every cell)
        from benchmark.reference import authors

        if args.epochs is not None and args.epochs < 1:
            raise InputError(f"--epochs {args.epochs}: allowed an int >= 1")
        commit = authors.checkout_commit(args.checkout)
        try:
            import d3rlpy
        except ImportError:
            raise InputError("bc: d3rlpy is not installed here; run it in the d3rlpy 1.1.1 environment (tox -e "
                             "d3rlpy, docs/reference.md)") from None
        start = time.perf_counter()
        policy = authors.their_bc(args.checkout, args.data, args.seed, args.out, args.epochs)
        seconds = time.perf_counter() - start
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    import torch

    made = {"checkout_commit": commit, "data": str(args.data),
            "data_sha256": hashlib.sha256(args.data.read_bytes()).hexdigest(), "seed": args.seed,
            "epochs": args.epochs, "d3rlpy": d3rlpy.__version__, "torch": torch.__version__,
            "train_seconds": round(seconds, 1), "policy": str(policy),
            "policy_sha256": hashlib.sha256(policy.read_bytes()).hexdigest()}
    policy.with_name("made.json").write_text(json.dumps(made, indent=2) + "\n")
    print(f"their BC, seed {args.seed}: {seconds:.0f} s; wrote {policy} (sha256 {made['policy_sha256'][:12]})")
    return 0


def _returns(paths: list[Path]) -> int:
    """Each eval file's mean return over its episodes, then the mean +- SD over the files: ddof 0 (the authors'
    tabulate_results.py, np.std) and ddof 1."""
    import numpy as np

    means = []
    for path in paths:
        try:
            info = json.loads(path.read_text())
            mean, n = float(info["aggregated"]["avg_sum_reward"]), int(info["aggregated"]["n_episodes"])
        except (OSError, ValueError, KeyError, TypeError) as exc:
            print(f"error: eval file {path}: no aggregated avg_sum_reward ({type(exc).__name__}: {exc}); allowed: an "
                  "eval file of a task scored by return (python -m benchmark evaluate ... --eval-file)", file=sys.stderr)
            return 2
        means.append(mean)
        print(f"{path}: mean return {mean:.1f} over {n} episodes")
    x = np.array(means)
    spread = f" (ddof 1: {x.std(ddof=1):.1f})" if len(x) > 1 else ""
    print(f"{len(x)} agents: mean {x.mean():.1f} +- {x.std():.1f} (np.std, ddof 0){spread}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
