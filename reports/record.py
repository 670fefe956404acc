"""Read a study's MLflow record into pandas frames (the only input of the figures and the PDF).

Only cell runs tagged finished count, one per cell (`benchmark.record.tracking.newest_finished`: the runner's
rule). The store is read through benchmark.record.tracking's reader (`StudyRecord`, `search_runs`,
`artifact_bytes`), the same code as the runner's and the export's. Everything is sorted by cell id, so the
same record always gives the same frames in the same order (and the report the same bytes).
"""

from __future__ import annotations

import io
import json
import math
from dataclasses import dataclass, field
from datetime import UTC, datetime
from functools import cached_property

import numpy as np
import pandas as pd

from benchmark import names
from benchmark.record.tracking import (
    StudyRecord,
    artifact_bytes,
    newest_finished,
    open_study,
    search_runs,
    study_file_cells,
)
from benchmark.stats.scores import SCORE_KINDS, SUCCESS, ScoreKind, get_score_kind
from tasks.errors import InputError

# Params that are integers or floats in the record (MLflow stores every param as a string).
INT_PARAMS = (names.P_TASK_VERSION, names.P_METHOD_VERSION, names.P_NUM_DEMOS, names.P_SEED,
              names.P_DATA_SEED, names.P_EVAL_SEED)
# Params that identify an agent's cell but are not hyperparameters of its method.
NON_HYPER_PARAMS = set(names.CELL_PARAMS)
TRIAL_COLUMNS = ("ic", "trial", "success", "steps", "return")  # success or return: NaN where a task has none


def hyperparameter_kinds() -> dict[str, type]:
    """Every registered method's hyperparameters (plugins' too) and their types, from the config classes: a
    float one is read back as a float (MLflow keeps every param as text), the others as their text."""
    import dataclasses
    import typing

    from baselines.registry import METHODS

    kinds: dict[str, type] = {}
    for method in METHODS.values():
        hints = typing.get_type_hints(method.config_cls)
        for f in dataclasses.fields(method.config_cls):
            kinds.setdefault(f.name, float if hints[f.name] is float else str)
    return kinds


def _param_value(key: str, value: str | None, floats: frozenset[str]) -> object:
    if value is None or value == "":
        return math.nan if key in INT_PARAMS or key in floats else ""
    if key in INT_PARAMS:
        return int(value)
    if key in floats:
        return float(value)  # float("inf"): an unconstrained Lipschitz constraint, say
    return value


def study_reference(study_text: str) -> str:
    """The study file's `reference` (the method every other is compared with; default BC)."""
    import tomllib

    from benchmark.study.analysis import DEFAULT_REFERENCE

    try:
        value = tomllib.loads(study_text).get("reference", DEFAULT_REFERENCE) if study_text else DEFAULT_REFERENCE
    except tomllib.TOMLDecodeError:
        return DEFAULT_REFERENCE
    return value if isinstance(value, str) else DEFAULT_REFERENCE


