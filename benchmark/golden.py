"""The golden record: what this code computes on the reference platform, written once, checked by tests.

    python -m benchmark.golden write [--parts datasets,weights,evaluation,quick]   # after a deliberate change
    python -m benchmark.golden check [--parts ...]                                  # what the tests check

Parts: `datasets` (a content digest of each task's first GOLDEN_DEMOS demos for data seed 0: the arrays,
not the file's bytes), `weights` (digests of a short training run per method on GraspCube's golden
demos), `evaluation` (the 48 trial rows of the GraspCube expert, eval seed 0) and `quick` (the `quick`
study's 18 success counts: docs/results.md's table is this part). Values are keyed by the platform
fingerprint (`baselines.numerics.platform_fingerprint`) and hold for the pinned packages recorded beside
them. A change of any value is either a bug or deliberate: then bump the task's or method's version and
rewrite the part, saying why in the commit.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
from collections.abc import Callable
from importlib.metadata import version
from pathlib import Path
from typing import Any

import numpy as np

RECORD = Path(__file__).with_name("golden.json")
GOLDEN_DEMOS = 3
PACKAGES = ("torch", "mujoco", "numpy", "gymnasium", "h5py", "robosuite")
SHORT = {"train_steps": 100, "hidden_sizes": [64, 64], "dynamics_steps": 100, "dynamics_hidden_sizes": [64, 64],
         "lipschitz": 10.0, "quantile": 0.8}
WEIGHT_TASK = "GraspCube"
QUICK = "quick"


def _sha(arrays: list[Any]) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a.detach().numpy() if hasattr(a, "detach") else a)
        h.update(f"{a.dtype.str}{a.shape}".encode() + a.tobytes())
    return h.hexdigest()


def _expert_tasks() -> list[str]:
    from tasks.registry import get_task, shipped_task_names

    # the harness's own tasks: an installed plugin's are not in the record
    return [name for name in shipped_task_names() if get_task(name).default_num_demos > 0]


def _golden_dataset(task: str, scratch: Path) -> Path:
    from tasks.datasets import make_dataset

    path = scratch / f"{task}.hdf5"
    if not path.exists():
        make_dataset(task, GOLDEN_DEMOS, 0, path)
    return path


def compute_datasets(scratch: Path) -> dict[str, str]:
    from tasks.datasets import content_digest
    from tasks.registry import get_task

    return {f"{t}-v{get_task(t).version}": content_digest(_golden_dataset(t, scratch)) for t in _expert_tasks()}


def compute_weights(scratch: Path) -> dict[str, str]:
    from baselines.registry import get_method, shipped_method_names
    from tasks.datasets import load_demos

    demos = load_demos(_golden_dataset(WEIGHT_TASK, scratch))
    out = {}
    for name in shipped_method_names():  # the harness's own methods: an installed plugin's are not in the record
        method = get_method(name)
        config = {k: v for k, v in SHORT.items() if k in method.config_cls.help()}
        fit = method.fit(demos, config, seed=0)
        out[f"{name}-v{method.version}"] = _sha(list(fit.policy.net.parameters()))
        if fit.diagnostics:
            out[f"{name}-v{method.version} diagnostics"] = _sha([fit.diagnostics[k] for k in sorted(fit.diagnostics)])
    return out


def compute_evaluation(scratch: Path) -> dict[str, Any]:
    from benchmark.study.protocol import evaluate
    from tasks.registry import get_task

    spec = get_task(WEIGHT_TASK)
    evaluation = evaluate(spec.make_expert(), WEIGHT_TASK, 0, "expert")
    return {"task": f"{WEIGHT_TASK}-v{spec.version}", "policy": "expert", "eval_seed": 0,
            "n_success": evaluation.n_success,
            "trials": [f"{t.ic} {t.trial} {int(t.success)} {t.steps}" for t in evaluation.trials]}  # ic trial success steps


def compute_quick(scratch: Path) -> dict[str, dict[str, list[int]]]:
    """Run the quick study (minutes) and return {method: {num_demos: [successes per seed]}}."""
    import io

    from benchmark import names
    from benchmark.record.tracking import StudyRecord, default_tracking_uri
    from benchmark.running.invocation import run_study
    from benchmark.study.design import load_study

    study = load_study(QUICK)
    results = scratch / "quick-results"
    summary = run_study(study, workers=2, results_dir=results, out=io.StringIO())
    if summary.failed:
        raise RuntimeError(f"quick: {len(summary.failed)} cell(s) failed: {summary.failed}")
    runs = StudyRecord(default_tracking_uri(results), QUICK, create=False).finished_cells()
    counts: dict[str, dict[str, dict[int, int]]] = {}
    for run in runs.values():
        p = run.data.params
        counts.setdefault(p[names.P_METHOD], {}).setdefault(p[names.P_NUM_DEMOS], {})[int(p[names.P_SEED])] = \
            int(run.data.metrics[names.M_N_SUCCESS])
    return {m: {n: [by_seed[s] for s in sorted(by_seed)] for n, by_seed in sorted(sizes.items(), key=lambda kv: int(kv[0]))}
            for m, sizes in sorted(counts.items())}


PARTS: dict[str, Callable[[Path], Any]] = {"datasets": compute_datasets, "weights": compute_weights,
                                           "evaluation": compute_evaluation, "quick": compute_quick}


def load_record() -> dict[str, Any]:
    return json.loads(RECORD.read_text()) if RECORD.exists() else {}


# The parts the methods compute: a method's version bump makes them stale on every platform not rewritten.
METHOD_PARTS = ("weights", "quick")


def recorded_methods(entry: dict[str, Any], part: str) -> dict[str, int]:
    """The method versions a platform's `part` was written with (an entry from before the field, whose parts
    were written together: the versions its weights part names, "bc-v2")."""
    if part in entry.get("methods", {}):
        return {name: int(v) for name, v in entry["methods"][part].items()}
    found = {}
    for key in entry.get("weights", {}):
        name, _, rest = key.partition("-v")
        found[name] = int(rest.split()[0])
    return found


def stale_methods(entry: dict[str, Any], part: str) -> list[str]:
    """The shipped methods whose version moved since `entry`'s `part` was written, e.g. ['bc v2 (now v3)']."""
    from baselines.registry import get_method, shipped_method_names

    recorded = recorded_methods(entry, part)
    return [f"{name} v{recorded[name]} (now v{get_method(name).version})" for name in shipped_method_names()
            if name in recorded and recorded[name] != get_method(name).version]


