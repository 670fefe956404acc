"""The report reads the record through the runner's reader: the same finished run per cell, the same paths."""

from __future__ import annotations

import re
from pathlib import Path

import pandas as pd
import pytest
from synthetic_study import START_MS, write_study

from benchmark import names
from benchmark.record.tracking import StudyRecord
from reports.record import load_record
from tasks.errors import InputError


def test_report_and_runner_agree_which_finished_run_of_a_cell_counts(tmp_path: Path) -> None:
    """Two finished runs of one cell (an import beside a resumed run): the newest by end time counts, for
    the report's reader and for the runner's record (and so the export) alike."""
    from mlflow.tracking import MlflowClient

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    cells = [{"task": "GraspCube", "method": "bc", "num_demos": 20, "seed": 0, "cell_kind": "agent"}]
    write_study(uri, tmp_path / "artifacts", "twice", cells=cells, diagnostics=False)
    client = MlflowClient(tracking_uri=uri)
    record = StudyRecord(uri, "twice", create=False)
    (first,) = record.finished_cells().values()
    cell_id = first.data.tags[names.T_CELL_ID]
    # a later run of the same cell: started and ended after the first, every trial a success
    later = client.create_run(record.experiment_id, start_time=START_MS + 3_600_000, tags=first.data.tags)
    for key, value in first.data.params.items():
        client.log_param(later.info.run_id, key, value)
    trials = pd.DataFrame({"ic": range(48), "trial": 0, "success": 1, "steps": 10})
    trials.to_csv(tmp_path / names.A_TRIALS_CSV, index=False)
    client.log_artifact(later.info.run_id, str(tmp_path / names.A_TRIALS_CSV))
    client.log_metric(later.info.run_id, names.M_N_SUCCESS, 48)
    client.set_terminated(later.info.run_id, end_time=START_MS + 3_700_000)

    runner_run = StudyRecord(uri, "twice", create=False).finished_cells()[cell_id]
    report = load_record("twice", uri)
    assert runner_run.info.run_id == later.info.run_id
    assert report.cell(cell_id)["run_id"] == later.info.run_id
    assert report.outcomes(cell_id).sum() == 48


def test_a_relative_sqlite_uri_is_read_from_the_working_folder(tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(InputError, match=re.escape(f"no MLflow store at {tmp_path.resolve() / 'sub' / 'mlflow.db'} ")):
        load_record("any", "sqlite:///sub/mlflow.db")


def test_a_config_label_leaves_out_a_setting_not_made_and_keeps_every_swept_value() -> None:
    """locomotion_authors: BC with train_steps (train_epochs at its added default 0, i.e. not set) beside BC with
    train_epochs = 200. The first is 'bc', not 'bc train_epochs=0' (no schedule in epochs); a hyperparameter that
    is not an added one keeps every value, its default too (a sweep's q=0.85)."""
    from reports.record import _add_config_columns

    cells = pd.DataFrame([
        {names.P_METHOD: "bc", names.P_CELL_KIND: "agent", "train_epochs": 0, "quantile": float("nan")},
        {names.P_METHOD: "bc", names.P_CELL_KIND: "agent", "train_epochs": 200, "quantile": float("nan")},
        {names.P_METHOD: "ccil", names.P_CELL_KIND: "agent", "train_epochs": 0, "quantile": 0.85},
        {names.P_METHOD: "ccil", names.P_CELL_KIND: "agent", "train_epochs": 0, "quantile": 0.2}])
    labels = _add_config_columns(cells, ("train_epochs", "quantile"))["config"].tolist()
    assert labels == ["bc", "bc train_epochs=200", "ccil q=0.85", "ccil q=0.2"]


def test_a_config_label_leaves_out_a_hyperparameter_the_config_does_not_read() -> None:
    """calibration: NoiseBC at sigma 0.03 / 0.1 and with the task's own noise (noise_from = task, where noise_std
    is not read). The last is 'noise_bc noise_from=task', not 'noise_bc sigma=0.1 noise_from=task'."""
    from reports.record import _add_config_columns

    cells = pd.DataFrame([
        {names.P_METHOD: "noise_bc", names.P_CELL_KIND: "agent", "noise_std": 0.03, "noise_from": "noise_std"},
        {names.P_METHOD: "noise_bc", names.P_CELL_KIND: "agent", "noise_std": 0.1, "noise_from": "noise_std"},
        {names.P_METHOD: "noise_bc", names.P_CELL_KIND: "agent", "noise_std": 0.1, "noise_from": "task"}])
    labels = _add_config_columns(cells, ("noise_std", "noise_from"))["config"].tolist()
    assert labels == ["noise_bc sigma=0.03", "noise_bc sigma=0.1", "noise_bc noise_from=task"]


def test_a_setting_only_newer_cells_record_does_not_vary() -> None:
    """paper_converged holds record 2's cells, made before `eval_noise` and `normalize_with_labels` were
    recorded: beside cells that record them at one value, they are not a difference between configs (the
    labels were 'ccil K=27 q=0.85 eval_noise=none eval_noise_size=0.0 normalize_with_labels=False ...': the
    record reads a param a cell lacks as '')."""
    from reports.record import _add_config_columns

    nan = float("nan")
    cells = pd.DataFrame([
        {names.P_METHOD: "ccil", names.P_CELL_KIND: "agent", "eval_noise": "", "normalize_with_labels": "",
         "train_steps": 3000},
        {names.P_METHOD: "ccil", names.P_CELL_KIND: "agent", "eval_noise": "none", "normalize_with_labels": False,
         "train_steps": 10000},
        {names.P_METHOD: "ccil", names.P_CELL_KIND: "agent", "eval_noise": "none", "normalize_with_labels": nan,
         "train_steps": 10000},
        {names.P_METHOD: "bc", names.P_CELL_KIND: "agent", "eval_noise": "none", "normalize_with_labels": nan,
         "train_steps": 3000},
        {names.P_METHOD: "bc", names.P_CELL_KIND: "agent", "eval_noise": "mix", "normalize_with_labels": nan,
         "train_steps": 3000}])
    labels = _add_config_columns(cells, ("eval_noise", "normalize_with_labels", "train_steps"))["config"].tolist()
    assert labels == ["ccil train_steps=3000", "ccil train_steps=10000", "ccil train_steps=10000",
                      "bc eval_noise=none", "bc eval_noise=mix"]
