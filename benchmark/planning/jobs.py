"""An invocation's jobs as a dependency graph of typed nodes, which `benchmark.execution.scheduler` runs:

    DatasetNode     a dataset to collect (task, data_seed)
    StageNode       a stage product to compute (`baselines.method.Stage`: CCIL's dynamics model)
    StageGroupNode  stage products computed together in one job (`benchmark.study.groups.stage_key`)
    CellNode        a cell to train and evaluate
    CellGroupNode   cells trained together in one job (`benchmark.study.groups.train_groups`)

Each kind owns how its job is built, what its outcome does (done, failed, admitted, refused) and what it is
estimated to cost; the scheduler's `Node` carries one as its payload. While a study runs, a node acts on the
invocation through `RunContext` (benchmark.running.invocation) and reports every outcome to its `Events`, the
one writer of the record (benchmark.running.journal).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Generic, Protocol, TypeVar, overload

from benchmark import names
from benchmark.execution.byvalue import ByValue, Together, receive
from benchmark.execution.scheduler import Node
from benchmark.planning.work import StageWork, artifact_dir, stage_path
from benchmark.study.cell import (
    CellJob,
    CellResult,
    DatasetJob,
    JobResult,
    StageJob,
    collect_dataset,
    failed,
    run_cell,
    run_cells,
    run_stage,
    run_stages,
)
from benchmark.study.design import Cell
from benchmark.study.estimate import estimate_seconds, format_seconds
from benchmark.study.groups import chunks, stage_key, train_groups
from tasks import integrity

if TYPE_CHECKING:
    from benchmark.planning.plan import Plan
    from benchmark.study.design import Protocol as EvalProtocol

T = TypeVar("T")


class Events(Protocol):
    """What becomes of the nodes' outcomes: the invocation's record, summary and output lines."""

    def cell_done(self, cell: Cell, result: CellResult) -> None: ...  # finished, or failed in its worker
    def cell_failed(self, cell: Cell, error: str) -> None: ...  # failed before or without running
    def shared_done(self, phase: str, seconds: float | None) -> None: ...  # seconds None: it failed
    def elsewhere(self, cell: Cell, why: str) -> None: ...  # claimed by another invocation
    def claim(self, cell: Cell) -> str: ...  # "" if this invocation may run it, else why not


class RunContext(Protocol):
    """What a node needs of the invocation running it."""

    events: Events
    results_dir: Path
    datasets: dict[tuple[str, int], Path]  # collected in this invocation: (task, data_seed) -> its file here
    products: dict[str, Path]  # computed in this invocation: stage id -> its file here
    lost: dict[str, str]  # stage id -> why its product is missing (a member of a group that failed alone)

    def say(self, line: str) -> None: ...  # one line of output, flushed
    def share(self, path: Path, extras: Sequence[Path] = ()) -> Any: ...  # a file made readable by the jobs


class JobNode(ABC):
    """One kind of job in the graph: its key, what it depends on, and how it is built, done, failed,
    admitted and estimated."""

    key: tuple
    deps: tuple
    label: str

    def node(self, context: RunContext | None = None) -> Node:
        """The scheduler's node carrying this one (context None: a graph for planning only, never built)."""
        build = (lambda results: None) if context is None else (lambda results: self.build(context))
        return Node(self.key, build, tuple(d for d in self.deps if d), self.label, self)

    @abstractmethod
    def build(self, context: RunContext) -> ByValue | Together:
        """The job, once what it depends on is done."""

    @abstractmethod
    def on_done(self, context: RunContext, returned: Any) -> str | list[Node]:
        """Its result (a lost worker's exception included): "" if its dependents may run, else their error, or
        the nodes to run in its place (`benchmark.execution.scheduler.schedule`)."""

    @abstractmethod
    def on_failed(self, context: RunContext, error: str) -> None:
        """It will not run: building its job failed, or a dependency did."""

    def admit(self, context: RunContext) -> str:
        """Empty to run it now, else why not (another invocation holds it)."""
        return ""

    def on_refused(self, context: RunContext, why: str) -> None:
        """Not admitted, or a node it depends on was not: nothing to record by default."""
        return None

    @abstractmethod
    def estimate(self, protocol: EvalProtocol, history: Sequence[Any]) -> float:
        """Seconds of one worker (`benchmark.study.estimate`, from the finished runs in `history`)."""