@dataclass
class Record:
    """A study's finished cells, their trials, and where their artifacts live."""

    study: str
    tracking_uri: str
    experiment_id: str
    cells: pd.DataFrame  # one row per finished cell run, sorted by cell_id
    trials: pd.DataFrame  # cell_id, ic, trial, success, steps (evaluated cells: agents and policies)
    hyperparameters: tuple[str, ...]  # the hyperparameter params present in the record
    provenance: dict[str, list[str]]  # git commits, package versions, machines (distinct, sorted)
    newest_time_ms: int  # end time of the newest finished cell run
    study_file: str = ""  # the study file as last run (the newest parent run's artifact), if recorded
    incomplete: tuple[str, ...] = ()  # why the record may not hold the whole study (empty: it does)
    _client: object = field(repr=False, default=None)
    _diagnostics: dict[str, dict[str, np.ndarray] | None] = field(repr=False, default_factory=dict)
    _pivots: dict[str, dict[str, np.ndarray]] = field(repr=False, default_factory=dict)  # trial column -> per cell

    @cached_property
    def reference(self) -> str:
        """The study's reference method (the study file's `reference`, default BC): what the tables compare with."""
        return study_reference(self.study_file)

    @cached_property
    def agents(self) -> pd.DataFrame:
        """The evaluated agents (cell_kind agent), sorted by task, method, config, demos, seed."""
        agents = self.cells[self.cells[names.P_CELL_KIND] == "agent"]
        return agents.sort_values([names.P_TASK, "method_order", "config", names.P_NUM_DEMOS, names.P_SEED,
                                   names.T_CELL_ID], kind="stable")

    @cached_property
    def policies(self) -> pd.DataFrame:
        """The evaluated policies from elsewhere (cell_kind policy: a study's `policies`), by task and name."""
        policies = self.cells[self.cells[names.P_CELL_KIND] == names.CELL_KIND_POLICY]
        return policies.sort_values([names.P_TASK, names.P_METHOD, names.T_CELL_ID], kind="stable")

    def evaluated_tasks(self) -> list[str]:
        """The tasks with an evaluated agent or policy, sorted."""
        return sorted(set(self.agents[names.P_TASK]) | set(self.policies[names.P_TASK]))

    @cached_property
    def _rows(self) -> pd.DataFrame:
        return self.cells.set_index(names.T_CELL_ID)

    def cell(self, cell_id: str) -> pd.Series:
        """The record's row of one cell."""
        return self._rows.loc[cell_id]

    def seed_of(self, cell_id: str) -> int:
        return int(self._rows.at[cell_id, names.P_SEED])

    def diagnostics(self, cell_id: str) -> dict[str, np.ndarray] | None:
        """The cell's ccil_diagnostics.npz arrays, or None if it has none."""
        if cell_id not in self._diagnostics:
            run_id = self._rows.at[cell_id, "run_id"]
            data = artifact_bytes(self._client, run_id, names.A_DIAGNOSTICS)
            self._diagnostics[cell_id] = None if data is None else dict(np.load(io.BytesIO(data)))
        return self._diagnostics[cell_id]

    def _pivot(self, values: str) -> dict[str, np.ndarray]:
        return {cell_id: rows.pivot(index="ic", columns="trial", values=values).sort_index()
                .sort_index(axis=1).to_numpy(dtype=float)
                for cell_id, rows in self.trials.groupby(names.T_CELL_ID, sort=True)}

    def _column(self, column: str) -> dict[str, np.ndarray]:
        if column not in self._pivots:
            self._pivots[column] = self._pivot(column)
        return self._pivots[column]

    def outcomes(self, cell_id: str) -> np.ndarray:
        """The cell's trial outcomes as [initial conditions, trials] of 0/1, by ic then trial (NaN where the
        task's env reports no success)."""
        return self._column("success")[cell_id]

    def returns(self, cell_id: str) -> np.ndarray:
        """The cell's episode returns as [initial conditions (episodes), trials] (NaN where not recorded)."""
        return self._column("return")[cell_id]

    def trial_scores(self, cell_id: str, kind: ScoreKind) -> np.ndarray:
        """The cell's trial scores of `kind` (its trial column) as [initial conditions, trials]."""
        return self._column(kind.column)[cell_id]

    @cached_property
    def _score_kinds(self) -> dict[str, str]:
        # A task's kind is the one whose own trial column its rows fill; success's column (the default kind) is
        # there for every task whose env reports success, so it decides only where no other kind's is filled.
        default = SCORE_KINDS.load(SUCCESS.name)
        tasks = self.cells.set_index(names.T_CELL_ID)[names.P_TASK]
        kinds: dict[str, str] = {}
        for kind in SCORE_KINDS.values():
            if kind.column == default.column or kind.column not in self.trials:
                continue
            filled = self.trials.groupby(names.T_CELL_ID)[kind.column].apply(lambda r: bool(r.notna().any()))
            for cell_id, has in filled.items():
                if has:
                    kinds.setdefault(tasks[cell_id], kind.name)
        return {t: kinds.get(t, default.name) for t in self.cells[names.P_TASK].unique()}

    def score_kind(self, task: str) -> str:
        """The name of the kind the task's agents were scored by (benchmark.stats.scores): "return" where their
        trial rows have a return, else "success"."""
        return self._score_kinds.get(task, SUCCESS.name)

    def scores(self, task: str) -> ScoreKind:
        """The score kind of the task's agents (`score_kind`'s object)."""
        return get_score_kind(self.score_kind(task))


def _method_metrics() -> list[str]:
    """Every registered method's own metric names (its declaration's `metrics`)."""
    from baselines.registry import METHODS

    return list(dict.fromkeys(m for method in METHODS.values() for m in method.metrics))


