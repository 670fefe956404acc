"""How fast the runner is: `python -m perf.runner_speed [--study smoke]`.

Prints, all measured in this one run (the machine's speed varies several-fold between runs):
1. the study's wall time from scratch (dataset collected, dynamics trained, 2 workers);
2. the tracking overhead per cell: the parent's MLflow logging time against the cell's compute, as a ratio;
3. the speedup of 2 workers over 1 on the same study (dataset cached, everything else fresh).
Every run writes to its own temporary results dir; nothing is written under `results/`.
"""

from __future__ import annotations

import argparse
import io
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from benchmark.running.invocation import run_study
from benchmark.running.journal import Summary
from benchmark.study.design import load_study


def timed_run(study_name: str, results_dir: Path, workers: int) -> tuple[float, Summary]:
    study = load_study(study_name)
    start = time.perf_counter()
    summary = run_study(study, workers=workers, results_dir=results_dir, out=io.StringIO())
    if not summary.ok:
        raise SystemExit(f"{study_name} failed: {summary.failed}")
    return time.perf_counter() - start, summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--study", default="smoke", help="study to time (default smoke)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="runner_speed_") as tmp:
        root = Path(tmp)
        scratch = root / "scratch"
        wall, summary = timed_run(args.study, scratch, workers=2)
        print(f"{args.study} from scratch on 2 workers (dataset collected, dynamics trained): {wall:.1f} s wall")

        log, compute = statistics.mean(summary.log_seconds), statistics.mean(summary.cell_seconds)
        print(f"tracking overhead per cell: {log:.3f} s logging in the parent vs {compute:.1f} s compute "
              f"in the worker = ratio {log / compute:.4f} (over {len(summary.log_seconds)} cells)")

        walls = {}
        for workers in (1, 2):
            results = root / f"workers{workers}"
            shutil.copytree(scratch / "datasets", results / "datasets")
            walls[workers], _ = timed_run(args.study, results, workers)
        print(f"{args.study} with the dataset cached: 1 worker {walls[1]:.1f} s, 2 workers {walls[2]:.1f} s: "
              f"speedup {walls[1] / walls[2]:.2f}x")


if __name__ == "__main__":
    main()
