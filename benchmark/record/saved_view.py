"""The study's saved view in MLflow's UI: the agents' comparison `ui` opens, on any tracking server.

MLflow (3.18) keeps a saved view as an experiment tag `mlflow.sharedViewState.<id>`: a JSON envelope (name,
createdAt, updatedAt, state), the state being the runs page's search facets and UI state as its own "Save
view" button writes them. The runs page opens one from `?viewStateShareKey=<id>` and lists it under
"Views". This view:

- lists the agent cell runs, flat: MLflow nests child runs under their parent only while the table is
  sorted by start time, and this one is sorted by the `ccil_bench.order` tag of each cell run (task, data
  size, method: the reference first, then the study's order, seed, run name; see `order_key`);
- shows the columns of a comparison: task, method, data size, seed, successes, success rate and its
  Wilson interval, or mean return and its interval (MLflow shows only the columns whose metric exists);
- in its chart mode (`compareRunsMode=CHART`, the runs page's chart toggle) plots success rate and mean
  return against data size (a scatter of every run, and method -> size -> score parallel coordinates),
  then the training-loss curves (the `train_loss/` step metrics, one chart per training loop). Charts of
  a metric no run has are hidden (MLflow's "hide empty charts").

MLflow 3.18 chooses between its GenAI and its model-training pages by the URL's `workflowType` (else the
browser's last choice, GenAI at first), not by the experiment's `mlflow.experimentKind` tag (still set, for
the MLflow versions that read it): `page` puts `workflowType=machine_learning` in the address.
"""

from __future__ import annotations

import json
import time
import urllib.parse
from collections.abc import Mapping, Sequence
from typing import Any

from benchmark import names

VIEW_NAME = "ccil-bench: compare agents"
_SCORE_METRICS = (names.M_SUCCESS_RATE, names.M_MEAN_RETURN)
_COLUMNS = (
    *(f"params.`{p}`" for p in (names.P_TASK, names.P_METHOD, names.P_NUM_DEMOS, names.P_SEED)),
    *(f"metrics.`{m}`" for m in (names.M_N_SUCCESS, names.M_SUCCESS_RATE, names.M_CI_LOW, names.M_CI_HIGH,
                                 names.M_MEAN_RETURN, names.M_RETURN_CI_LOW, names.M_RETURN_CI_HIGH)),
)
_RUN_NAME_COLUMN = "attributes.`Run Name`"
# Chart sections, in this order: the comparison, the loss curves (MLflow files a metric "a/b" under the
# section "a"), then every other metric's chart (MLflow's own section, folded).
_SECTIONS = (("compare", "Score against data size", True),
             ("train_loss", names.M_TRAIN_LOSS_PREFIX.rstrip("/"), True),
             ("other", "Model metrics", False))


def method_order(study_text: str) -> tuple[str, ...]:
    """The study file's methods in the view's order: its reference first (BC unless it names another), then
    the others as its experiments list them (() for a file that does not parse: every method ranks alike)."""
    import tomllib

    try:
        raw = tomllib.loads(study_text)
    except tomllib.TOMLDecodeError:
        return ()
    reference = raw.get("reference", "bc")
    listed = [m for e in raw.get("experiment", []) if isinstance(e, dict) for m in e.get("methods", [])
              if isinstance(m, str)]
    return tuple(dict.fromkeys([reference if isinstance(reference, str) else "bc", *listed]))


def order_key(params: Mapping[str, str], run_name: str, methods: Sequence[str] = ()) -> str:
    """A cell run's place in the view: task, data size, method (by its place in `methods`, the study's
    `method_order`; one not in it after them, alphabetically), seed, then its run name (hyperparameter
    variants side by side), as one string whose text order is that order (numbers zero-padded)."""
    def number(value: str | None, width: int) -> str:
        return value.zfill(width) if value and value.isdigit() else (value or "")

    method = params.get(names.P_METHOD, "")
    rank = methods.index(method) if method in methods else len(methods)
    return " ".join([params.get(names.P_TASK, ""), number(params.get(names.P_NUM_DEMOS), 6), f"{rank:03d}", method,
                     number(params.get(names.P_SEED), 6), run_name])