def _dataset_of(context: RunContext, cell: Cell) -> Any:
    """The cell's data shared with its worker: a fixed file (and the files beside it), or the expert's
    (a policy from elsewhere needs none)."""
    from tasks.datasets import dataset_path

    if cell.kind == names.CELL_KIND_POLICY:
        return None
    if cell.data:
        from tasks.sources import DataRef, source_files

        main, *extras = source_files(DataRef(**cell.data))
        return context.share(main, extras)
    path = (context.datasets.get((cell.task, cell.data_seed))
            or dataset_path(cell.task, cell.data_seed, context.results_dir))
    return context.share(path, [integrity.digest_path(path)])


def _stage_job(context: RunContext, work: StageWork) -> ByValue:
    context.say(f"{work.label}: computing")
    product = stage_path(Path("."), work.cell, work.stage)
    return ByValue(StageJob(work.stage, work.stage_id, work.cell, Path("."), product), run_stage,
                   inputs={"dataset_path": _dataset_of(context, work.cell)}, outputs=("product_path",))


def _cell_job(context: RunContext, cell: Cell, video_trials: int) -> ByValue:
    """The cell's job, its data and stage products (computed in this invocation, or cached) shared with its worker."""
    stages = {}
    for stage, stage_id in cell.stage_ids.items():
        path = context.products.get(stage_id) or stage_path(context.results_dir, cell, stage)
        stages[stage] = context.share(path, [integrity.digest_path(path)])
    job = CellJob(cell, Path("."), {}, artifact_dir(Path("."), cell), video_trials)
    return ByValue(job, run_cell, inputs={"dataset_path": _dataset_of(context, cell), "stage_paths": stages},
                   outputs=("artifact_dir",))


def _lost_product(context: RunContext, cell: Cell) -> str:
    """Why a stage product the cell needs is missing ("" if none is)."""
    return next((context.lost[i] for i in cell.stage_ids.values() if i in context.lost), "")


class _OneFile(JobNode):
    """Shared work whose outcome is one file that the nodes depending on it read: a dataset or a stage product."""

    phase: str  # "dataset", or the name of the method stage it computes
    verb: str

    @abstractmethod
    def keep(self, context: RunContext, path: Path) -> None:
        """Its file, received here: where the nodes that depend on it find it."""

    def on_done(self, context: RunContext, returned: Any) -> str | list[Node]:
        result = receive(returned, context.results_dir)
        if isinstance(result, BaseException):
            context.events.shared_done(self.phase, None)
            return f"{self.label} failed: worker lost: {type(result).__name__}: {result}"
        if result.path is None:
            context.events.shared_done(self.phase, None)
            return f"{self.label} failed: {result.error}"
        context.events.shared_done(self.phase, result.seconds)
        self.keep(context, result.path)
        context.say(f"{self.label}: {self.verb} in {format_seconds(result.seconds)}")
        return ""

    def on_failed(self, context: RunContext, error: str) -> None:
        context.events.shared_done(self.phase, None)


class DatasetNode(_OneFile):
    """A dataset to collect: the expert's `demos` demos of `task` for `data_seed`."""

    phase, verb = "dataset", "collected"

    def __init__(self, task: str, data_seed: int, demos: int):
        self.task, self.data_seed, self.demos = task, data_seed, demos
        self.key, self.deps = ("dataset", task, data_seed), ()
        self.label = f"dataset {task} data_seed={data_seed} demos={demos}"

    def build(self, context: RunContext) -> ByValue:
        context.say(f"dataset {self.task} data_seed={self.data_seed}: collecting {self.demos} demos")
        return ByValue(DatasetJob(self.task, self.data_seed, Path("."), self.demos), collect_dataset,
                       outputs=("results_dir",))

    def keep(self, context: RunContext, path: Path) -> None:
        context.datasets[(self.task, self.data_seed)] = path

    def estimate(self, protocol: EvalProtocol, history: Sequence[Any]) -> float:
        return estimate_seconds([], [(self.task, self.data_seed)], [], protocol, history, 1)


