"""Study files: parse a TOML study, validate it, and expand it into cells.

A study is one TOML file (see `benchmark/studies/quick.toml` for a commented example):

    name = "quick"                 # the MLflow experiment
    data_seed = 0                  # which expert dataset (tasks.datasets) every cell cuts its demos from;
                                   # "per_seed": training seed r cuts its demos from dataset r (replicates
                                   # over data draws as well)
    reference = "bc"               # the method every other agent cell is paired with and compared to
    [data]                         # optional: a fixed file instead of the expert (tasks.sources)
    source = "ccil_pickle"         # expert (default) | ccil_pickle | minari | robomimic
    path = "hopper.pkl"            # the file (a Minari dataset directory or id); `run --data PATH` wins
    path_env = "CCIL_BENCH_DATA"   # or an environment variable holding the path (between the two)
    where = "where to get it"      # said when no path is given
    eval_seed = 0                  # the protocol's trial noise: the same for every cell (paired comparisons);
                                   # "per_seed": training seed r is evaluated on evaluation seed r (a
                                   # replicate's cells share it: still paired)
    [protocol]
    video_trials = 2               # trials in each cell's rollout video (0: no video)
    eval_noise = "mix"             # evaluation noise (tasks.eval_noise): none (default) | mix
    eval_noise_size = 0.01         # its size n: o * (1 - n) + n * a sample of the space (actions likewise)
    sequential = {test = "step", alpha = 0.05, power = 0.8, max_pairs = 48, effect = 0.2}  # optional: each
                                   # agent against its reference decided sequentially too (docs/sequential.md)
    eval_episodes = 100            # episodes per agent, for tasks whose plan is a list of episodes (gym: 10)
    [hyperparameters.ccil]         # fixed hyperparameters of a method, for every experiment
    train_steps = 3000
    [grid.ccil]                    # swept hyperparameters: every value is a non-empty list
    quantile = [0.2, 0.8]
    [[experiment]]                 # one or more blocks; each expands to a product of cells
    name = "data_ablation"
    kind = "agent"                 # "agent" (train + evaluate) or a method stage's name (that stage alone,
                                   # e.g. "dynamics": CCIL's dynamics model; `methods` default to those with it)
    tasks = ["GraspCube"]
    methods = ["bc", "noise_bc", "ccil"]
    num_demos = [20, 50, 100]
    seeds = [0, 1]                 # training seeds
    eval_episodes = 100            # optional: this experiment's episodes per agent ([protocol]'s by default)
    mujoco = "2.3.7"               # optional: the MuJoCo its agents are evaluated in, a version other than the
                                   # project's (run where it is installed: `tox -e mujoco2`); in the cell id
    [experiment.hyperparameters.ccil]   # and [experiment.grid.ccil]: override the study-level tables
    [[analysis.claim]]             # the primary claims, fixed before the run (see benchmark/study/analysis.py)
    name = "ccil_over_sizes"
    methods = ["ccil"]
    experiments = ["data_ablation"]

A cell is one trained and evaluated agent (or one dynamics model). Its id is a hash of its full resolved
configuration (every hyperparameter after the method's defaults are filled in) and the versions of its
task and method, so a rerun recognises finished cells, and a changed default or version makes new cells.
Experiments that ask for the same cell share it. Every agent cell of another method is paired with the
reference method's cell (`reference`, default BC) of the same task, num_demos, seed, data_seed and
eval_seed (the same trial noise: a paired comparison). The `[analysis]` table declares the primary claims;
it does not enter any cell id.

Everything is validated before any work starts: the file's form against its declared schema
(`benchmark.study.schema`, exported by `python -m benchmark schema`), then what needs the registries' objects
here; a bad file raises `InputError` naming the file, the field, the bad value and what is allowed.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import itertools
import json
import math
import os
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from benchmark import names
from benchmark.study import analysis as an
from benchmark.study import schema
from benchmark.study.identity import stable_hash, to_jsonable
from benchmark.study.schema import PER_SEED
from tasks.errors import InputError

if TYPE_CHECKING:
    from benchmark.stats.sequential import SequentialDesign

STUDIES_DIR = Path(__file__).resolve().parents[1] / "studies"
# Bounds on the work a small file can ask for, checked before it is done (paper.toml: 17 kB, 504 cells)
MAX_STUDY_BYTES = 1 << 20  # a study file's size (an export's study.toml too)
MAX_CELLS = 5000  # the cells a study may expand to (every experiment's, the study-level grids' each)
MAX_CELLS_VARIABLE = "CCIL_BENCH_MAX_CELLS"  # overrides MAX_CELLS
CELL_ID_SCHEMA = 1  # bump when the meaning of a cell's identity changes

@dataclass(frozen=True)
class Protocol:
    """Protocol settings: `video_trials` does not change results (the trials are fixed by
    benchmark.study.protocol); the evaluation noise does, and is part of every cell's identity and record."""

    video_trials: int = 2
    eval_noise: str = "none"
    eval_noise_size: float = 0.0
    # The sequential comparison of each agent with its reference (benchmark.stats.sequential), if declared: an
    # analysis of the trials in its order, not part of any cell's identity (every cell runs the whole plan).
    sequential: SequentialDesign | None = None
    eval_episodes: int | None = None  # None: each task's own plan

    @property
    def noise(self) -> tuple[str, float]:
        return (self.eval_noise, self.eval_noise_size)