def method_order(method: str) -> int:
    """A method's place in the registry's order (BC first, the reference); unknown methods last."""
    from baselines.registry import method_names  # the registry's order: BC first, the reference

    order = method_names()
    return order.index(method) if method in order else len(order)


def config_label(row: pd.Series, varying: tuple[str, ...]) -> str:
    """A short name for an agent's hyperparameters, e.g. 'ccil K=inf q=0.8': only what varies, and of that not
    a setting at the default that means it is not made (`MethodConfig.added_defaults`: 'train_epochs=0' is
    no schedule in epochs, the reader needs only the other config's 'train_epochs=200'), nor one the config
    does not read (`MethodConfig.unused`: NoiseBC's sigma under noise_from=task)."""
    from baselines.registry import METHODS

    method = str(row[names.P_METHOD])
    unused = METHODS[method].config_cls.unused(row.to_dict()) if method in METHODS else frozenset()
    short = short_names(method)
    parts = [method]
    for key in varying:
        value = row[key]
        if key in unused or is_unset(method, key, value):
            continue
        if isinstance(value, float):
            if math.isnan(value):
                continue
            value = "inf" if math.isinf(value) else f"{value:g}"
        if value == "":
            continue
        parts.append(f"{short.get(key, key)}={value}")
    return " ".join(parts)


def is_unset(method: str, key: str, value: object) -> bool:
    """Whether `value` (a config's, or a param read back: number, text or NaN) of the method's hyperparameter
    `key` is its added default, the setting not made (`MethodConfig.added_defaults`)."""
    from baselines.registry import METHODS

    defaults = METHODS[method].config_cls.added_defaults() if method in METHODS else {}
    if key not in defaults:
        return False
    try:
        return bool(value == defaults[key]) or float(value) == float(defaults[key])  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return False


def short_names(method: str) -> dict[str, str]:
    """The method's hyperparameters with a short name in labels (`hp(..., short="K")`), in the order of its
    `summary` (what tells its cells apart), then of its fields."""
    import dataclasses

    from baselines.registry import METHODS

    if method not in METHODS:
        return {}
    declared = METHODS[method]
    fields = {f.name: f.metadata["short"] for f in dataclasses.fields(declared.config_cls) if f.metadata.get("short")}
    first = [k for k in declared.summary if k in fields]
    return {k: fields[k] for k in [*first, *(k for k in fields if k not in first)]}


def _add_config_columns(cells: pd.DataFrame, hyper: tuple[str, ...]) -> pd.DataFrame:
    """`config`: the method's hyperparameters that vary among its agents (seed and size excluded); those with a
    short name first (`short_names`), the rest alphabetically."""
    cells = cells.copy()
    cells["method_order"] = cells[names.P_METHOD].map(method_order)
    labels = pd.Series("", index=cells.index, dtype=object)
    for method, group in cells.groupby(names.P_METHOD, sort=True):
        first = [k for k in short_names(str(method)) if k in hyper]
        ordered = first + [k for k in hyper if k not in first]
        agents = group[group[names.P_CELL_KIND] == "agent"]
        varying = tuple(k for k in ordered if _varies(agents[k]))
        for index, row in group.iterrows():
            labels[index] = config_label(row, varying)
    cells["config"] = labels
    return cells


def _varies(values: pd.Series) -> bool:
    """Whether a setting takes more than one value among the agents that record it: a cell made before the
    setting existed (an imported older record: '' or NaN) was made at what its default now gives."""
    recorded = values.dropna().astype(str)
    return recorded[recorded != ""].nunique() > 1