class StageNode(_OneFile):
    """A stage product to compute, after the dataset it is computed from (`deps`)."""

    verb = "computed"

    def __init__(self, work: StageWork, deps: tuple):
        self.work, self.phase = work, work.stage
        self.key, self.deps, self.label = ("stage", work.stage_id), deps, work.label

    def build(self, context: RunContext) -> ByValue:
        return _stage_job(context, self.work)

    def keep(self, context: RunContext, path: Path) -> None:
        context.products[self.work.stage_id] = path

    def estimate(self, protocol: EvalProtocol, history: Sequence[Any]) -> float:
        return estimate_seconds([], [], [(self.work.cell, self.work.stage)], protocol, history, 1)


class _Together(JobNode, Sequence[T], Generic[T]):
    """Several members (stage products, cells) computed in one job: the node is the sequence of them."""

    members: list[T]

    @overload
    def __getitem__(self, i: int) -> T: ...
    @overload
    def __getitem__(self, i: slice) -> list[T]: ...
    def __getitem__(self, i: int | slice) -> T | list[T]:
        return self.members[i]

    def __len__(self) -> int:
        return len(self.members)


class StageGroupNode(_Together[StageWork]):
    """Stage products computed together in one job: one that fails fails only the cells that need it."""

    def __init__(self, works: list[StageWork], deps: tuple):
        self.members = works
        self.key, self.deps = ("stages", works[0].stage_id), deps
        self.label = f"{len(works)} computed together: " + "; ".join(work.label for work in works)

    def build(self, context: RunContext) -> Together:
        return Together(tuple(_stage_job(context, work) for work in self), run_stages)

    def on_done(self, context: RunContext, returned: Any) -> str | list[Node]:
        errors = []
        for i, work in enumerate(self):  # one result per product
            result = receive(returned[i] if isinstance(returned, list) else returned, context.results_dir)
            if isinstance(result, BaseException):
                result = JobResult(None, f"worker lost: {type(result).__name__}: {result}")
            if result.path is None:
                context.events.shared_done(work.stage, None)
                context.lost[work.stage_id] = f"{work.label} failed: {result.error}"
                errors.append(context.lost[work.stage_id])
                continue
            context.events.shared_done(work.stage, result.seconds)
            context.products[work.stage_id] = result.path
            context.say(f"{work.label}: computed in {format_seconds(result.seconds)} (its share of the group's time)")
        return errors[0] if len(errors) == len(self) else ""

    def on_failed(self, context: RunContext, error: str) -> None:
        for work in self:
            context.events.shared_done(work.stage, None)

    def estimate(self, protocol: EvalProtocol, history: Sequence[Any]) -> float:
        return estimate_seconds([], [], [(w.cell, w.stage) for w in self], protocol, history, 1,
                                grouped=len(self) > 1)


class CellNode(JobNode):
    """A cell to train and evaluate, after the shared work it needs that is not cached (`deps`)."""

    def __init__(self, cell: Cell, deps: tuple, video_trials: int):
        self.cell, self.video_trials = cell, video_trials
        self.key, self.deps, self.label = ("cell", cell.cell_id), deps, cell.label()

    def build(self, context: RunContext) -> ByValue:
        if why := _lost_product(context, self.cell):
            raise RuntimeError(why)
        return _cell_job(context, self.cell, self.video_trials)

    def on_done(self, context: RunContext, returned: Any) -> str | list[Node]:
        result = receive(returned, context.results_dir)
        if isinstance(result, BaseException):
            result = failed(self.cell, f"worker lost: {type(result).__name__}: {result}")
        context.events.cell_done(self.cell, result)
        return ""

    def on_failed(self, context: RunContext, error: str) -> None:
        context.events.cell_failed(self.cell, error)

    def admit(self, context: RunContext) -> str:
        return context.events.claim(self.cell)

    def on_refused(self, context: RunContext, why: str) -> None:
        context.events.elsewhere(self.cell, why)

    def estimate(self, protocol: EvalProtocol, history: Sequence[Any]) -> float:
        return estimate_seconds([self.cell], [], [], protocol, history, 1)