@dataclass(frozen=True)
class Cell:
    """One trained and evaluated agent (kind "agent"), or one product of a method stage analysed alone
    (kind = the stage's name, e.g. "dynamics")."""

    kind: str
    task: str
    task_version: int
    method: str
    method_version: int
    num_demos: int
    seed: int
    data_seed: int
    eval_seed: int
    config: Mapping[str, Any]  # the full resolved hyperparameters (JSON-able)
    cell_id: str
    stage_ids: Mapping[str, str]  # stage name -> id of the shared product this cell uses (see make_cell)
    data: Mapping[str, Any] = dataclasses.field(default_factory=dict)  # a file's DataRef fields; {}: expert
    experiments: tuple[str, ...] = ()
    paired_bc_cell_id: str = ""
    eval_noise: str = "none"  # the protocol's evaluation noise (tasks.eval_noise) and its size
    eval_noise_size: float = 0.0
    eval_episodes: int = 0  # episodes of the task's plan where chosen (protocol.check_episodes); 0: the task's own
    mujoco: str = ""  # the MuJoCo version the cell is evaluated in where the study names one (protocol.simulator_problem)

    def resolved(self) -> dict[str, Any]:
        """The cell's resolved configuration, as written to its `cell_config.json` artifact (`eval_episodes`
        only where chosen: a cell configuration written before it existed reads the same)."""
        out = dataclasses.asdict(self)
        for key in ("eval_episodes", "mujoco"):
            if not out[key]:
                del out[key]
        out["config"] = dict(self.config)
        out["experiments"] = list(self.experiments)
        out["stage_ids"] = dict(self.stage_ids)
        out["data"] = dict(self.data)
        return out

    def label(self) -> str:
        if self.kind == names.CELL_KIND_POLICY:  # a file's policy: the file's hash tells two apart
            file = f" {self.config[POLICY_SHA256][:12]}" if self.config.get(POLICY_SHA256) else ""
            return f"{self.task} {self.method}{file} (policy)"
        base = f"{self.task} {self.method} demos={self.num_demos} seed={self.seed}"
        return base if self.kind == names.CELL_KIND_AGENT else f"{base} ({self.kind})"


def swept(cells: Sequence[Cell]) -> dict[str, tuple[str, ...]]:
    """Per method of `cells`, the hyperparameters whose value differs among its cells (in the config's order)."""
    configs: dict[str, list[Mapping[str, Any]]] = {}
    for c in cells:
        configs.setdefault(c.method, []).append(c.config)
    return {m: tuple(k for k in cs[0] if len({json.dumps(c.get(k), sort_keys=True) for c in cs}) > 1)
            for m, cs in configs.items()}


