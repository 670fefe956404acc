"""A study's finished cells as plain files (to commit or send), and back into any MLflow store.

    export_study("paper", tracking_uri, Path("records/paper"))    # -> the export directory
    import_record(Path("records/paper"), other_tracking_uri)       # -> ImportSummary

An export directory (one per study; the same record always gives the same bytes):

    manifest.json              format, version, study, cell ids, the artifact names exported
    study.toml                 the study file of the newest invocation that logged one (if any)
    cells.csv                  one row per cell: id, run name, params, latest metrics (for people)
    invocations.json           each invocation's times: wall seconds, shared work per phase (benchmark.timing)
    cells/<cell id>/run.json   run name, start and end time, params, metrics (step histories where a
                               metric has several points, e.g. loss curves), tags
    cells/<cell id>/trials.csv, ccil_diagnostics.npz, cell_config.json   those the run has

Policies and videos stay out (large; reports do not read them). Nothing is pickled: JSON, CSV, and npz
files read back with allow_pickle=False. An import validates every file before its first write, skips
cells already finished in the target store (by cell id: importing twice adds nothing), and writes the
others as the runner does (status tag last), under one parent run of kind `study` that carries the study
file and the tag `ccil_bench.imported_from`.
"""

from __future__ import annotations

import json
import math
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from benchmark import names
from tasks.errors import InputError

FORMAT = "ccil-bench-record"
VERSION = 1
MANIFEST = "manifest.json"
RUN_JSON = "run.json"
CELLS_DIR = "cells"
CELLS_CSV = "cells.csv"
INVOCATIONS = "invocations.json"
ARTIFACTS = (names.A_TRIALS_CSV, names.A_DIAGNOSTICS, names.A_CELL_CONFIG)
T_IMPORTED_FROM = "ccil_bench.imported_from"  # on an import's parent run: the export directory
_RUN_KEYS = {"run_name": str, "start_time": int, "end_time": int, "params": dict, "metrics": dict,
             "metric_history": dict, "tags": dict}
TRIAL_COLUMNS = ("ic", "trial", "steps")  # and the score: `success` or `return` (tasks.family score kinds)
SCORE_COLUMNS = ("success", "return")


# --- export --------------------------------------------------------------------------------------------

def _number(value: float) -> float | str:
    """JSON has no inf or nan: those are written as strings float() reads back."""
    return value if math.isfinite(value) else str(value)


def _download(client: Any, run_id: str, artifact: str, tmp: Path) -> Path | None:
    try:
        return Path(client.download_artifacts(run_id, artifact, str(tmp)))
    except Exception:  # MLflow raises different types per artifact store for a missing file
        return None


def _run_json(client: Any, run: Any) -> dict[str, Any]:
    metrics, history = {}, {}
    for key in sorted(run.data.metrics):
        metrics[key] = _number(float(run.data.metrics[key]))
        points = client.get_metric_history(run.info.run_id, key)
        if len(points) > 1:
            history[key] = [[int(p.step), int(p.timestamp), _number(float(p.value))]
                            for p in sorted(points, key=lambda p: (p.step, p.timestamp))]
    return {
        "run_name": run.info.run_name or "",
        "start_time": int(run.info.start_time or 0),
        "end_time": int(run.info.end_time or run.info.start_time or 0),
        "params": dict(sorted(run.data.params.items())),
        "metrics": metrics,
        "metric_history": history,
        # MLflow's own tags (user, source, parent run id) belong to the store the run was made in
        "tags": {k: v for k, v in sorted(run.data.tags.items()) if not k.startswith("mlflow.")},
    }


def _open_study(tracking_uri: str, study: str) -> Any:
    from benchmark.tracking import StudyRecord, sqlite_path, store_exists

    if not store_exists(tracking_uri):
        raise InputError(f"no MLflow store at {sqlite_path(tracking_uri)} (tracking URI {tracking_uri!r})")
    record = StudyRecord(tracking_uri, study, create=False)
    if record.experiment_id is None:
        known = sorted(e.name for e in record.client.search_experiments() if e.name != "Default")
        raise InputError(f"unknown study {study!r}: no experiment of that name at {tracking_uri}; "
                         f"experiments there: {', '.join(known) or 'none'}")
    return record


DIAGNOSTICS = ("all", "figures", "none")  # which cells' label diagnostics (the large artifact) to export


