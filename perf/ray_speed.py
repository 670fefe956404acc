"""How fast the Ray executor is: `python -m perf.ray_speed [--study STUDY] [--paper-workers 1 2 8 32]`.

Prints, all measured in this one run (the machine's speed varies several-fold between runs, so only the
ratios mean something), with the machine's load before and after:
1. Ray with 2 CPUs over Ray with 1 CPU on the same study (dataset cached, everything else fresh;
   target >= 1.8x), beside the local pool's own 2-over-1 (what the machine allows: on 2 cores the
   driver and the OS share them with the cells);
2. Ray's overhead per cell over the local pool, both on 2 workers: the ratio of their wall times on the
   same cells (Ray's start-up, which also starts its worker processes, reported apart; the local pool
   spawns its workers inside the study's wall time), and how much of it is the cells' own compute
   running slower inside Ray's workers; target <= 5%;
3. a simulated scale-up of the `paper` study: the dry run's estimate on N workers beside its critical path
   (the longest chain of dependent jobs, which no number of workers can beat).
Every run writes to its own temporary results dir; nothing is written under `results/`. The default
study, `perf/ray_speed_study.toml`, is four BC cells of `paper`'s size (about 20 s each);
`--study smoke` (3 cells of about 7 s: a fixed cost per task weighs far more, and 3 cells on 2 workers
cannot scale beyond 1.5x) is a quicker check.
"""

from __future__ import annotations

import argparse
import io
import os
import shutil
import tempfile
import time
from pathlib import Path

from benchmark.execution.executor import make_executor
from benchmark.planning.plan import plan_study
from benchmark.running.invocation import run_study
from benchmark.running.journal import Summary
from benchmark.study.design import load_study


def load() -> str:
    one, five, _ = os.getloadavg()
    return f"load average {one:.2f} (1 min), {five:.2f} (5 min) on {os.cpu_count()} cpus"


def timed(study_name: str, results: Path, executor_name: str, workers: int) -> tuple[float, float, Summary]:
    """(start-up seconds of the executor, wall seconds of the study, summary)."""
    study = load_study(study_name)
    start = time.perf_counter()
    executor = make_executor(executor_name, workers=workers)
    startup = time.perf_counter() - start
    start = time.perf_counter()
    summary = run_study(study, results_dir=results, executor=executor, out=io.StringIO())
    wall = time.perf_counter() - start
    if not summary.ok:
        raise SystemExit(f"{study_name} on {executor_name} failed: {summary.failed}")
    return startup, wall, summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--study", default=str(Path(__file__).with_name("ray_speed_study.toml")),
                        help="study to time (default: four paper-sized cells, perf/ray_speed_study.toml)")
    parser.add_argument("--paper-workers", type=int, nargs="+", default=[1, 2, 8, 32, 128])
    args = parser.parse_args()
    print(f"before: {load()}")
    with tempfile.TemporaryDirectory(prefix="ray_speed_") as tmp:
        root = Path(tmp)
        # the dataset once (its collection is not what is compared)
        _, collect, _ = timed(args.study, root / "collect", "local", 2)
        print(f"{args.study}: dataset collected and study run once on the local pool in {collect:.1f} s")

        def fresh(name: str) -> Path:
            shutil.copytree(root / "collect" / "datasets", root / name / "datasets")
            return root / name

        results = {}
        for name, executor, workers in (("ray1", "ray", 1), ("ray2", "ray", 2), ("local1", "local", 1),
                                        ("local2", "local", 2)):
            results[name] = timed(args.study, fresh(name), executor, workers)
            startup, wall, summary = results[name]
            print(f"  {executor} on {workers} worker(s): start-up {startup:.1f} s, study {wall:.1f} s wall, "
                  f"{len(summary.finished_now)} cells, {sum(summary.cell_seconds):.1f} s of cell compute")
        speedup = results["ray1"][1] / results["ray2"][1]
        local_speedup = results["local1"][1] / results["local2"][1]
        print(f"1. Ray 2 CPUs over 1 CPU: {results['ray1'][1]:.1f} s / {results['ray2'][1]:.1f} s = "
              f"{speedup:.2f}x (target >= 1.8x); the local pool's 2 workers over 1: {local_speedup:.2f}x")
        _, ray_wall, ray_summary = results["ray2"]
        _, local_wall, local_summary = results["local2"]
        # Both run the same cells on 2 workers, so the wall ratio is the overhead per cell (a wall difference
        # divided by the number of cells would undercount it by the number of workers running in parallel).
        ray_compute, local_compute = sum(ray_summary.cell_seconds), sum(local_summary.cell_seconds)
        print(f"2. Ray over the local pool (2 workers, start-up apart): {ray_wall:.1f} s vs {local_wall:.1f} s "
              f"wall = {ray_wall / local_wall - 1:+.1%} per cell (target <= 5%); of it, the cells' own compute "
              f"inside the workers: {ray_compute:.1f} s vs {local_compute:.1f} s = "
              f"{ray_compute / local_compute - 1:+.1%}")
        paper = load_study("paper")
        print("3. paper, simulated from the dry run's cost model (nothing cached):")
        for workers in args.paper_workers:
            plan = plan_study(paper, root / "paper", {}, workers)
            print(f"  {workers:4d} worker(s): {plan.estimate_seconds / 3600:6.2f} h, critical path "
                  f"{plan.critical_path_seconds / 3600:.2f} h")
    print(f"after: {load()}")


if __name__ == "__main__":
    main()