@dataclass(frozen=True)
class Study:
    name: str
    path: Path
    description: str
    data_seed: int | str  # an int, or PER_SEED
    eval_seed: int | str  # an int, or PER_SEED
    protocol: Protocol
    cells: tuple[Cell, ...]
    text: str  # the file's contents, logged with every invocation
    scope: tuple[str, ...] = ()  # experiments this invocation runs (`run --experiment`); (): all of them
    reference: str = an.DEFAULT_REFERENCE
    analysis: an.Analysis = an.Analysis()
    policy_modules: tuple[str, ...] = ()  # the modules its module:factory policies may come from (load_study)

    def experiment_names(self) -> list[str]:
        return list(dict.fromkeys(e for c in self.cells for e in c.experiments))

    def swept(self, experiment: str) -> dict[str, tuple[str, ...]]:
        """Per method of an experiment's agent cells, the hyperparameters its grid sweeps (`swept`); () for a
        method run at one config."""
        return swept([c for c in self.cells if experiment in c.experiments and c.kind == names.CELL_KIND_AGENT])

    def select(self, experiments: Sequence[str]) -> Study:
        """This study run only for some experiments. Cells, ids and run names stay those of the whole study,
        so a partial run is the same record the whole run would write, and resumes into it."""
        known = self.experiment_names()
        unknown = [e for e in experiments if e not in known]
        if unknown:
            raise InputError(f"{self.path}: no experiment {unknown[0]!r}; allowed: {', '.join(known)}")
        return dataclasses.replace(self, scope=tuple(experiments))

    def in_scope(self, cell: Cell) -> bool:
        return not self.scope or any(e in self.scope for e in cell.experiments)

    def datasets(self, cells: Sequence[Cell] | None = None) -> list[tuple[str, int]]:
        """The (task, data_seed) expert datasets the cells need, each once (file-sourced cells need none)."""
        return sorted({(c.task, c.data_seed) for c in (self.cells if cells is None else cells)
                       if not c.data and c.kind != names.CELL_KIND_POLICY})

    def dataset_sizes(self, cells: Sequence[Cell] | None = None) -> dict[tuple[str, int], int]:
        """How many demos each (task, data_seed) dataset must hold for the cells: only what they use."""
        sizes: dict[tuple[str, int], int] = {}
        for c in self.cells if cells is None else cells:
            if c.kind != names.CELL_KIND_POLICY:
                sizes[(c.task, c.data_seed)] = max(sizes.get((c.task, c.data_seed), 0), c.num_demos)
        return sizes


def shipped_studies() -> list[str]:
    return sorted(p.stem for p in STUDIES_DIR.glob("*.toml"))


def resolve_study_path(name_or_path: str | Path) -> Path:
    """A shipped study by name (`quick`) or a TOML file by path."""
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise InputError(f"study file {path}: not found")
        return path.resolve()
    shipped = STUDIES_DIR / f"{name_or_path}.toml"
    if not shipped.is_file():
        raise InputError(f"study {str(name_or_path)!r}: not a shipped study ({', '.join(shipped_studies())}) "
                         f"nor a .toml file")
    return shipped


def max_cells() -> int:
    """The cells a study may expand to: $CCIL_BENCH_MAX_CELLS, else MAX_CELLS."""
    value = os.environ.get(MAX_CELLS_VARIABLE, str(MAX_CELLS))
    if not value.isdigit() or int(value) < 1:
        raise InputError(f"{MAX_CELLS_VARIABLE}={value!r}: expected an integer >= 1 (the cells a study may "
                         f"expand to; default {MAX_CELLS})")
    return int(value)


def _parse_toml(text: str, where: Any) -> dict[str, Any]:
    if len(text) > MAX_STUDY_BYTES:
        raise InputError(f"{where}: {len(text)} characters; allowed: a study file of at most {MAX_STUDY_BYTES} "
                         "(paper.toml, the largest shipped, is 17 kB)")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{where}: not valid TOML: {' '.join(str(exc).split())}") from None


def load_study(name_or_path: str | Path, data_path: str | None = None,
               allow_policy_modules: Sequence[str] = ()) -> Study:
    """Parse, validate and expand a study file (raises InputError before any work). `data_path` (the
    command line's `--data`) overrides the path of the study's `[data]` file; `allow_policy_modules` (its
    `--allow-policy-module`) are the modules whose `module:factory` policies the study may name (recorded on
    every invocation's parent run, names.T_POLICY_MODULES)."""
    from benchmark.study.policy_factory import check_modules

    modules = check_modules(allow_policy_modules)
    path = resolve_study_path(name_or_path)
    if path.stat().st_size > MAX_STUDY_BYTES:  # before reading it
        raise InputError(f"{path}: {path.stat().st_size} bytes; allowed: a study file of at most {MAX_STUDY_BYTES} "
                         "(paper.toml, the largest shipped, is 17 kB)")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not readable text ({type(exc).__name__})") from None
    raw = _parse_toml(text, path)
    study = _Expansion(path, data_path, policy_modules=modules).study(raw, text)
    return dataclasses.replace(study, policy_modules=modules)