def load_record(study: str, tracking_uri: str) -> Record:
    """The study's record; InputError for an unknown study or one without finished cell runs."""
    record = open_study(tracking_uri, study)  # mlflow (about 2 s) loads here, when a record is read
    client = record.client
    by_cell = newest_finished(search_runs(client, record.experiment_id,
                                          f"tags.`{names.RUN_KIND}` = '{names.RUN_KIND_CELL}' and "
                                          f"tags.`{names.T_STATUS}` = '{names.STATUS_FINISHED}'"))
    if not by_cell:
        raise InputError(f"experiment {study!r} at {tracking_uri} has no finished cell runs: "
                         f"run `python -m benchmark run {study}` first")
    hyper = sorted({k for run in by_cell.values() for k in run.data.params} - NON_HYPER_PARAMS)
    kinds = hyperparameter_kinds()
    floats = frozenset(k for k, kind in kinds.items() if kind is float)
    rows = []
    for cell_id in sorted(by_cell):
        run = by_cell[cell_id]
        row = {"run_id": run.info.run_id, names.T_CELL_ID: cell_id,
               names.T_PAIRED_BC_CELL_ID: run.data.tags.get(names.T_PAIRED_BC_CELL_ID, ""),
               # the study's experiments the cell belongs to (one run may serve several)
               "experiments": tuple(sorted(e for e in run.data.tags.get(names.T_EXPERIMENTS, "").split(",") if e)),
               names.T_ANALYSIS: run.data.tags.get(names.T_ANALYSIS, ""),  # the [analysis] it was run under
               names.T_PLATFORM: run.data.tags.get(names.T_PLATFORM, ""),  # where it ran (a pair within one?)
               "end_time": int(run.info.end_time or run.info.start_time or 0)}
        for key in (*names.CELL_PARAMS, *hyper):
            row[key] = _param_value(key, run.data.params.get(key), floats)
        for key, value in run.data.metrics.items():
            row[key] = float(value)
        for key in (names.T_GIT_COMMIT, names.T_PACKAGE_VERSIONS, names.T_MACHINE, names.T_NUMERICS):
            row[key] = run.data.tags.get(key, "")
        rows.append(row)
    cells = _add_config_columns(pd.DataFrame(rows), tuple(hyper))
    # Columns the figures read exist even when no cell of this study has them (e.g. no CCIL at all): every
    # registered method's hyperparameters (NaN or "" by their type) and metrics.
    for column in (*names.EVAL_METRICS, *names.RETURN_METRICS, *names.CURVE_METRICS, *_method_metrics()):
        if column not in cells:
            cells[column] = math.nan
    for column, kind in kinds.items():
        if column not in cells:
            cells[column] = math.nan if kind is float else ""

    trials = []
    evaluated = cells[cells[names.P_CELL_KIND].isin((names.CELL_KIND_AGENT, names.CELL_KIND_POLICY))]
    for row in evaluated.itertuples():
        data = artifact_bytes(client, row.run_id, names.A_TRIALS_CSV)
        if data is None:
            raise InputError(f"cell {getattr(row, names.T_CELL_ID)} of study {study!r} is finished but "
                             f"has no {names.A_TRIALS_CSV} artifact")
        frame = pd.read_csv(io.BytesIO(data))
        for column in ("success", "return"):  # a task scored by return may report no success, and v.v.
            if column not in frame:
                frame[column] = math.nan
        frame["success"] = _as_success(frame["success"])
        frame.insert(0, names.T_CELL_ID, getattr(row, names.T_CELL_ID))
        trials.append(frame[[names.T_CELL_ID, *TRIAL_COLUMNS]])
    trials_frame = (pd.concat(trials, ignore_index=True) if trials
                    else pd.DataFrame(columns=[names.T_CELL_ID, *TRIAL_COLUMNS]))

    provenance = {
        "git commit": sorted(set(cells[names.T_GIT_COMMIT]) - {""}),
        "machine": sorted(set(cells[names.T_MACHINE]) - {""}),
        "numerics": sorted({_format_numerics(v) for v in cells[names.T_NUMERICS]} - {""}),
        "package versions": sorted({_format_versions(v) for v in cells[names.T_PACKAGE_VERSIONS]} - {""}),
    }
    study_file = record.study_file()
    return Record(study=study, tracking_uri=tracking_uri, experiment_id=record.experiment_id,
                  cells=cells, trials=trials_frame, hyperparameters=tuple(hyper), provenance=provenance,
                  newest_time_ms=int(cells["end_time"].max()),
                  study_file=study_file, incomplete=_incomplete(record, by_cell, study_file), _client=client)


