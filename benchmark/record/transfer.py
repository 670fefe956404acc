"""A study's finished cells as plain files (to commit or send), and back into any MLflow store.

    export_study("paper", tracking_uri, Path("records/paper"))    # -> the export directory
    import_record(Path("records/paper"), other_tracking_uri)       # -> ImportSummary

An export directory (one per study; the same record always gives the same bytes):

    manifest.json              format, version, study, cell ids, the artifact names exported, the
                               SHA-256 of every other file (`files`) and of the export as a whole
                               (`sha256`, over the manifest's other fields: it covers every file); the
                               cells whose run had no cell_config.json (`without_config`, if any)
    study.toml                 the study file of the newest invocation that logged one (if any)
    cells.csv                  one row per cell: id, run name, params, latest metrics (for people)
    invocations.json           each invocation's times: wall seconds, shared work per phase (benchmark.record.timing)
    cells/<cell id>/run.json   run name, start and end time, params, metrics (step histories where a
                               metric has several points, e.g. loss curves), tags
    cells/<cell id>/trials.csv, ccil_diagnostics.npz, cell_config.json   those the run has

Policies and videos stay out (large; reports do not read them). Nothing is pickled: JSON, CSV, and npz
files read back with allow_pickle=False.

An export is an input from outside (a colleague's tarball), so an import checks all of it before its
first write, and refuses, in one line naming the file: a symbolic link or anything but a regular file or
directory, a file or directory the format has no place for or the manifest does not list, a listed file
missing, a digest that differs (an edit), a study name or cell id that is not a plain identifier (no
path can leave the export or the store), a cell without its cell_config.json (unless signed as edited, or
exported so: `without_config`, its run then tagged `ccil_bench.imported_unchecked`), a study.toml that is
not the study's TOML, an npz that would inflate past MAX_NPZ_BYTES, and contents that disagree: trial rows with the run's counts
(n_trials, n_success, success_rate, mean_return), a cell id with the configuration it hashes, the run's
params with that configuration. Then it skips cells already finished in the target store (by cell id:
importing twice adds nothing), and writes the others as the runner does (status tag last), under one
parent run of kind `study` that carries the study file and the tag `ccil_bench.imported_from`.

An export edited on purpose imports once it is signed again (`sign_export`, `python -m benchmark sign
DIR`): its manifest then lists the files changed since export (`edited`), and the import tags the parent
run and every cell run it writes `ccil_bench.imported_edited` with that list. The digests detect edits,
not authors: anyone can sign, so to trust where an export came from, compare its `sha256` with the one
its sender's `export` printed.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from benchmark import names
from tasks.errors import InputError

FORMAT = "ccil-bench-record"
VERSION = 2  # 2: digests of every file and of the whole (`files`, `sha256`), `edited` once re-signed
MANIFEST = "manifest.json"
RUN_JSON = "run.json"
CELLS_DIR = "cells"
CELLS_CSV = "cells.csv"
INVOCATIONS = "invocations.json"
ARTIFACTS = (names.A_TRIALS_CSV, names.A_DIAGNOSTICS, names.A_CELL_CONFIG)
T_IMPORTED_FROM = "ccil_bench.imported_from"  # on an import's parent run: the export directory
T_IMPORTED_EDITED = "ccil_bench.imported_edited"  # on an import of a re-signed export: the files edited
T_IMPORTED_UNCHECKED = "ccil_bench.imported_unchecked"  # on a cell run imported without its cell_config.json
WITHOUT_CONFIG = "without_config"  # manifest field: the cells exported without a cell_config.json (none made one)
TOP_FILES = (names.A_STUDY_FILE, CELLS_CSV, INVOCATIONS)  # beside the manifest (cells/ holds the rest)
CELL_FILES = (RUN_JSON, *ARTIFACTS)
MAX_NPZ_BYTES = 1 << 28  # what an npz of an export may inflate to (256 MiB; the published records' largest: 3 MB)
SIGN_HINT = "to import an export edited on purpose, sign it again: `python -m benchmark sign DIR`"
_RUN_KEYS = {"run_name": str, "start_time": int, "end_time": int, "params": dict, "metrics": dict,
             "metric_history": dict, "tags": dict}
TRIAL_COLUMNS = ("ic", "trial", "steps")  # and the score: `success` or `return` (tasks.family score kinds)
SCORE_COLUMNS = ("success", "return")


# --- export --------------------------------------------------------------------------------------------

def _number(value: float) -> float | str:
    """JSON has no inf or nan: those are written as strings float() reads back."""
    return value if math.isfinite(value) else str(value)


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


DIAGNOSTICS = ("all", "figures", "none")  # which cells' label diagnostics (the large artifact) to export
CELLS = ("all", "study")  # every finished cell of the store's study, or those of its study file as last run


def export_study(study: str, tracking_uri: str, out: Path, diagnostics: str = "all", cells: str = "all") -> Path:
    """Write the study's finished cells to `out` (replacing an earlier export there); returns `out`.
    `diagnostics`: every cell's label diagnostics; only those of each task's cells at its smallest data
    size and lowest training seed (the agents the report's label figures show: a record small enough to
    commit); or none. `cells`: every finished cell, or only those of the study file as last run (a store
    that also holds an older design's cells, imported to reuse the ones the new design shares)."""
    if diagnostics not in DIAGNOSTICS:
        raise InputError(f"--diagnostics {diagnostics}: allowed: {', '.join(DIAGNOSTICS)}")
    if cells not in CELLS:
        raise InputError(f"--cells {cells}: allowed: {', '.join(CELLS)}")
    out = Path(out)
    if out.exists() and (not out.is_dir() or (any(out.iterdir()) and not (out / MANIFEST).is_file())):
        raise InputError(f"--out {out}: exists and is not an export directory (no {MANIFEST}); allowed: a new "
                         "or empty directory, or an earlier export to replace")
    from benchmark.record.tracking import download_artifact, open_study

    record = open_study(tracking_uri, study)
    finished = record.finished_cells()
    if cells == "study":
        finished = _of_study_file(record.study_file(), finished, study)
    if not finished:
        raise InputError(f"study {study!r} at {tracking_uri} has no finished cell runs: nothing to export")
    client = record.client
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        rows = []
        without_config: list[str] = []  # runs the runner did not write (a store filled by hand): said in the manifest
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
                    path = download_artifact(client, run.info.run_id, artifact, Path(tmp))
                    if path is not None:
                        shutil.copyfile(path, cell_dir / artifact)
                    elif artifact == names.A_CELL_CONFIG:
                        without_config.append(cell_id)
            rows.append({names.T_CELL_ID: cell_id, "run_name": data["run_name"], **data["params"],
                         **{k: v for k, v in data["metrics"].items() if k not in data["metric_history"]}})
        invocations = [{"run_name": r.info.run_name, "start_time": r.info.start_time, "end_time": r.info.end_time,
                        "metrics": {k: _number(v) for k, v in sorted(r.data.metrics.items()) if _is_time(k)}}
                       for r in record.invocations()]
        (staging / INVOCATIONS).write_text(json.dumps(invocations, indent=1, sort_keys=True) + "\n")
        study_file = record.study_file()
        if study_file:
            (staging / names.A_STUDY_FILE).write_text(study_file)
        _write_csv(rows, staging / CELLS_CSV)
        manifest = {"format": FORMAT, "version": VERSION, "study": study, "cells": sorted(finished),
                    "artifacts": list(ARTIFACTS), "diagnostics": diagnostics}
        if without_config:
            manifest[WITHOUT_CONFIG] = without_config
        _write_manifest(staging, manifest)
        if out.exists():
            shutil.rmtree(out)
        staging.rename(out)  # the export appears whole or not at all
    finally:
        if staging.exists():
            shutil.rmtree(staging)
    return out


def _of_study_file(study_file: str, finished: dict[str, Any], study: str) -> dict[str, Any]:
    from benchmark.record.tracking import study_file_cells

    expected = study_file_cells(study_file, finished)
    if expected is None:
        why = "does not expand in this checkout" if study_file else "is not in the record"
        raise InputError(f"--cells study: the study file of {study!r} as last run {why}; allowed: --cells all")
    ids = {cell.cell_id for cell in expected}
    return {cell_id: run for cell_id, run in finished.items() if cell_id in ids}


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


def _write_csv(rows: list[dict[str, Any]], path: Path) -> None:
    import pandas as pd

    first = [names.T_CELL_ID, "run_name", *names.CELL_PARAMS]
    columns = first + sorted({k for row in rows for k in row} - set(first))
    pd.DataFrame(rows).reindex(columns=columns).to_csv(path, index=False)


# --- digests -------------------------------------------------------------------------------------------

def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _whole(manifest: dict[str, Any]) -> str:
    """The export's digest: of the manifest's fields but this one (the files' digests among them)."""
    fields = {k: v for k, v in manifest.items() if k != "sha256"}
    return hashlib.sha256(json.dumps(fields, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def _tree(directory: Path, cell_ids: list[str]) -> list[str]:
    """Every file of the export but the manifest, as relative paths; InputError for a link, a special
    file, or a file or directory the format has no place for. Nothing is followed: a link is refused."""
    allowed_dirs = {CELLS_DIR, *(f"{CELLS_DIR}/{c}" for c in cell_ids)}
    files = []
    for root, dirs, names_here in os.walk(directory):
        where = Path(root).relative_to(directory).as_posix()
        for name in sorted(dirs) + sorted(names_here):
            path = Path(root) / name
            rel = name if where == "." else f"{where}/{name}"
            if path.is_symlink():
                raise InputError(f"{path}: a symbolic link; an export holds only regular files and directories")
            if path.is_dir():
                if rel not in allowed_dirs:
                    raise InputError(f"{path}: a directory an export has no place for; allowed: {CELLS_DIR}/ and "
                                     f"{CELLS_DIR}/<cell id>/ of each cell {MANIFEST} lists")
                continue
            in_cell = where.startswith(f"{CELLS_DIR}/") and name in CELL_FILES
            if not path.is_file() or not (in_cell or (where == "." and name in (MANIFEST, *TOP_FILES))):
                raise InputError(f"{path}: not a file of an export; allowed: {', '.join(TOP_FILES)} beside "
                                 f"{MANIFEST}, and {', '.join(CELL_FILES)} in a cell's directory")
            if rel != MANIFEST:
                files.append(rel)
    return sorted(files)


def _verify_digests(directory: Path, manifest: dict[str, Any], tree: list[str]) -> None:
    """Every file the manifest lists is there with its digest, no other file is, and the whole agrees."""
    path = directory / MANIFEST
    listed = manifest.get("files")
    if not isinstance(listed, dict) or not all(isinstance(v, str) for v in listed.values()):
        raise InputError(f"{path}: field 'files' must map each file to its sha256")
    for rel in tree:
        if rel not in listed:
            raise InputError(f"{directory / rel}: not in {MANIFEST}'s files (added after export?); {SIGN_HINT}")
    for rel, digest in sorted(listed.items()):
        if rel not in tree:  # a name that is no file here: missing, or one that would leave the directory
            raise InputError(f"{path}: lists {rel!r}, which is not a file of this export (deleted after export, "
                             f"or a name outside it); {SIGN_HINT}")
        if _sha256(directory / rel) != digest:
            raise InputError(f"{directory / rel}: its sha256 differs from the one {MANIFEST} lists (edited after "
                             f"export?); {SIGN_HINT}")
    if manifest.get("sha256") != _whole(manifest):
        raise InputError(f"{path}: its sha256 {manifest.get('sha256')!r} is not that of its fields (the manifest "
                         f"was edited); {SIGN_HINT}")


def _write_manifest(directory: Path, manifest: dict[str, Any]) -> dict[str, Any]:
    """The manifest with the digests of every file in `directory`, written; returns it."""
    files = {rel: _sha256(directory / rel) for rel in _tree(directory, manifest["cells"])}
    manifest = {**{k: v for k, v in manifest.items() if k not in ("files", "sha256", "invocations")},
                "files": files}
    manifest["sha256"] = _whole(manifest)
    (directory / MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n")
    return manifest


def sign_export(directory: Path) -> list[str]:
    """Sign an export edited on purpose: every check of an import but the digests, then the digests anew,
    and the files changed since export added to the manifest's `edited` (an import tags its runs with
    them). Returns the files changed since the last signature ([]: nothing to sign, nothing written)."""
    directory = Path(directory)
    manifest, _, _ = read_export(directory, verify_digests=False)
    before = manifest.get("files") if isinstance(manifest.get("files"), dict) else {}
    now = {rel: _sha256(directory / rel) for rel in _tree(directory, manifest["cells"])}
    changed = sorted(rel for rel in set(before) | set(now) if before.get(rel) != now.get(rel))
    if manifest.get("version") == VERSION and not changed and manifest.get("sha256") == _whole(
            {k: v for k, v in manifest.items() if k != "invocations"}):
        return []
    changed = changed or [MANIFEST]
    edited = manifest.get("edited") if isinstance(manifest.get("edited"), list) else []
    _write_manifest(directory, {**manifest, "version": VERSION, "edited": sorted({*map(str, edited), *changed})})
    return changed


# --- import --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ImportSummary:
    study: str
    imported: list[str]  # cell ids written now
    skipped: list[str]  # cell ids already finished in the target store
    sha256: str = ""  # the export's digest (compare it with the one its sender's `export` printed)
    edited: tuple[str, ...] = ()  # files edited after export, then signed again

    def text(self) -> str:
        line = (f"study {self.study}: {len(self.imported)} cell(s) imported, {len(self.skipped)} already finished "
                f"in the target store (export sha256 {self.sha256})")
        if self.edited:
            line += f"; edited after export and signed again ({len(self.edited)} file(s)), tagged {T_IMPORTED_EDITED}"
        return line


@dataclass(frozen=True)
class _Cell:
    cell_id: str
    run: dict[str, Any]
    artifacts: tuple[Path, ...]


def _load_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(f"{path}: not readable JSON ({_one_line(exc)})") from None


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


def _check_npz_size(path: Path) -> None:
    """An npz inflates to at most MAX_NPZ_BYTES, by what its zip directory declares (the most zipfile reads of
    a member) and by what each array's header says it holds: checked before a byte is inflated."""
    import zipfile

    from numpy.lib import format as npy

    with zipfile.ZipFile(path) as archive:
        members = archive.infolist()
        declared = sum(m.file_size for m in members)
        if declared > MAX_NPZ_BYTES:
            raise InputError(f"{path}: inflates to {declared} bytes; allowed: at most {MAX_NPZ_BYTES}")
        for member in members:
            with archive.open(member) as f:
                version = npy.read_magic(f)
                shape, _, dtype = (npy.read_array_header_1_0 if version == (1, 0) else npy.read_array_header_2_0)(f)
                if math.prod(shape) * dtype.itemsize > member.file_size:
                    raise InputError(f"{path}: {member.filename} declares a {shape} {dtype} array, more than its "
                                     f"{member.file_size} bytes hold; the file is damaged or forged")


def _check_artifact(path: Path) -> None:
    """Each artifact is plain data, and what the reports read is readable (trial rows: `_check_trials`)."""
    try:
        if path.name == names.A_DIAGNOSTICS:
            _check_npz_size(path)
            with np.load(path, allow_pickle=False) as arrays:
                for key in arrays.files:
                    arrays[key]  # noqa: B018 - reading each array proves it is plain data
        elif path.name == names.A_CELL_CONFIG:
            _load_json(path)
    except InputError:
        raise
    except Exception as exc:  # a corrupt file of any kind: name it, write nothing
        raise InputError(f"{path}: not a readable {path.name} ({_one_line(exc)})") from None


def _one_line(exc: BaseException, limit: int = 300) -> str:
    """An exception's text on one line (a library's message may span several), cut to `limit` characters."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= limit else text[:limit] + "..."


def _check_trials(path: Path, metrics: dict[str, Any]) -> None:
    """The trial rows are the run's counts: as many rows as n_trials, as many successes as n_success
    (and their rate), their returns' mean the mean_return."""
    import pandas as pd

    try:
        trials = pd.read_csv(path)
    except Exception as exc:  # a corrupt file of any kind: name it, write nothing
        raise InputError(f"{path}: not a readable {path.name} ({_one_line(exc)})") from None
    missing = set(TRIAL_COLUMNS) - set(trials.columns)
    if missing or not set(trials.columns) & set(SCORE_COLUMNS):
        raise InputError(f"{path}: missing columns {sorted(missing) or ['success or return']}; needed: "
                         f"{', '.join(TRIAL_COLUMNS)} and one of {', '.join(SCORE_COLUMNS)}")
    value = {k: _metric(path, k, v) for k, v in metrics.items()}

    def agree(metric: str, expected: float, what: str) -> None:
        if metric not in value or not math.isclose(value[metric], expected, rel_tol=1e-9, abs_tol=1e-9):
            raise InputError(f"{path}: {what} is {expected:g}, but {path.with_name(RUN_JSON)} has {metric} "
                             f"{value.get(metric, 'missing')}; the two were edited apart")

    agree(names.M_N_TRIALS, len(trials), "the number of trial rows")
    if "success" in trials:
        if trials["success"].dtype != bool:
            raise InputError(f"{path}: column success holds {sorted(set(map(str, trials['success'])))[:5]}; "
                             "allowed: True, False")
        successes = int(trials["success"].sum())
        agree(names.M_N_SUCCESS, successes, "the number of successful trials")
        agree(names.M_SUCCESS_RATE, successes / len(trials), "the rows' success rate")
    if "return" in trials:
        returns = pd.to_numeric(trials["return"], errors="coerce")
        if returns.isna().any():
            raise InputError(f"{path}: column return holds a value that is not a number")
        agree(names.M_MEAN_RETURN, float(returns.mean()), "the rows' mean return")


def _check_config(path: Path, config: Any, cell_id: str, params: dict[str, str]) -> None:
    """The cell configuration hashes to the cell's id (by `benchmark.study.design.make_cell`, as the runner
    made it), and the run's params are that configuration's."""
    from benchmark.record.tracking import param_value

    if not isinstance(config, dict) or config.get("cell_id") != cell_id:
        got = config.get("cell_id") if isinstance(config, dict) else config
        raise InputError(f"{path}: field 'cell_id' is {got!r}; allowed: {cell_id!r} (its directory's name)")
    computed = _config_cell_id(path, config)
    if computed != cell_id:
        raise InputError(f"{path}: this configuration hashes to cell id {computed}, not {cell_id}: the "
                         "configuration or the cell id was edited")
    identity = {names.P_TASK: "task", names.P_TASK_VERSION: "task_version", names.P_METHOD: "method",
                names.P_METHOD_VERSION: "method_version", names.P_NUM_DEMOS: "num_demos", names.P_SEED: "seed",
                names.P_DATA_SEED: "data_seed", names.P_EVAL_SEED: "eval_seed", names.P_CELL_KIND: "kind"}
    expected = {param: param_value(config[key]) for param, key in identity.items()}
    if config["kind"] == names.CELL_KIND_AGENT:  # an agent's params carry its every hyperparameter
        expected |= {k: param_value(v) for k, v in config["config"].items()}
    for key, value in expected.items():
        if params.get(key) != value:
            raise InputError(f"{path.with_name(RUN_JSON)}: params.{key} is {params.get(key)!r}, but the cell's "
                             f"configuration ({path.name}) has {value!r}; the two were edited apart")


class _RecordedConfig:
    """Hyperparameters exactly as recorded, for `make_cell`: `identity()` leaves out, as the method's config
    does, the hyperparameters declared `added` that have their default (`baselines.config`); a method no
    longer registered hashes them all."""

    def __init__(self, method: str, values: dict[str, Any]):
        self.method, self.values = method, values

    def to_dict(self) -> dict[str, Any]:
        return self.values

    def identity(self) -> dict[str, Any]:
        from dataclasses import fields

        from baselines.registry import get_method

        try:
            cls = get_method(self.method).config_cls
        except InputError:
            return self.values
        defaults = cls().to_dict()
        added = {f.name for f in fields(cls) if f.metadata.get("added")}
        return {k: v for k, v in self.values.items() if not (k in added and k in defaults and v == defaults[k])}


def _config_cell_id(path: Path, config: dict[str, Any]) -> str:
    from types import SimpleNamespace

    from benchmark.study.design import POLICY_SHA256, make_cell, policy_cell
    from tasks.sources import DataRef

    try:
        kind, data = config["kind"], config["data"]
        task = SimpleNamespace(name=config["task"], version=config["task_version"])
        noise = (config.get("eval_noise", "none"), config.get("eval_noise_size", 0.0))
        episodes = config.get("eval_episodes", 0)  # absent: the task's own plan (and every cell before it)
        mujoco = config.get("mujoco", "")  # absent: the project's own MuJoCo
        if kind == names.CELL_KIND_POLICY:  # a policy from elsewhere: its factory's name, no method
            sha256 = (config.get("config") or {}).get(POLICY_SHA256, "")  # a file's policy: its file's hash
            return policy_cell(task, config["method"], config["eval_seed"], noise, episodes, mujoco,
                               sha256=sha256).cell_id
        if kind == names.CELL_KIND_AGENT:
            stages, hyper = (), _RecordedConfig(config["method"], dict(config["config"]))
        else:  # a stage's id hashes its key, which the method's code computes from the configuration
            from baselines.registry import get_method

            method = get_method(config["method"])
            stages, hyper = method.stages, method.config_cls.from_dict(config["config"])
        method = SimpleNamespace(name=config["method"], version=config["method_version"], stages=stages)
        return make_cell(kind, task, method, config["num_demos"], config["seed"], config["data_seed"],
                         config["eval_seed"], hyper, DataRef(**data) if data else None, noise, episodes,
                         mujoco).cell_id
    except Exception as exc:  # a field missing or of the wrong kind: this is no cell configuration
        raise InputError(f"{path}: not a cell configuration whose id can be checked ({type(exc).__name__}: "
                         f"{_one_line(exc)})") from None


def read_export(directory: Path, verify_digests: bool = True) -> tuple[dict[str, Any], list[_Cell], str]:
    """(manifest, cells, study file) of an export directory, every file validated (see the module
    docstring). `verify_digests=False` only for `sign_export`, which writes them anew."""
    directory = Path(directory)
    manifest_path = directory / MANIFEST
    manifest = _read_manifest(directory, versions=(VERSION,) if verify_digests else (1, VERSION))
    edited = set(_edited(directory, manifest))
    unchecked = {f"{CELLS_DIR}/{c}/{names.A_CELL_CONFIG}" for c in _without_config(directory, manifest)}
    tree = _tree(directory, manifest["cells"])
    if verify_digests:
        _verify_digests(directory, manifest, tree)
    present = sorted(p.name for p in (directory / CELLS_DIR).iterdir()) if (directory / CELLS_DIR).is_dir() else []
    if sorted(manifest["cells"]) != present:
        raise InputError(f"{manifest_path}: field 'cells' lists {len(manifest['cells'])} cells, "
                         f"{directory / CELLS_DIR} holds {len(present)}; the export is incomplete or was edited")
    cells = []
    for cell_id in sorted(manifest["cells"]):
        cell_dir = directory / CELLS_DIR / cell_id
        run = _check_run(cell_dir / RUN_JSON, _load_json(cell_dir / RUN_JSON), cell_id)
        artifacts = tuple(cell_dir / a for a in ARTIFACTS if (cell_dir / a).is_file())
        for path in artifacts:
            _check_artifact(path)
        config_path = cell_dir / names.A_CELL_CONFIG
        if config_path.is_file():
            _check_config(config_path, _load_json(config_path), cell_id, run["params"])
        elif verify_digests and f"{CELLS_DIR}/{cell_id}/{names.A_CELL_CONFIG}" not in edited | unchecked:
            # every cell run writes one: without it neither the id nor the params could be checked; only a
            # removal knowingly signed (`sign`, listed in `edited`) or a run exported without one (listed in
            # `without_config`) passes, and the import marks it
            raise InputError(f"{config_path}: missing (every cell's run writes it: its id and params are checked "
                             f"against it); the export is incomplete or was edited; {SIGN_HINT}")
        if (cell_dir / names.A_TRIALS_CSV).is_file():
            _check_trials(cell_dir / names.A_TRIALS_CSV, run["metrics"])
        elif names.M_N_TRIALS in run["metrics"]:
            raise InputError(f"{cell_dir / RUN_JSON}: the run has {names.M_N_TRIALS} but the cell has no "
                             f"{names.A_TRIALS_CSV}; the export is incomplete or was edited")
        cells.append(_Cell(cell_id, run, artifacts))
    manifest["invocations"] = _read_invocations(directory / INVOCATIONS)
    study_path = directory / names.A_STUDY_FILE
    return manifest, cells, _read_study_file(study_path, manifest["study"]) if study_path.is_file() else ""


def _read_study_file(path: Path, study: str) -> str:
    """The export's study file: TOML (parsed, never run) of the manifest's study. Its cells are expanded where
    a record is read (the report, `benchmark.study.design.recorded_study`), which imports nothing."""
    import tomllib

    from benchmark.study.design import MAX_STUDY_BYTES

    if path.stat().st_size > MAX_STUDY_BYTES:
        raise InputError(f"{path}: {path.stat().st_size} bytes; allowed: a study file of at most {MAX_STUDY_BYTES}")
    try:
        text = path.read_text()
        raw = tomllib.loads(text)
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise InputError(f"{path}: not a study file (not valid TOML: {_one_line(exc)})") from None
    if raw.get("name") != study:
        raise InputError(f"{path}: field 'name' is {raw.get('name')!r}; allowed: {study!r} (the manifest's study)")
    return text


def _read_manifest(directory: Path, versions: tuple[int, ...]) -> dict[str, Any]:
    """The manifest's own fields checked: format, version, a plain study name, plain unique cell ids."""
    path = directory / MANIFEST
    if path.is_symlink() or not path.is_file():
        raise InputError(f"{directory}: not an export directory (no {MANIFEST}{' but a link' * path.is_symlink()});"
                         " make one with `python -m benchmark export STUDY --out DIR`")
    manifest = _load_json(path)
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise InputError(f"{path}: field 'format' is {manifest.get('format') if isinstance(manifest, dict) else manifest!r}; "
                         f"allowed: {FORMAT!r}")
    if manifest.get("version") not in versions:
        why = (" (version 1 has no digests: re-export it, or sign it to import it marked as edited: `python -m "
               "benchmark sign DIR`)") if manifest.get("version") == 1 else ""
        raise InputError(f"{path}: field 'version' is {manifest.get('version')!r}; allowed: "
                         f"{', '.join(map(str, versions))}{why}")
    study, cell_ids = manifest.get("study"), manifest.get("cells")
    if not names.is_plain_name(study):
        raise InputError(f"{path}: field 'study' is {study!r}; allowed: a study name ({names.PLAIN_NAME_RULE})")
    if not isinstance(cell_ids, list) or not all(isinstance(c, str) for c in cell_ids):
        raise InputError(f"{path}: field 'cells' must be a list of cell ids")
    for cell_id in cell_ids:
        if not names.is_plain_name(cell_id):
            raise InputError(f"{path}: field 'cells' lists {cell_id!r}; allowed: cell ids ({names.PLAIN_NAME_RULE})")
    if len(set(cell_ids)) != len(cell_ids):
        raise InputError(f"{path}: field 'cells' lists a cell id twice")
    return manifest


def _read_invocations(path: Path) -> list[dict[str, float]]:
    """Each invocation's time metrics (an export without the file: none)."""
    if not path.is_file():
        return []
    data = _load_json(path)
    if not isinstance(data, list) or not all(isinstance(i, dict) and isinstance(i.get("metrics"), dict) for i in data):
        raise InputError(f"{path}: must be a list of objects, each with a 'metrics' object")
    return [{k: _metric(path, k, v) for k, v in i["metrics"].items() if _is_time(k)} for i in data]


def import_record(directory: Path, tracking_uri: str) -> ImportSummary:
    """Import an export directory into the store at `tracking_uri` (see the module docstring). However the
    writing ends (a full disk, any error), no run it opened is left RUNNING: they are closed as FAILED (a
    cell without its status tag counts as not imported, and the next import writes it again)."""
    from benchmark.execution.disk import Reserve
    from benchmark.record.tracking import StoreLock, StudyRecord, sqlite_path

    manifest, cells, study_file = read_export(directory)  # everything checked before the first write
    study = manifest["study"]
    edited = _edited(directory, manifest)
    marks = {T_IMPORTED_EDITED: _edited_tag(edited)} if edited else {}
    db = sqlite_path(tracking_uri)
    # As the runner does: the embedded store's lock says nobody else is alive; a reserve beside it makes
    # room to close the runs if the disk fills
    with StoreLock(tracking_uri), Reserve(db.parent if db else None) as reserve:
        record = StudyRecord(tracking_uri, study, exclusive=db is not None)
        record.close_stale_runs()  # an import or run killed before it could close its own
        finished = record.finished_cells()
        todo = [c for c in cells if c.cell_id not in finished]
        skipped = [c.cell_id for c in cells if c.cell_id in finished]
        if todo:
            parent = record.client.create_run(
                record.experiment_id, run_name=f"{study} import",
                start_time=max(c.run["end_time"] for c in todo),
                tags={names.RUN_KIND: names.RUN_KIND_PARENT, names.T_STUDY: study,
                      T_IMPORTED_FROM: str(Path(directory).resolve()), **marks})
            try:
                _write_import(record, parent.info.run_id, manifest, todo, skipped, study_file, marks,
                              set(_without_config(directory, manifest)))
            except BaseException as exc:
                reserve.release()
                _close_failed_import(record, parent.info.run_id, exc, db.parent if db else Path("."))
                raise
    return ImportSummary(study, [c.cell_id for c in todo if c.cell_id not in skipped], skipped, manifest["sha256"],
                         tuple(edited))


def _write_import(record: Any, parent_run_id: str, manifest: dict[str, Any], todo: list[_Cell], skipped: list[str],
                  study_file: str, marks: dict[str, str], unchecked: set[str]) -> None:
    if study_file:
        record.client.log_text(parent_run_id, study_file, names.A_STUDY_FILE)
    times: dict[str, float] = {}  # the exported invocations' times, summed (benchmark.record.timing reads them)
    for invocation in manifest["invocations"]:
        for key, value in invocation.items():
            times[key] = times.get(key, 0.0) + value
    for key, value in sorted(times.items()):
        record.client.log_metric(parent_run_id, key, value)
    for cell in todo:
        if record.cell_finished(cell.cell_id):  # a driver on a shared server finished it meanwhile
            skipped.append(cell.cell_id)
            continue
        without = {T_IMPORTED_UNCHECKED: f"exported without {names.A_CELL_CONFIG}: its id and params were not "
                                         "checked"} if cell.cell_id in unchecked else {}
        _write_cell(record, parent_run_id, cell, marks | without)
    record.client.set_terminated(parent_run_id, "FINISHED", end_time=max(c.run["end_time"] for c in todo))


def _close_failed_import(record: Any, parent_run_id: str, exc: BaseException, where: Path) -> None:
    """Close an import cut short: its cell runs without their status tag, and its parent, as FAILED. A full
    disk that leaves not even room for that is one DiskFull line (the next import or run closes them)."""
    from benchmark.execution.disk import DiskFull, free_space, is_disk_full

    try:
        record.close_invocation(parent_run_id, failed=True)
    except Exception as close_exc:
        if is_disk_full(exc) or is_disk_full(close_exc):
            raise DiskFull(f"disk full during the import ({where}: {free_space(where)}), and its runs could not "
                           f"be closed: the next import or run closes them; free space and import again") from None
        raise


def _edited(directory: Path, manifest: dict[str, Any]) -> list[str]:
    edited = manifest.get("edited", [])
    if not isinstance(edited, list) or not all(isinstance(e, str) for e in edited):
        raise InputError(f"{Path(directory) / MANIFEST}: field 'edited' must be a list of file names")
    return edited


def _without_config(directory: Path, manifest: dict[str, Any]) -> list[str]:
    listed = manifest.get(WITHOUT_CONFIG, [])
    if not isinstance(listed, list) or not set(listed) <= set(manifest["cells"]):
        raise InputError(f"{Path(directory) / MANIFEST}: field {WITHOUT_CONFIG!r} must list cell ids of field 'cells'")
    return listed


def _edited_tag(edited: list[str], limit: int = 4000) -> str:
    """The tag's value: the files edited (MLflow caps a tag's length; the count is always whole)."""
    text = f"{len(edited)} file(s) edited after export and signed again: {', '.join(edited)}"
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _write_cell(record: Any, parent_run_id: str, cell: _Cell, marks: dict[str, str]) -> None:
    """One cell run as the runner writes it: everything, then the status tag last. `marks`: tags an
    import adds (an edited export's)."""
    from mlflow.entities import Metric, Param, RunTag

    run, client = cell.run, record.client
    tags = {**{k: v for k, v in run["tags"].items() if k != names.T_STATUS}, **marks}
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