def recorded_study(text: str, where: str, data: Mapping[str, Any], versions: Mapping[str, int] | None = None) -> Study:
    """A study file as a record ran it (its text), expanded without its data file: `data` maps a task to the
    `tasks.sources.DataRef` its finished cells recorded (source and digest: what a cell id hashes). A task
    of a file source without one gets a ref without a digest, so its cells' ids are not the run's; none of
    them was finished anyway. `versions` maps a method to the version its recorded cells ran (a cell id
    hashes it: a record made before a bump keeps its ids; `record_versions` picks them). The file's contents
    are not checked (its size against `num_demos`): the record is read, not planned. `where` names the file
    in errors."""
    return _Expansion(Path(where), recorded=data, versions=versions).study(_parse_toml(text, where), text)


def record_versions(cells: Iterable[tuple[str, Any]]) -> dict[str, int]:
    """From (method, method_version) of a record's cells: each method's newest version among them."""
    versions: dict[str, int] = {}
    for method, version in cells:
        with contextlib.suppress(TypeError, ValueError):
            versions[method] = max(versions.get(method, 0), int(version))
    return versions


class _Expansion:
    """A study file checked against its schema (`benchmark.study.schema`), then what needs the registries'
    objects (tasks, datasets, each method's values by its config class, policies), and expanded into cells;
    messages name the file and the field."""

    def __init__(self, path: Path, data_path: str | None = None, recorded: Mapping[str, Any] | None = None,
                 policy_modules: Sequence[str] = (), versions: Mapping[str, int] | None = None):
        self.path = path
        self.policy_modules = tuple(policy_modules)  # modules the command line allows policies from
        self.data_path = data_path
        self.recorded = recorded  # task -> the DataRef a record holds (recorded_study); None: plan from files
        self.versions = dict(versions or {})  # method -> the version a record ran (recorded_study)
        self.source = "expert"
        self.refs: dict[str, Any] = {}  # task -> its checked DataRef
        self.max_cells = max_cells()
        self.expanded = 0  # cells the experiments so far expand to (with repeats: a bound on the work)

    def error(self, where: str, message: str) -> InputError:
        return InputError(f"{self.path}: {where}: {message}")

    def expand(self, count: int, where: str, keep: bool = True) -> None:
        """Count `count` more cells before they are made; past the bound, refuse the study naming the count."""
        total = self.expanded + count
        if total > self.max_cells:
            raise self.error(where, f"the study expands to {total} cells or more; allowed: at most {self.max_cells} "
                             f"(set {MAX_CELLS_VARIABLE} to allow more)")
        if keep:
            self.expanded = total

    def study(self, raw: dict[str, Any], text: str) -> Study:
        # Imported here: the registries import torch and mujoco, which `benchmark list --help` need not pay for.
        from baselines.registry import METHODS, get_method

        if "robot" in raw:  # benchmark.study.trials: nothing here to train or evaluate
            raise self.error("robot", "a robot study (its trials are run by a person): use `python -m benchmark "
                                      "trials plan|serve|report FILE` (docs/robot.md)")
        try:
            model = schema.study_model().model_validate(raw)
        except schema.ValidationError as exc:
            raise self.error(*schema.problem(exc, raw)) from None
        protocol = self.protocol(model.protocol)
        self.data_table(model.data)
        methods = {m: get_method(m) for m in METHODS}
        methods |= {m: dataclasses.replace(methods[m], version=v) for m, v in self.versions.items() if m in methods}
        declared = an.parse(model.analysis, model.reference, self.error)
        study_fixed, study_grid = schema.given(model.hyperparameters), schema.given(model.grid)
        # Every table is checked, used or not: a bad value is an error even in a method no experiment runs.
        for method in sorted(set(study_fixed) | set(study_grid)):
            self.configs(method, methods[method], (study_fixed, study_grid), ({}, {}),
                         f"[hyperparameters.{method}] / [grid.{method}]")

        cells: dict[str, Cell] = {}
        for i, exp in enumerate(model.experiment):
            if exp.name in {e.name for e in model.experiment[:i]}:
                raise self.error(f"experiment[{i}].name", f"experiment {exp.name!r} appears twice")
            for cell in self.experiment(exp, f"experiment {exp.name!r}", methods, study_fixed,
                                        study_grid, model.data_seed, model.eval_seed, protocol.noise,
                                        protocol.eval_episodes):
                known = cells.get(cell.cell_id)
                if known is None:
                    cells[cell.cell_id] = dataclasses.replace(cell, experiments=(exp.name,))
                elif exp.name not in known.experiments:
                    cells[cell.cell_id] = dataclasses.replace(known, experiments=(*known.experiments, exp.name))
        paired = tuple(pair_with_reference(list(cells.values()), model.reference))
        declared = an.check(declared, paired, lambda task: self.task(task, "analysis").score_kind, self.error)
        return Study(name=model.name, path=self.path, description=model.description, data_seed=model.data_seed,
                     eval_seed=model.eval_seed, protocol=protocol, cells=paired, text=text,
                     reference=model.reference, analysis=declared)

    def protocol(self, table: Any) -> Protocol:
        """`[protocol]`: video trials and the evaluation noise (checked by `tasks.eval_noise`)."""
        from tasks.eval_noise import check_eval_noise

        try:
            check_eval_noise(table.eval_noise, table.eval_noise_size)
        except InputError as exc:
            raise self.error("protocol", str(exc)) from None
        sequential = None
        if table.sequential is not None:
            from benchmark.study.comparison import sequential_design

            sequential = sequential_design(table.sequential, f"{self.path}: protocol.sequential")
        return Protocol(table.video_trials, table.eval_noise, table.eval_noise_size, sequential, table.eval_episodes)

    def episodes(self, task: Any, episodes: int | None, where: str) -> int:
        """A cell's `eval_episodes` on `task`: 0 for the task's own plan (also when `episodes` is its default)."""
        from benchmark.study.protocol import check_episodes

        try:
            return check_episodes(task, episodes) or 0
        except InputError as exc:
            raise self.error(where, str(exc)) from None

    def data_table(self, table: Any) -> None:
        """`[data]`: the source and where its path comes from (`--data`, then $path_env, then path)."""
        self.source = table.source
        if self.recorded is not None:
            return  # the record's refs stand in for the file (recorded_study)
        env = table.path_env
        path = self.data_path or (os.environ.get(env, "") if env else "") or table.path
        if self.source != "expert" and not path:
            how = " or ".join(filter(None, ("--data PATH", f"${env}" if env else "", "data.path in the file")))
            where = f" ({table.where})" if table.where else ""
            raise self.error("data", f"no {self.source} file given{where}; give {how}")
        if self.source == "expert" and self.data_path:
            raise self.error("data", f"--data {self.data_path}: this study trains on the expert; set "
                             f"[data] source to a file source to use a file")
        self.data_path = path

    def task(self, name: Any, where: str) -> Any:
        """A task's spec: a listed task, or any name a family resolves (e.g. an installed gymnasium id)."""
        from tasks.registry import find_task, known_tasks

        if not isinstance(name, str):
            raise self.error(where, f"got {name!r}; allowed: task names (strings)")
        try:
            spec = find_task(name)
        except InputError as exc:  # a family resolves the name but cannot use it: its own words
            raise self.error(where, str(exc)) from None
        if spec is None:
            raise self.error(where, f"unknown value {name!r}; allowed: {known_tasks()}")
        return spec

    def data_ref(self, task: Any) -> Any:
        """The study's data for one task, checked once (the file's dimensions against the task's env)."""
        from tasks.sources import DataRef, resolve

        if task.name not in self.refs and self.recorded is not None and self.source != "expert":
            self.refs[task.name] = self.recorded.get(task.name, DataRef(self.source))
        if task.name not in self.refs:
            try:
                self.refs[task.name] = resolve(self.source, self.data_path or "", task)
            except InputError as exc:
                raise self.error("data", str(exc)) from None
        return self.refs[task.name]

    def experiment(self, table: Any, where: str, methods: Mapping[str, Any],
                   study_fixed: dict, study_grid: dict, data_seed: int | str, eval_seed: int | str,
                   eval_noise: tuple[str, float] = ("none", 0.0), eval_episodes: int | None = None) -> list[Cell]:
        """One `[[experiment]]` (its schema's model, `table`): its cells, policies' last."""
        exp = schema.given(table)

        def missing(key: str) -> InputError:
            return self.error(f"{where}.{key}", f"missing; {type(table).model_fields[key].description}")

        kind = table.kind
        with_stage = [m for m, spec in methods.items() if kind in {s.name for s in spec.stages}]
        task_list = table.tasks
        tasks = {name: self.task(name, f"{where}.tasks") for name in task_list}
        for key in ("eval_episodes", "mujoco"):
            if key in exp and kind != names.CELL_KIND_AGENT:
                raise self.error(f"{where}.{key}", f"a {kind} experiment evaluates nothing; allowed in agent "
                                 "experiments")
        if "eval_episodes" in exp:
            eval_episodes = table.eval_episodes
        episodes = {name: self.episodes(spec, eval_episodes, f"{where}.eval_episodes" if "eval_episodes" in exp
                                        else "protocol.eval_episodes") if kind == names.CELL_KIND_AGENT else 0
                    for name, spec in tasks.items()}
        mujoco = table.mujoco or ""
        policies = self.policies(table.policies or [], where, kind)
        if policies and eval_seed == PER_SEED:  # a policy has no training seed to take its evaluation seed from
            raise self.error(f"{where}.policies", f"eval_seed = {PER_SEED!r} evaluates each training seed on its own "
                             "draw; a policy from elsewhere has none: give the study an int eval_seed")
        self.expand(len(task_list) * len(policies), where)
        policy_cells = [policy_cell(tasks[task], spec, eval_seed, eval_noise, episodes[task], mujoco, file, sha256)
                        for task in task_list for spec, file, sha256 in policies]
        if policies and "methods" not in exp:  # policies alone: nothing to train
            for key in ("num_demos", "seeds", "hyperparameters", "grid"):
                if key in exp:
                    raise self.error(f"{where}.{key}", "an experiment of policies alone trains nothing; give "
                                     "methods too, or leave this out")
            return policy_cells
        for key in ("num_demos", "seeds") if kind != names.CELL_KIND_AGENT else ("num_demos", "seeds", "methods"):
            if key not in exp:
                raise missing(key)
        method_list = table.methods or with_stage  # a stage alone: by default the methods that have it
        if kind != names.CELL_KIND_AGENT:
            for m in method_list:
                if m not in with_stage:
                    raise self.error(f"{where}.methods", f"unknown value {m!r}; allowed: {', '.join(with_stage)}")
        demos_list, seed_list = table.num_demos, table.seeds
        for task in task_list:
            ref = self.data_ref(tasks[task])
            available = ref.num_demos if not ref.is_expert else tasks[task].default_num_demos
            for n in demos_list:
                if n > available and self.recorded is None:
                    raise self.error(f"{where}.num_demos", f"{n} demos of {task}: its dataset holds "
                                     f"{available}; allowed: 1..{available}")
        fixed, grid = schema.given(table.hyperparameters), schema.given(table.grid)
        for tables, label in ((fixed, "hyperparameters"), (grid, "grid")):
            for method in tables:
                if method not in method_list:
                    raise self.error(f"{where}.{label}.{method}", f"{method} is not one of this experiment's "
                                     f"methods ({', '.join(method_list)})")

        cells = []
        for method in method_list:
            spec = methods[method]
            for config in self.configs(method, spec, (study_fixed, study_grid), (fixed, grid), where,
                                       len(task_list) * len(demos_list) * len(seed_list)):
                for task, n, seed in itertools.product(task_list, demos_list, seed_list):
                    cells.append(make_cell(kind, tasks[task], spec, n, seed, seed if data_seed == PER_SEED
                                           else data_seed, seed if eval_seed == PER_SEED else eval_seed, config,
                                           self.refs[task], eval_noise, episodes[task], mujoco))
        return cells + policy_cells

    def policies(self, specs: list[Any], where: str, kind: str) -> list[tuple[str, str, str]]:
        """`policies`: installed policies' names, or factories of modules the command line allows (imported and
        checked before any work); nothing else is imported (`policy_factory.check`). A table's file must exist
        and have its declared SHA-256. A record's study file (`recorded_study`) is read, never run: its policies
        are checked by their form alone. Each as (name, file, sha256); no file: "", ""."""
        from benchmark.study.policy_factory import check, check_form

        if not specs:
            return []
        if kind != names.CELL_KIND_AGENT:
            raise self.error(f"{where}.policies", f"a {kind} experiment evaluates no policies; allowed in agent "
                             "experiments")
        out = []
        for j, spec in enumerate(specs):
            named = isinstance(spec, str)  # a name alone, or a table {policy, file, sha256}
            name, file, sha256 = (spec, "", "") if named else (spec.policy, spec.file, spec.sha256)
            field = f"{where}.policies" if named else f"{where}.policies[{j}]"
            try:
                if self.recorded is not None:
                    check_form(name)
                else:
                    check(name, self.policy_modules)
            except InputError as exc:
                raise self.error(field if named else f"{field}.policy", str(exc)) from None
            if file and self.recorded is None:
                path = Path(file)
                if not path.is_file():
                    raise self.error(f"{field}.file", f"{file}: no such file")
                got = hashlib.sha256(path.read_bytes()).hexdigest()
                if got != sha256:
                    raise self.error(f"{field}.sha256", f"{file} has SHA-256 {got}, not the declared {sha256}")
            out.append((name, file, sha256))
        return out

    def configs(self, method: str, spec: Any, study_level: tuple[dict, dict], exp_level: tuple[dict, dict],
                where: str, cells_each: int = 0) -> list[Any]:
        """Every resolved config of a method's grid; the experiment's tables override the study's by key.
        `cells_each`: the cells each config makes (counted against the bound first; 0: a table checked alone,
        its grid bounded too but not counted). A value its config class refuses is named by its field's path."""
        axes: dict[str, list[Any]] = {}
        origin: dict[str, str] = {}  # hyperparameter -> the path of the table it comes from
        for (fixed, grid), prefix in ((study_level, ""), (exp_level, f"{where}.")):
            for key, value in fixed.get(method, {}).items():
                axes[key], origin[key] = [value], f"{prefix}hyperparameters.{method}.{key}"
            for key, values in grid.get(method, {}).items():
                if key in fixed.get(method, {}):
                    raise self.error(f"{where}: {method}.{key}", "given both as a fixed hyperparameter and a grid")
                axes[key], origin[key] = values, f"{prefix}grid.{method}.{key}"
        self.expand(math.prod(map(len, axes.values())) * max(cells_each, 1), where, keep=cells_each > 0)
        configs = []
        for combo in itertools.product(*axes.values()):
            values = dict(zip(axes, combo, strict=True))
            try:
                configs.append(spec.config_cls.from_dict(values))
            except InputError as exc:  # MethodConfig's words name the hyperparameter: "hyperparameter 'q' = ..."
                field = next((origin[k] for k in values if f"hyperparameter {k!r} =" in str(exc)), None)
                raise self.error(field or f"{where}: hyperparameters of {method}",
                                 f"{exc} (of {method} {values})") from None
        return configs


