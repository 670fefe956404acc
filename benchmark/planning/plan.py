"""What an invocation will do: the cells left, the shared work they need and what of it is cached, the estimated
time on the planned workers (the scheduler's policy played out over the job graph, `benchmark.planning.jobs`).

    plan = plan_study(study, results_dir, finished)   # what is done, what is cached, what is left
    plan = dry_run(study, workers=2)                  # the same, the finished cells read from the record

Shared work is computed once and reused: one dataset per (task, task version, data_seed) (cells cut
nested subsets from it), one product per method stage id (`baselines.method.Stage`; CCIL's dynamics
model per task, num_demos, seed, data_seed and dynamics hyperparameters), cached under
`results/cache/<stage>/` for every cell that shares it (`benchmark.planning.work`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from benchmark.execution.scheduler import simulate
from benchmark.planning.jobs import job_graph, stage_groups
from benchmark.planning.work import StageWork, stage_path
from benchmark.record.tracking import StudyRecord, resolve_tracking_uri, store_exists
from benchmark.study import identity
from benchmark.study.design import Cell, Study
from benchmark.study.estimate import format_seconds
from benchmark.study.groups import train_groups
from tasks import integrity


@dataclass
class Plan:
    """What an invocation will do."""

    study: Study
    finished: dict[str, Any]  # cell id -> finished run
    todo: list[Cell]
    datasets: list[tuple[str, int]]  # needed by `todo`
    datasets_missing: list[tuple[str, int]]  # ... and not collected yet
    stages: dict[str, StageWork]  # stage id -> its work, needed by `todo`
    stages_missing: dict[str, StageWork]  # ... and not computed yet (or their cached file failed its check)
    estimate_seconds: float  # on the planned workers, the scheduler's policy played out (benchmark.execution.scheduler)
    damaged: dict[Path, str] = field(default_factory=dict)  # cached file -> why it cannot be used
    results_dir: Path = Path("results")
    critical_path_seconds: float = 0.0  # the longest chain of dependent jobs: no number of workers beats it
    workers: int = 1  # what the groups of cells trained together were sized for (benchmark.study.groups)

    def finished_of_study(self) -> int:
        """The study file's cells already finished (the store may hold an older design's cells too)."""
        return sum(c.cell_id in self.finished for c in self.study.cells)

    def describe(self, workers: int) -> str:
        from tasks.datasets import dataset_path

        study = self.study
        done = self.finished_of_study()
        other = len(self.finished) - done
        lines = [f"study {study.name} ({study.path}): {len(study.cells)} cells, {done} finished, "
                 f"{len(self.todo)} to run" + (f" (experiments {', '.join(study.scope)})" if study.scope else "")
                 + (f"; the store also holds {other} finished cell(s) this study file no longer has (an older "
                    "design)" if other else "")]
        counts: dict[str, tuple[int, int]] = {}
        for work in self.stages.values():
            total, missing = counts.get(work.stage, (0, 0))
            counts[work.stage] = (total + 1, missing + (work.stage_id in self.stages_missing))
        stage_text = "".join(f", {n} {stage} product(s) ({m} to compute)" for stage, (n, m) in counts.items())
        lines.append(f"shared work: {len(self.datasets)} dataset(s) ({len(self.datasets_missing)} to collect)"
                     f"{stage_text}")
        for task, seed in self.datasets:
            state = "to collect" if (task, seed) in self.datasets_missing else "cached"
            state = self._damaged(dataset_path(task, seed, self.results_dir), state)
            lines.append(f"  dataset {task} data_seed={seed}: {state}")
        for data in sorted({json.dumps(dict(c.data), sort_keys=True) for c in self.todo if c.data}):
            ref = json.loads(data)
            lines.append(f"  data {ref['source']} {ref['path']} (sha256 {ref['sha256'][:12]}, "
                         f"{ref['num_demos']} trajectories): a fixed file")
        for stage_id, work in self.stages.items():
            state = "to compute" if stage_id in self.stages_missing else "cached"
            state = self._damaged(stage_path(self.results_dir, work.cell, work.stage), state)
            users = sum(1 for c in self.todo if c.stage_ids.get(work.stage) == stage_id)
            cell = work.cell
            lines.append(f"  {work.stage} {stage_id} {cell.task} {cell.method} demos={cell.num_demos} "
                         f"seed={cell.seed} {_stage_summary(cell, work.stage)}: {state}, used by {users} cell(s)")
        lines.append("cells (as named in MLflow):")
        run_names = identity.run_names(study.cells)
        for cell in study.cells:
            state = "finished" if cell.cell_id in self.finished else "todo"
            lines.append(f"  {cell.cell_id} {state:8s} {run_names[cell.cell_id]} [{','.join(cell.experiments)}]")
        groups = [g for g in train_groups(self.todo, self.workers) if len(g) > 1]
        if groups:
            lines.append(f"trained together: {sum(map(len, groups))} cells in {len(groups)} group(s) of up to "
                         f"{max(map(len, groups))} (benchmark.study.groups; each cell's numbers as alone)")
        stage_groups_ = [g for g in stage_groups(self) if len(g) > 1]
        if stage_groups_:
            lines.append(f"computed together: {sum(map(len, stage_groups_))} stage products in {len(stage_groups_)} "
                         f"group(s) of up to {max(map(len, stage_groups_))}")
        lines.append(f"estimated time left on {workers} worker(s): {format_seconds(self.estimate_seconds)} "
                     f"(critical path {format_seconds(self.critical_path_seconds)}: the least any number of "
                     f"workers can take)")
        return "\n".join(lines)

    def _damaged(self, path: Path, state: str) -> str:
        problem = self.damaged.get(path)
        return f"cached file unusable ({problem}), {state} again" if problem else state

    def damage_lines(self) -> list[str]:
        """One line per cached file that failed its check (the run rebuilds each)."""
        return [f"cached {path}: {problem}; rebuilding it" for path, problem in self.damaged.items()]


def plan_study(study: Study, results_dir: Path, finished: dict[str, Any], workers: int = 1) -> Plan:
    """What is left to do. A cached dataset or stage product counts only if it matches the digest
    written beside it when it was made (`tasks.integrity`); one that does not is listed in `damaged`."""
    from tasks.datasets import cached_num_demos, dataset_path

    # Seed by seed (every cell's first seed, then every cell's second, ...): an interrupted run leaves
    # whole replicates of the study finished, each comparison with the same seeds.
    todo = sorted((c for c in study.cells if c.cell_id not in finished and study.in_scope(c)), key=lambda c: c.seed)
    datasets = study.datasets(todo)
    sizes = study.dataset_sizes(todo)
    damaged: dict[Path, str] = {}

    def usable(path: Path) -> bool:
        problem = integrity.problem(path)
        if problem and problem != "missing":
            damaged[path] = problem
        return not problem

    def big_enough(task: str, seed: int) -> bool:
        path = dataset_path(task, seed, results_dir)
        return usable(path) and cached_num_demos(path) >= sizes[(task, seed)]

    datasets_missing = [(t, s) for t, s in datasets if not big_enough(t, s)]
    stages: dict[str, StageWork] = {}
    for cell in todo:
        for stage, stage_id in cell.stage_ids.items():
            stages.setdefault(stage_id, StageWork(stage, stage_id, cell))
    stages_missing = {k: w for k, w in stages.items() if not usable(stage_path(results_dir, w.cell, w.stage))}
    plan = Plan(study, finished, todo, datasets, datasets_missing, stages, stages_missing, 0.0, damaged,
                Path(results_dir), workers=workers)
    history = list(finished.values())
    nodes = job_graph(plan)
    seconds = {node.key: node.payload.estimate(study.protocol, history) for node in nodes}
    plan.estimate_seconds, plan.critical_path_seconds = simulate(nodes, seconds, workers)
    return plan


def dry_run(study: Study, *, workers: int, tracking_uri: str | None = None,
            results_dir: Path = Path("results")) -> Plan:
    """The plan, read without writing anything (an embedded store never written is not created)."""
    uri = resolve_tracking_uri(tracking_uri, results_dir)
    finished = StudyRecord(uri, study.name, create=False).finished_cells() if store_exists(uri) else {}
    return plan_study(study, results_dir, finished, workers)


def _stage_summary(cell: Cell, stage: str) -> str:
    """The method's distinguishing hyperparameters (its declared `summary`) that a stage's product depends on."""
    from baselines.registry import get_method

    method = get_method(cell.method)
    key = method.stage(stage).key(method.config_cls.from_dict(cell.config))
    return " ".join(f"{k}={cell.config[k]}" for k in method.summary if k in key)