def state() -> dict[str, Any]:
    """The view's state: MLflow's search facets and UI state fields (those left out keep their defaults)."""
    charts = []
    for metric in _SCORE_METRICS:
        charts.append({**_card("SCATTER", f"{metric}-vs-size", "compare"),
                       "xaxis": {"key": names.P_NUM_DEMOS, "type": "PARAM"},
                       "yaxis": {"key": metric, "type": "METRIC"}})
        charts.append({**_card("PARALLEL", f"{metric}-parallel", "compare"),
                       "selectedParams": [names.P_METHOD, names.P_NUM_DEMOS], "selectedMetrics": [metric],
                       "showAllRuns": True})
    return {
        "searchFilter": f"tags.`{names.RUN_KIND}` = '{names.RUN_KIND_CELL}' and "
                        f"params.`{names.P_CELL_KIND}` = '{names.CELL_KIND_AGENT}'",
        "orderByKey": f"tags.`{names.T_ORDER}`",
        "orderByAsc": True,
        "selectedColumns": list(_COLUMNS),
        "columnOrder": [_RUN_NAME_COLUMN, *_COLUMNS],
        "columnWidths": {_RUN_NAME_COLUMN: 360},
        "runsHiddenMode": "SHOW_ALL",  # charts plot every run (MLflow's default: the first 10)
        "hideEmptyCharts": True,
        "isAccordionReordered": True,  # the sections in the order given
        "compareRunSections": [{"uuid": uuid, "name": name, "display": shown, "isReordered": False,
                                "deleted": False, "isGenerated": False} for uuid, name, shown in _SECTIONS],
        "compareRunCharts": charts,
    }


def _card(kind: str, uuid: str, section: str) -> dict[str, Any]:
    return {"type": kind, "uuid": uuid, "metricSectionId": section, "runsCountToCompare": 10_000,
            "deleted": False, "isGenerated": False}


def publish(client: Any, experiment_id: str) -> None:
    """Write the view (and the experiment kind) into the experiment, unless it already holds them."""
    experiment = client.get_experiment(experiment_id)
    if experiment.tags.get(names.T_EXPERIMENT_KIND) != names.EXPERIMENT_KIND:
        client.set_experiment_tag(experiment_id, names.T_EXPERIMENT_KIND, names.EXPERIMENT_KIND)
    key = names.T_SAVED_VIEW_PREFIX + names.SAVED_VIEW_ID
    text = json.dumps(state(), sort_keys=True)
    try:
        held = json.loads(experiment.tags.get(key, "{}"))
    except ValueError:
        held = {}
    if held.get("state") == text and held.get("name") == VIEW_NAME:
        return
    now = int(time.time() * 1000)
    created = held.get("createdAt") if isinstance(held.get("createdAt"), int) else now
    client.set_experiment_tag(experiment_id, key, json.dumps(
        {"name": VIEW_NAME, "createdAt": created, "updatedAt": now, "state": text}))


def add_order_tags(client: Any, runs: list[Any], methods: Sequence[str] = ()) -> int:
    """Tag the cell runs whose order tag is missing or not the one `methods` (the study's `method_order`)
    gives (records written before it existed or before methods were ranked, or imported from them); returns
    how many were tagged."""
    from mlflow.entities import RunTag

    keys = {r.info.run_id: order_key(r.data.params, r.info.run_name or "", methods) for r in runs}
    todo = [r for r in runs if r.data.tags.get(names.T_ORDER) != keys[r.info.run_id]]
    for run in todo:
        client.log_batch(run.info.run_id, tags=[RunTag(names.T_ORDER, keys[run.info.run_id])])
    return len(todo)


def page(experiment_id: str, charts: bool = False) -> str:
    """The UI's address of the view (relative to the server's root); `charts`: in chart mode."""
    query = {"viewStateShareKey": names.SAVED_VIEW_ID, "workflowType": "machine_learning"}
    if charts:
        query["compareRunsMode"] = "CHART"
    return f"#/experiments/{experiment_id}/runs?{urllib.parse.urlencode(query)}"