def make_cell(kind: str, task: Any, method: Any, num_demos: int, seed: int, data_seed: int, eval_seed: int,
              config: Any, data: Any = None, eval_noise: tuple[str, float] = ("none", 0.0),
              eval_episodes: int = 0, mujoco: str = "") -> Cell:
    """One cell, with its id derived from everything that determines its results. A stage's id hashes the
    cell's identity (task, method, demos, seeds, and a file's source and digest) with `stage.key(config)`
    under the stage's name: every cell with the same stage id shares one product. `data` is the study's
    `tasks.sources.DataRef` (None or the expert: the identity, and so the id, as before file sources).
    The id hashes `config.identity()` (hyperparameters added after records existed are left out at their
    defaults), the evaluation noise only when there is one, `eval_episodes` and `mujoco` only when chosen:
    ids made before any of them existed stay valid."""
    resolved = config.to_dict()
    identity: dict[str, Any] = {
        "schema": CELL_ID_SCHEMA, "task": task.name, "task_version": task.version, "method": method.name,
        "method_version": method.version, "num_demos": num_demos, "seed": seed, "data_seed": data_seed,
    }
    file_data = data is not None and not data.is_expert
    if file_data:
        identity["data"] = data.identity()
    stage_keys = {stage.name: to_jsonable(stage.key(config)) for stage in method.stages}
    stage_ids = {name: stable_hash({**identity, name: key}) for name, key in stage_keys.items()}
    if kind == names.CELL_KIND_AGENT:
        evaluated = {"kind": kind, "eval_seed": eval_seed, "config": config.identity()}
        if eval_noise[0] != "none":
            evaluated["eval_noise"] = [eval_noise[0], float(eval_noise[1])]
        if eval_episodes:
            evaluated["eval_episodes"] = int(eval_episodes)
        if mujoco:
            evaluated["mujoco"] = mujoco
        cell_id = stable_hash({**identity, **evaluated})
    else:
        # Only what the stage's product depends on: a quantile in the file must not make a new cell.
        stage_ids = {kind: stage_ids[kind]}
        cell_id = stable_hash({**identity, "kind": kind, kind: stage_keys[kind]})
    return Cell(kind=kind, task=task.name, task_version=task.version, method=method.name,
                method_version=method.version, num_demos=num_demos, seed=seed, data_seed=data_seed,
                eval_seed=eval_seed, config=resolved, cell_id=cell_id, stage_ids=stage_ids,
                data=dataclasses.asdict(data) if file_data else {},
                **({"eval_noise": eval_noise[0], "eval_noise_size": float(eval_noise[1]),
                    "eval_episodes": int(eval_episodes), "mujoco": mujoco} if kind == names.CELL_KIND_AGENT else {}))