def _incomplete(record: StudyRecord, by_cell: dict[str, object], study_file: str) -> tuple[str, ...]:
    """What the first page must say when the record is not the whole study: invocations not closed (still
    running, or killed before closing), and cells of the study file as last run that are not finished (by
    experiment), counted by expanding that file, else by the runner's count on the newest invocation."""
    finished = set(by_cell)
    parents = record.invocations()  # oldest first
    running = [r for r in parents if r.info.status == "RUNNING"]
    lines = []
    if running:
        started = datetime.fromtimestamp((running[-1].info.start_time or 0) / 1000, tz=UTC).strftime("%Y-%m-%d %H:%M UTC")
        newest = f"started {started}, parent run {running[-1].info.run_id}"
        what = (f"An invocation ({newest}) has not ended" if len(running) == 1
                else f"{len(running)} invocations have not ended (the newest {newest})")
        lines.append(f"{what}: still running, or killed before it could close its run. Cells not finished yet "
                     "are missing here.")
    failed = {r.data.tags.get(names.T_CELL_ID) for r in record.cell_runs()
              if r.data.tags.get(names.T_STATUS) == names.STATUS_FAILED} - finished - {None}
    expected = study_file_cells(study_file, by_cell)
    if expected is not None:
        missing = [c for c in expected if c.cell_id not in finished]
        if missing:
            n_failed = sum(1 for c in missing if c.cell_id in failed)
            lines.append(_only(len(expected) - len(missing), len(expected), n_failed))
            lines.append(_experiments_line(expected, finished, by_cell))
        return tuple(lines)
    newest = parents[-1] if parents else None
    try:
        study_cells = int(newest.data.params.get("n_cells", 0)) if newest is not None else 0
    except ValueError:
        study_cells = 0
    if study_cells > len(finished):
        lines.append(_only(len(finished), study_cells, len(failed)))
    return tuple(lines)


def _only(done: int, total: int, failed: int) -> str:
    return (f"Only {done} of the {total} cells of the study file as last run are finished ({failed} failed, "
            f"{total - done - failed} not run yet or interrupted): every table and figure covers the finished "
            "cells only.")


LISTED_EXPERIMENTS = 30  # incomplete experiments named on the first page; the rest counted


def _experiments_line(expected: list, finished: set[str], by_cell: dict[str, object]) -> str:
    """Which experiments are incomplete, 'name done/all' each, and the finished cells of those experiments
    that the expansion does not know (recorded under other task or method versions than this checkout's)."""
    ids = {c.cell_id for c in expected}
    parts, stray = [], set()
    for experiment in dict.fromkeys(e for c in expected for e in c.experiments):
        cells = [c for c in expected if experiment in c.experiments]
        done = sum(1 for c in cells if c.cell_id in finished)
        if done < len(cells):
            parts.append(f"{experiment} {done}/{len(cells)}")
            stray |= {cell_id for cell_id, run in by_cell.items() if cell_id not in ids and experiment in
                      run.data.tags.get(names.T_EXPERIMENTS, "").split(",")}
    if len(parts) > LISTED_EXPERIMENTS:  # the first page must hold them (a text page that overflows is refused)
        parts = [*parts[:LISTED_EXPERIMENTS], f"and {len(parts) - LISTED_EXPERIMENTS} more"]
    note = (f" ({len(stray)} finished cells of these experiments do not match the study file as this checkout expands it, "
            "e.g. recorded under another task or method version: not counted)") if stray else ""
    return f"Incomplete experiments (finished/all cells): {', '.join(parts)}{note}."


def _as_success(column: pd.Series) -> pd.Series:
    """0/1 from the CSV's success column, whether written as True/False or as 1/0; NaN stays NaN (an env
    that reports no success)."""
    if column.isna().all():
        return column.astype(float)
    if column.dtype == object:
        return column.astype(str).str.strip().str.lower().map({"true": 1, "false": 0, "1": 1, "0": 0}).astype(int)
    return column.astype(int)


def _format_numerics(text: str) -> str:
    """One line of a worker's numeric settings (the `numerics` tag), as the record page shows it."""
    try:
        n = json.loads(text) if text else {}
    except ValueError:
        return ""
    if not n:
        return ""
    return (f"{n.get('platform', '?')}: {n.get('cpu', '?')} ({n.get('cpu_flags', '')}), torch kernels "
            f"{n.get('torch_cpu_capability', '?')}, {n.get('blas', '?')} CNR {n.get('mkl_cbwr', '?')}, "
            f"{n.get('torch_threads', '?')} torch thread(s)")


def _format_versions(value: str) -> str:
    """'{"torch": "2.13.0", ...}' as 'torch 2.13.0, ...' (sorted); other strings unchanged."""
    try:
        versions = json.loads(value)
    except (TypeError, ValueError):
        return value
    if not isinstance(versions, dict):
        return value
    return ", ".join(f"{k} {versions[k]}" for k in sorted(versions))
