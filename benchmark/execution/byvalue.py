"""Jobs that assume no disk shared with the driver: inputs handed over by the executor, outputs returned
by value.

The runner's jobs (benchmark.study.cell) read and write paths. `ByValue` wraps one for any executor: its input
fields get files the executor shared (`Executor.share`, materialised in the worker), its output fields are
paths relative to a fresh directory in the worker's own scratch space, and everything the job wrote there
comes back as bytes with its result; `receive` writes those files under the driver's results dir and
points the result's paths there. On one machine this costs a copy; on a cluster it is what makes a
worker on another node useful at all.
"""

from __future__ import annotations

import dataclasses
import shutil
import uuid
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from benchmark.execution.executor import files_under, scratch_dir, write_files


@dataclass(frozen=True)
class ByValue:
    job: Any  # a dataclass job
    fn: Callable[[Any], Any]
    inputs: Mapping[str, Any] = dataclasses.field(default_factory=dict)  # field -> shared file (or dict of them)
    outputs: tuple[str, ...] = ()  # fields holding paths relative to the job's output directory


@dataclass(frozen=True)
class Together:
    """Several ByValue jobs one function runs in one worker: `fn([job, ...])` returns one result each
    (the runner's group of cells trained together). What each job wrote comes back as its own Returned."""

    members: tuple[ByValue, ...]
    fn: Callable[[list[Any]], list[Any]]


@dataclass
class Returned:
    result: Any
    files: dict[str, bytes]


def run_by_value(wrapped: ByValue | Together) -> Returned | list[Returned]:
    """In the worker: materialise the inputs, run the job in a fresh scratch directory, return its files
    (for `Together`, each member in its own directory, one Returned each)."""
    members = wrapped.members if isinstance(wrapped, Together) else (wrapped,)
    roots = [scratch_dir() / "jobs" / uuid.uuid4().hex for _ in members]
    try:
        jobs = [_materialised(member, root) for member, root in zip(members, roots, strict=True)]
        if isinstance(wrapped, Together):
            results = wrapped.fn(jobs)
        else:
            results = [wrapped.fn(jobs[0])]
        returned = [Returned(_relative(result, root), files_under(root))
                    for result, root in zip(results, roots, strict=True)]
        return returned if isinstance(wrapped, Together) else returned[0]
    finally:
        for root in roots:
            shutil.rmtree(root, ignore_errors=True)


def _materialised(wrapped: ByValue, root: Path) -> Any:
    """The job with its inputs' local paths and its outputs under `root`."""
    root.mkdir(parents=True)
    changes: dict[str, Any] = {}
    for name, shared in wrapped.inputs.items():
        changes[name] = ({k: v.local_path() for k, v in shared.items()} if isinstance(shared, Mapping)
                         else None if shared is None else shared.local_path())
    for name in wrapped.outputs:
        changes[name] = root / getattr(wrapped.job, name)
    return dataclasses.replace(wrapped.job, **changes)


def receive(returned: Any, results_dir: Path) -> Any:
    """In the driver: write the job's files under `results_dir`; its result with paths pointing there
    (an exception, a lost worker, is passed through)."""
    if not isinstance(returned, Returned):
        return returned
    write_files(results_dir, returned.files)
    return _rebased(returned.result, Path(results_dir))


def _relative(result: Any, root: Path) -> Any:
    """Path fields under `root` made relative (marked by a leading "@/"), so the driver can place them."""
    if not dataclasses.is_dataclass(result):
        return result
    changes = {f.name: Path("@") / getattr(result, f.name).relative_to(root) for f in dataclasses.fields(result)
               if isinstance(getattr(result, f.name), Path) and getattr(result, f.name).is_relative_to(root)}
    return dataclasses.replace(result, **changes)


def _rebased(result: Any, results_dir: Path) -> Any:
    if not dataclasses.is_dataclass(result):
        return result
    changes = {f.name: results_dir / getattr(result, f.name).relative_to("@") for f in dataclasses.fields(result)
               if isinstance(getattr(result, f.name), Path) and getattr(result, f.name).parts[:1] == ("@",)}
    return dataclasses.replace(result, **changes)