def policy_cell(task: Any, spec: str, eval_seed: int, eval_noise: tuple[str, float] = ("none", 0.0),
                eval_episodes: int = 0, mujoco: str = "", file: str = "", sha256: str = "") -> Cell:
    """A policy from elsewhere (`module:factory`) evaluated on `task`'s protocol. Its id hashes the factory's
    name, the task and the evaluation, and the SHA-256 of the file it loads, if any (not the file's path):
    editing the module keeps the id (as editing a method without bumping its version does), while the record
    keeps the module's SHA-256 (names.T_POLICY)."""
    identity = {"schema": CELL_ID_SCHEMA, "kind": names.CELL_KIND_POLICY, "task": task.name,
                "task_version": task.version, "policy": spec, "eval_seed": eval_seed}
    if eval_noise[0] != "none":
        identity["eval_noise"] = [eval_noise[0], float(eval_noise[1])]
    if eval_episodes:
        identity["eval_episodes"] = int(eval_episodes)
    if mujoco:
        identity["mujoco"] = mujoco
    if sha256:
        identity["policy_sha256"] = sha256
    config = {POLICY_FILE: file, POLICY_SHA256: sha256} if sha256 else {}
    return Cell(kind=names.CELL_KIND_POLICY, task=task.name, task_version=task.version, method=spec,
                method_version=0, num_demos=0, seed=0, data_seed=0, eval_seed=eval_seed, config=config,
                cell_id=stable_hash(identity), stage_ids={}, eval_noise=eval_noise[0],
                eval_noise_size=float(eval_noise[1]), eval_episodes=int(eval_episodes), mujoco=mujoco)