def expected(part: str) -> tuple[Any, str]:
    """(the recorded value of `part` for this platform, or None; why it does not apply here, or '')."""
    from baselines import numerics

    platform = numerics.platform_fingerprint()
    entry = load_record().get(platform)
    if entry is None:
        return None, f"the golden record has no values for platform {platform}"
    changed = {p: (entry["packages"].get(p), version(p)) for p in PACKAGES if entry["packages"].get(p) != version(p)}
    if changed:
        return None, "packages differ from the record's pins: " + ", ".join(
            f"{p} {have} (record {want})" for p, (want, have) in changed.items())
    stale = stale_methods(entry, part) if part in METHOD_PARTS else []
    if stale:
        return None, (f"the record's {part} for platform {platform} is stale, made by {', '.join(stale)}: rewrite "
                      f"it on such a machine (python -m benchmark.golden write --parts {part})")
    return entry.get(part), ""


def mismatch_message(part: str, key: str, got: Any, want: Any) -> str:
    return (f"golden record, {part} {key}: this code gives {got!r}, the record says {want!r}. If the change is "
            f"deliberate, bump the task's or method's version and rewrite the record (python -m benchmark.golden "
            f"write --parts {part}), saying why in the commit; otherwise this change altered the numbers by accident.")


def write(parts: list[str]) -> None:
    from baselines import numerics

    record = load_record()
    platform = numerics.platform_fingerprint()
    entry = record.setdefault(platform, {})
    entry["packages"] = {p: version(p) for p in PACKAGES}
    from baselines.registry import get_method, shipped_method_names

    for part in parts:
        if part in METHOD_PARTS:  # which versions made it (`stale_methods`)
            entry.setdefault("methods", {})[part] = {name: get_method(name).version for name in shipped_method_names()}
    with tempfile.TemporaryDirectory() as scratch:
        for part in parts:
            print(f"golden: computing {part} ...", file=sys.stderr, flush=True)
            entry[part] = PARTS[part](Path(scratch))
    RECORD.write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
    print(f"golden: wrote {', '.join(parts)} for {platform} to {RECORD}")


def quick_table(counts: dict[str, dict[str, list[int]]]) -> str:
    """docs/results.md's table of the quick study, from the record: the registry's methods in its order, then any
    other recorded method by name."""
    from baselines.registry import method_names

    known = method_names()
    methods = [m for m in known if m in counts] + sorted(set(counts) - set(known))
    sizes = sorted({n for m in methods for n in counts[m]}, key=int)
    lines = ["| demos | " + " | ".join(methods) + " |", "| --- |" + " --- |" * len(methods)]
    for n in sizes:
        lines.append(f"| {n} | " + " | ".join(" / ".join(map(str, counts[m].get(n, []))) for m in methods) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmark.golden", description=__doc__.splitlines()[0])
    parser.add_argument("action", choices=["write", "check", "table"])
    parser.add_argument("--parts", default="datasets,weights,evaluation",
                        help="comma-separated, of: " + ", ".join(PARTS) + " (quick runs the quick study: minutes)")
    args = parser.parse_args(argv)
    parts = [p.strip() for p in args.parts.split(",") if p.strip()]
    unknown = [p for p in parts if p not in PARTS]
    if unknown:
        parser.error(f"--parts: unknown {unknown}; allowed: {', '.join(PARTS)}")
    if args.action == "table":
        print(quick_table(expected("quick")[0] or {}))
        return 0
    if args.action == "write":
        write(parts)
        return 0
    failures = 0
    with tempfile.TemporaryDirectory() as scratch:
        for part in parts:
            want, why = expected(part)
            if why or want is None:
                print(f"{part}: not checked ({why or 'not recorded'})")
                continue
            got = PARTS[part](Path(scratch))
            if got != want:
                failures += 1
                print(mismatch_message(part, "", got, want))
            else:
                print(f"{part}: as recorded")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
