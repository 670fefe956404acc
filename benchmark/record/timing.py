"""Where a study's time went, from its record: per task and method, the cells' training and evaluation
seconds (measured in the worker); the shared work (dataset collection, stage products such as CCIL's
dynamics models) of each invocation; and the wall time of the invocations. A cell's training seconds
exclude the shared products it used. A cell trained in a group (benchmark.study.groups) waited for the group's
training: where a (task, method) has such cells, the phase `train_per_agent` beside `train` counts each
cell's share (`train_seconds` / `train_group_size`), whose totals are compute spent and compare with a
record made without groups.
"""

from __future__ import annotations

import statistics
from collections.abc import Iterable, Mapping
from typing import Any

from benchmark import names
from benchmark.study.estimate import format_seconds

PHASES = (names.M_TRAIN_SECONDS, names.M_EVAL_SECONDS)
PER_AGENT = "train_per_agent_seconds"  # the pseudo-phase of the grouped cells' shares


def phase_seconds(finished: Mapping[str, Any]) -> dict[tuple[str, str, str], list[float]]:
    """(task, method, phase) -> the seconds of each finished cell run that recorded that phase."""
    out: dict[tuple[str, str, str], list[float]] = {}
    grouped: set[tuple[str, str, str]] = set()
    for run in finished.values():
        params, metrics = run.data.params, run.data.metrics
        for phase in PHASES:
            if phase in metrics:
                key = (params.get(names.P_TASK, "?"), params.get(names.P_METHOD, "?"), phase)
                out.setdefault(key, []).append(float(metrics[phase]))
        if names.M_TRAIN_SECONDS in metrics:
            size = float(metrics.get(names.M_TRAIN_GROUP_SIZE, 1))
            key = (params.get(names.P_TASK, "?"), params.get(names.P_METHOD, "?"), PER_AGENT)
            out.setdefault(key, []).append(float(metrics[names.M_TRAIN_SECONDS]) / size)
            if size > 1:
                grouped.add(key)
    return dict(sorted((k, v) for k, v in out.items() if k[2] != PER_AGENT or k in grouped))


def describe_times(finished: Mapping[str, Any], invocations: Iterable[Any]) -> str:
    """Text for `plan STUDY`: the record's time per phase (cells, median, total) and per invocation."""
    invocations = list(invocations)
    walls = [float(r.data.metrics[names.M_WALL_SECONDS]) for r in invocations if names.M_WALL_SECONDS in r.data.metrics]
    lines = [f"time in the record: {len(finished)} finished cell(s); {len(walls)} completed invocation(s), "
             f"wall time {format_seconds(sum(walls))} in total"]
    for (task, method, phase), seconds in phase_seconds(finished).items():
        lines.append(f"  {task} {method} {phase.replace('_seconds', '')}: {len(seconds)} cell(s), median "
                     f"{statistics.median(seconds):.1f} s, total {format_seconds(sum(seconds))}")
    for phase, (jobs, seconds) in shared_seconds(invocations).items():
        lines.append(f"  shared {phase}: {jobs} job(s), total {format_seconds(seconds)}")
    return "\n".join(lines)


def shared_seconds(invocations: Iterable[Any]) -> dict[str, tuple[int, float]]:
    """phase -> (jobs, seconds) of the shared work the invocations ran (tracking.end_invocation)."""
    out: dict[str, tuple[int, float]] = {}
    for run in invocations:
        metrics = run.data.metrics
        for key, value in metrics.items():
            if key.startswith(names.SHARED_PREFIX) and key.endswith("_seconds"):
                phase = key[len(names.SHARED_PREFIX):-len("_seconds")]
                jobs, seconds = out.get(phase, (0, 0.0))
                out[phase] = (jobs + int(metrics.get(f"{names.SHARED_PREFIX}{phase}_jobs", 0)), seconds + float(value))
    return dict(sorted(out.items()))