POLICY_FILE, POLICY_SHA256 = "policy_file", "policy_sha256"  # a policy cell's config, when it loads a file


def pair_with_reference(cells: list[Cell], reference: str = an.DEFAULT_REFERENCE) -> list[Cell]:
    """Give each agent cell of another method the id of its reference cell (same task, demos, seeds; same
    shared hyperparameters such as training steps where the reference has a grid), as `paired_bc_cell_id`
    (the record's name for it). No reference cell in the study: no pair."""

    def key(c: Cell) -> tuple:
        return (c.task, c.num_demos, c.seed, c.data_seed, c.eval_seed, c.eval_episodes, c.mujoco)

    bc_cells: dict[tuple, list[Cell]] = {}
    for c in cells:
        if c.kind == names.CELL_KIND_AGENT and c.method == reference:
            bc_cells.setdefault(key(c), []).append(c)

    def agreement(c: Cell, bc: Cell) -> int:
        return sum(1 for k, v in c.config.items() if k in bc.config and bc.config[k] == v)

    out = []
    for c in cells:
        candidates = bc_cells.get(key(c), [])
        if c.kind == names.CELL_KIND_AGENT and c.method != reference and candidates:
            best = max(candidates, key=lambda bc: agreement(c, bc))  # first of the best: expansion order
            c = dataclasses.replace(c, paired_bc_cell_id=best.cell_id)
        out.append(c)
    return out