class CellGroupNode(_Together[Cell]):
    """Cells trained together in one job (`benchmark.study.groups`, each cell's numbers as alone). A cell
    another invocation holds, or whose stage product failed, leaves the group; the rest run."""

    def __init__(self, cells: list[Cell], deps: tuple, video_trials: int):
        self.members, self.video_trials = cells, video_trials
        self.key, self.deps = ("group", cells[0].cell_id), deps
        self.label = f"{len(cells)} cells trained together: " + "; ".join(c.label() for c in cells)

    def build(self, context: RunContext) -> Together:
        for cell in list(self):  # a cell whose product failed fails alone, the others run
            if why := _lost_product(context, cell):
                self.members.remove(cell)
                context.events.cell_failed(cell, why)
        if not self:
            raise RuntimeError("every cell of the group lost its stage product")
        return Together(tuple(_cell_job(context, cell, self.video_trials) for cell in self), run_cells)

    def on_done(self, context: RunContext, returned: Any) -> str | list[Node]:
        if isinstance(returned, BaseException):
            # Its worker died (the OOM killer, a signal) while it held every cell of the group, and which
            # cell killed it is unknown: each is retrained alone (its numbers do not depend on the
            # group), so only a cell whose own worker dies fails
            context.say(f"{self.label.split(':')[0]}: lost ({type(returned).__name__}: {returned}); each cell "
                        "trained again alone")
            return [CellNode(cell, (), self.video_trials).node(context) for cell in self]
        for i, cell in enumerate(self):  # one result per cell
            context.events.cell_done(cell, receive(returned[i], context.results_dir))
        return ""

    def on_failed(self, context: RunContext, error: str) -> None:
        for cell in self:
            context.events.cell_failed(cell, error)

    def admit(self, context: RunContext) -> str:
        cells, self.members[:] = list(self), []  # the cells another invocation holds leave the group
        for cell in cells:
            why = context.events.claim(cell)
            if why:
                context.events.elsewhere(cell, why)
            else:
                self.members.append(cell)
        return "" if self else "every cell claimed elsewhere"

    # Refused (every cell claimed elsewhere): its cells were reported one by one in `admit`.

    def estimate(self, protocol: EvalProtocol, history: Sequence[Any]) -> float:
        return estimate_seconds(list(self), [], [], protocol, history, 1, grouped=len(self) > 1)


def job_graph(plan: Plan, context: RunContext | None = None) -> list[Node]:
    """The invocation's jobs as a dependency graph: datasets to collect, stage products to compute, cells.
    A cell depends on the shared work it needs that is not cached; stage products computed together and cells
    that train together are one node each. Each node's payload is its `JobNode`; with `context`, the nodes'
    jobs are built in it once their dependencies are done (None: a graph for planning only)."""
    def dataset_dep(cell: Cell) -> tuple:
        return ("dataset", cell.task, cell.data_seed) if (cell.task, cell.data_seed) in plan.datasets_missing else ()

    sizes = plan.study.dataset_sizes(plan.todo)
    jobs: list[JobNode] = [DatasetNode(task, seed, sizes[(task, seed)]) for task, seed in plan.datasets_missing]
    stage_node: dict[str, tuple] = {}  # stage id -> the key of the node that computes it
    for group in stage_groups(plan):
        if len(group) == 1:
            job: JobNode = StageNode(group[0], (dataset_dep(group[0].cell),))
        else:
            job = StageGroupNode(group, tuple(dict.fromkeys(dataset_dep(work.cell) for work in group)))
        jobs.append(job)
        stage_node.update((work.stage_id, job.key) for work in group)

    def cell_deps(cell: Cell) -> tuple:
        stage_deps = (stage_node[i] for i in cell.stage_ids.values() if i in stage_node)
        return tuple(dict.fromkeys((dataset_dep(cell), *stage_deps)))

    video_trials = plan.study.protocol.video_trials
    for cells in train_groups(plan.todo, plan.workers):
        if len(cells) == 1:
            jobs.append(CellNode(cells[0], cell_deps(cells[0]), video_trials))
        else:
            jobs.append(CellGroupNode(cells, tuple(dict.fromkeys(d for c in cells for d in cell_deps(c))),
                                      video_trials))
    return [job.node(context) for job in jobs]


def stage_groups(plan: Plan) -> list[list[StageWork]]:
    """The stage products to compute, in groups computed together (`benchmark.study.groups.stage_key`)."""
    works = list(plan.stages_missing.values())
    return chunks(works, [stage_key(w.stage, w.cell) for w in works], plan.workers)