def export_study(study: str, tracking_uri: str, out: Path, diagnostics: str = "all") -> Path:
    """Write the study's finished cells to `out` (replacing an earlier export there); returns `out`.
    `diagnostics`: every cell's label diagnostics; only those of each task's cells at its smallest data
    size and lowest training seed (the agents the report's label figures show: a record small enough to
    commit); or none."""
    if diagnostics not in DIAGNOSTICS:
        raise InputError(f"--diagnostics {diagnostics}: allowed: {', '.join(DIAGNOSTICS)}")
    out = Path(out)
    if out.exists() and (not out.is_dir() or (any(out.iterdir()) and not (out / MANIFEST).is_file())):
        raise InputError(f"--out {out}: exists and is not an export directory (no {MANIFEST}); allowed: a new "
                         "or empty directory, or an earlier export to replace")
    record = _open_study(tracking_uri, study)
    finished = record.finished_cells()
    if not finished:
        raise InputError(f"study {study!r} at {tracking_uri} has no finished cell runs: nothing to export")
    client = record.client
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        rows = []
        first = _first_cells(finished)
        for cell_id in sorted(finished):
            run = finished[cell_id]
            keep_diagnostics = diagnostics == "all" or (diagnostics == "figures" and cell_id in first)
            cell_dir = staging / CELLS_DIR / cell_id
            cell_dir.mkdir(parents=True)
            data = _run_json(client, run)
            (cell_dir / RUN_JSON).write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
            with tempfile.TemporaryDirectory() as tmp:
                for artifact in ARTIFACTS:
                    if artifact == names.A_DIAGNOSTICS and not keep_diagnostics:
                        continue
                    path = _download(client, run.info.run_id, artifact, Path(tmp))
                    if path is not None and path.is_file():
                        shutil.copyfile(path, cell_dir / artifact)
            rows.append({names.T_CELL_ID: cell_id, "run_name": data["run_name"], **data["params"],
                         **{k: v for k, v in data["metrics"].items() if k not in data["metric_history"]}})
        invocations = [{"run_name": r.info.run_name, "start_time": r.info.start_time, "end_time": r.info.end_time,
                        "metrics": {k: _number(v) for k, v in sorted(r.data.metrics.items()) if _is_time(k)}}
                       for r in record.invocations()]
        (staging / INVOCATIONS).write_text(json.dumps(invocations, indent=1, sort_keys=True) + "\n")
        study_file = _study_file(record)
        if study_file:
            (staging / names.A_STUDY_FILE).write_text(study_file)
        _write_csv(rows, staging / CELLS_CSV)
        manifest = {"format": FORMAT, "version": VERSION, "study": study, "cells": sorted(finished),
                    "artifacts": list(ARTIFACTS), "diagnostics": diagnostics}
        (staging / MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n")
        if out.exists():
            shutil.rmtree(out)
        staging.rename(out)  # the export appears whole or not at all
    finally:
        if staging.exists():
            shutil.rmtree(staging)
    return out


def _first_cells(finished: dict[str, Any]) -> set[str]:
    """Per task, the cells at its smallest data size and lowest training seed."""
    def key(run: Any) -> tuple[int, int]:
        return int(run.data.params.get(names.P_NUM_DEMOS, 0)), int(run.data.params.get(names.P_SEED, 0))

    first: dict[str, tuple[int, int]] = {}
    for run in finished.values():
        task = run.data.params.get(names.P_TASK, "")
        first[task] = min(first.get(task, key(run)), key(run))
    return {c for c, run in finished.items() if key(run) == first[run.data.params.get(names.P_TASK, "")]}


def _is_time(metric: str) -> bool:
    return metric == names.M_WALL_SECONDS or metric.startswith(names.SHARED_PREFIX)


def _study_file(record: Any) -> str:
    """The study file of the newest invocation that logged one ("" if none did)."""
    with tempfile.TemporaryDirectory() as tmp:
        for run in reversed(record.invocations()):
            path = _download(record.client, run.info.run_id, names.A_STUDY_FILE, Path(tmp))
            if path is not None and path.is_file():
                return path.read_text()
    return ""


def _write_csv(rows: list[dict[str, Any]], path: Path) -> None:
    import pandas as pd

    first = [names.T_CELL_ID, "run_name", *names.CELL_PARAMS]
    columns = first + sorted({k for row in rows for k in row} - set(first))
    pd.DataFrame(rows).reindex(columns=columns).to_csv(path, index=False)


# --- import --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ImportSummary:
    study: str
    imported: list[str]  # cell ids written now
    skipped: list[str]  # cell ids already finished in the target store

    def text(self) -> str:
        return (f"study {self.study}: {len(self.imported)} cell(s) imported, {len(self.skipped)} already finished "
                "in the target store")


@dataclass(frozen=True)
class _Cell:
    cell_id: str
    run: dict[str, Any]
    artifacts: tuple[Path, ...]


def _load_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(f"{path}: not readable JSON ({exc})") from None


def _check_run(path: Path, run: Any, cell_id: str) -> dict[str, Any]:
    if not isinstance(run, dict):
        raise InputError(f"{path}: expected a JSON object, got {type(run).__name__}")
    for key, kind in _RUN_KEYS.items():
        if not isinstance(run.get(key), kind) or isinstance(run.get(key), bool):
            raise InputError(f"{path}: field {key!r} is {run.get(key)!r}; allowed: a {kind.__name__}")
    tags = run["tags"]
    expected = {names.T_CELL_ID: cell_id, names.RUN_KIND: names.RUN_KIND_CELL, names.T_STATUS: names.STATUS_FINISHED}
    for key, value in expected.items():
        if tags.get(key) != value:
            raise InputError(f"{path}: tag {key!r} is {tags.get(key)!r}; allowed: {value!r}")
    for field in ("params", "tags"):
        for key, value in run[field].items():
            if not isinstance(value, str):
                raise InputError(f"{path}: {field}.{key} is {value!r}; allowed: a string")
    for key, value in run["metrics"].items():
        _metric(path, f"metrics.{key}", value)
    for key, points in run["metric_history"].items():
        if not isinstance(points, list) or not all(isinstance(p, list) and len(p) == 3 for p in points):
            raise InputError(f"{path}: metric_history.{key} must be a list of [step, timestamp, value]")
        for step, timestamp, value in points:
            if not isinstance(step, int) or not isinstance(timestamp, int):
                raise InputError(f"{path}: metric_history.{key} has step {step!r}, timestamp {timestamp!r}; "
                                 "allowed: integers")
            _metric(path, f"metric_history.{key}", value)
    return run


def _metric(path: Path, field: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | str):
        raise InputError(f"{path}: {field} is {value!r}; allowed: a number (or 'inf', '-inf', 'nan')")
    try:
        return float(value)
    except ValueError:
        raise InputError(f"{path}: {field} is {value!r}; allowed: a number (or 'inf', '-inf', 'nan')") from None


def _check_artifact(path: Path) -> None:
    """Each artifact is plain data, and what the reports read is readable."""
    try:
        if path.name == names.A_TRIALS_CSV:
            import pandas as pd

            columns = set(pd.read_csv(path).columns)
            missing = set(TRIAL_COLUMNS) - columns
            if missing or not columns & set(SCORE_COLUMNS):
                raise InputError(f"{path}: missing columns {sorted(missing) or ['success or return']}; needed: "
                                 f"{', '.join(TRIAL_COLUMNS)} and one of {', '.join(SCORE_COLUMNS)}")
        elif path.name == names.A_DIAGNOSTICS:
            with np.load(path, allow_pickle=False) as arrays:
                for key in arrays.files:
                    arrays[key]  # noqa: B018 - reading each array proves it is plain data
        elif path.name == names.A_CELL_CONFIG:
            _load_json(path)
    except InputError:
        raise
    except Exception as exc:  # a corrupt file of any kind: name it, write nothing
        raise InputError(f"{path}: not a readable {path.name} ({exc})") from None


def read_export(directory: Path) -> tuple[dict[str, Any], list[_Cell], str]:
    """(manifest, cells, study file) of an export directory, every file validated."""
    directory = Path(directory)
    manifest_path = directory / MANIFEST
    if not manifest_path.is_file():
        raise InputError(f"{directory}: not an export directory (no {MANIFEST}); make one with "
                         "`python -m benchmark export STUDY --out DIR`")
    manifest = _load_json(manifest_path)
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise InputError(f"{manifest_path}: field 'format' is {manifest.get('format') if isinstance(manifest, dict) else manifest!r}; "
                         f"allowed: {FORMAT!r}")
    if manifest.get("version") != VERSION:
        raise InputError(f"{manifest_path}: field 'version' is {manifest.get('version')!r}; allowed: {VERSION}")
    study = manifest.get("study")
    cell_ids = manifest.get("cells")
    if not isinstance(study, str) or not study:
        raise InputError(f"{manifest_path}: field 'study' is {study!r}; allowed: a study name")
    if not isinstance(cell_ids, list) or not all(isinstance(c, str) for c in cell_ids):
        raise InputError(f"{manifest_path}: field 'cells' must be a list of cell ids")
    present = sorted(p.name for p in (directory / CELLS_DIR).iterdir()) if (directory / CELLS_DIR).is_dir() else []
    if sorted(cell_ids) != present:
        raise InputError(f"{manifest_path}: field 'cells' lists {len(cell_ids)} cells, {directory / CELLS_DIR} holds "
                         f"{len(present)}; the export is incomplete or was edited")
    cells = []
    for cell_id in sorted(cell_ids):
        cell_dir = directory / CELLS_DIR / cell_id
        extra = sorted(p.name for p in cell_dir.iterdir() if p.name not in (RUN_JSON, *ARTIFACTS))
        if extra:
            raise InputError(f"{cell_dir}: unexpected files {extra}; allowed: {RUN_JSON}, {', '.join(ARTIFACTS)}")
        run = _check_run(cell_dir / RUN_JSON, _load_json(cell_dir / RUN_JSON), cell_id)
        artifacts = tuple(cell_dir / a for a in ARTIFACTS if (cell_dir / a).is_file())
        for path in artifacts:
            _check_artifact(path)
        cells.append(_Cell(cell_id, run, artifacts))
    manifest["invocations"] = _read_invocations(directory / INVOCATIONS)
    study_path = directory / names.A_STUDY_FILE
    return manifest, cells, study_path.read_text() if study_path.is_file() else ""


def _read_invocations(path: Path) -> list[dict[str, float]]:
    """Each invocation's time metrics (an export without the file: none)."""
    if not path.is_file():
        return []
    data = _load_json(path)
    if not isinstance(data, list) or not all(isinstance(i, dict) and isinstance(i.get("metrics"), dict) for i in data):
        raise InputError(f"{path}: must be a list of objects, each with a 'metrics' object")
    return [{k: _metric(path, k, v) for k, v in i["metrics"].items() if _is_time(k)} for i in data]


def import_record(directory: Path, tracking_uri: str) -> ImportSummary:
    """Import an export directory into the store at `tracking_uri` (see the module docstring)."""
    from benchmark.tracking import StoreLock, StudyRecord

    manifest, cells, study_file = read_export(directory)  # everything checked before the first write
    study = manifest["study"]
    with StoreLock(tracking_uri):
        record = StudyRecord(tracking_uri, study)
        finished = record.finished_cells()
        todo = [c for c in cells if c.cell_id not in finished]
        skipped = [c.cell_id for c in cells if c.cell_id in finished]
        if todo:
            parent = record.client.create_run(
                record.experiment_id, run_name=f"{study} import",
                start_time=max(c.run["end_time"] for c in todo),
                tags={names.RUN_KIND: names.RUN_KIND_PARENT, names.T_STUDY: study,
                      T_IMPORTED_FROM: str(Path(directory).resolve())})
            if study_file:
                record.client.log_text(parent.info.run_id, study_file, names.A_STUDY_FILE)
            times: dict[str, float] = {}  # the exported invocations' times, summed (benchmark.timing reads them)
            for invocation in manifest["invocations"]:
                for key, value in invocation.items():
                    times[key] = times.get(key, 0.0) + value
            for key, value in sorted(times.items()):
                record.client.log_metric(parent.info.run_id, key, value)
            for cell in todo:
                if record.cell_finished(cell.cell_id):  # a driver on a shared server finished it meanwhile
                    skipped.append(cell.cell_id)
                    continue
                _write_cell(record, parent.info.run_id, cell)
            record.client.set_terminated(parent.info.run_id, "FINISHED",
                                         end_time=max(c.run["end_time"] for c in todo))
    return ImportSummary(study, [c.cell_id for c in todo if c.cell_id not in skipped], skipped)


def _write_cell(record: Any, parent_run_id: str, cell: _Cell) -> None:
    """One cell run as the runner writes it: everything, then the status tag last."""
    from mlflow.entities import Metric, Param, RunTag

    run, client = cell.run, record.client
    tags = {k: v for k, v in run["tags"].items() if k != names.T_STATUS}
    created = client.create_run(record.experiment_id, run_name=run["run_name"] or None,
                                start_time=run["start_time"] or None,
                                tags={names.RUN_KIND: names.RUN_KIND_CELL, names.T_CELL_ID: cell.cell_id,
                                      names.PARENT_RUN_ID: parent_run_id})
    run_id = created.info.run_id
    at = run["end_time"] or run["start_time"]
    metrics = [Metric(k, float(v), at, 0) for k, v in run["metrics"].items() if k not in run["metric_history"]]
    metrics += [Metric(k, float(value), timestamp, step) for k, points in run["metric_history"].items()
                for step, timestamp, value in points]
    params = [Param(k, v) for k, v in run["params"].items()]
    tag_list = [RunTag(k, v) for k, v in {**tags, names.PARENT_RUN_ID: parent_run_id}.items()]
    for kind, items, limit in (("params", params, 100), ("tags", tag_list, 100), ("metrics", metrics, 1000)):
        for i in range(0, len(items), limit):  # MLflow's per-call limits of log_batch
            client.log_batch(run_id, **{kind: items[i:i + limit]})
    for path in cell.artifacts:
        client.log_artifact(run_id, str(path))
    client.set_terminated(run_id, "FINISHED", end_time=run["end_time"] or None)
    client.set_tag(run_id, names.T_STATUS, names.STATUS_FINISHED)  # last: now the cell counts as done
