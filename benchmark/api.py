"""The Python API: train, evaluate, run a study, build its report, read its record.

    import benchmark

    demos = benchmark.demos("GraspCube", num_demos=5, results_dir="/tmp/ccil")   # the expert's, cached
    fit = benchmark.train("bc", demos, seed=0, train_steps=200)                  # -> FitResult
    result = benchmark.evaluate(fit.policy, "GraspCube")                         # the 48-trial protocol
    print(result.n_success, "/", result.n_trials)

    summary = benchmark.run_study("smoke", results_dir="/tmp/ccil")             # train, evaluate, record
    pdf = benchmark.build_report("smoke", results_dir="/tmp/ccil")              # the PDF report
    record = benchmark.read_record("smoke", results_dir="/tmp/ccil")            # cells, trials (pandas)

The same calls as the command line (`python -m benchmark train|evaluate|run|report`), with the same checks:
bad input raises `tasks.errors.InputError` before any work. This module sits on top of every part (it may
import the reports) and the command line on top of it (`run` and `report` call it); what both check lives
below both (`benchmark.study.inputs`). `import benchmark` imports it only when a name is used.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from baselines.method import FitResult
    from benchmark.running.journal import Summary
    from benchmark.stats.sequential import SequentialDesign
    from benchmark.study.comparison import Comparison
    from benchmark.study.design import Study
    from benchmark.study.protocol import Evaluation
    from reports.record import Record
    from tasks.demos import Demos
    from tasks.policy import Policy

__all__ = ["demos", "train", "evaluate", "compare", "run_study", "build_report", "read_record"]


def demos(task: str, num_demos: int | None = None, *, data_seed: int = 0, source: str = "expert",
          path: str = "", results_dir: str | Path = "results") -> Demos:
    """The first `num_demos` demos of `task` (all when None): the project's expert dataset for `data_seed`
    (collected on first use, cached under `results_dir`), or a file of a data source (`source`, `path`).

    >>> d = demos("GraspCube", 3, results_dir="/tmp/ccil")  # doctest: +SKIP
    >>> d.num_demos, d.obs.shape[1]  # doctest: +SKIP
    (3, 15)
    """
    from benchmark.study.inputs import check_data, task_demos
    from tasks.registry import get_task
    from tasks.sources import resolve

    spec = get_task(task)
    if num_demos is None:
        ref = resolve(source, path, spec)
        num_demos = ref.num_demos if not ref.is_expert else spec.default_num_demos
    ref = check_data(spec.name, num_demos, source, path)
    return task_demos(spec.name, num_demos, data_seed, Path(results_dir), ref)


def train(method: str, demos: Demos, *, seed: int = 0, **hyperparameters: Any) -> FitResult:
    """Train `method` (a registered name: bc, noise_bc, ccil or a plugin's) on `demos`; hyperparameters
    override the method's defaults (`python -m benchmark list` shows them). `fit.policy` acts, `.save(path)`.

    >>> fit = train("bc", d, seed=0, train_steps=200, hidden_sizes=[64, 64])  # doctest: +SKIP
    """
    from baselines.registry import get_method

    return get_method(method).fit(demos, dict(hyperparameters), seed)


def evaluate(policy: Policy | str | Path, task: str, *, seed: int = 0, policy_file: str | Path | None = None,
             episodes: int | None = None) -> Evaluation:
    """The task's evaluation plan (chopsticks: 16 initial conditions x 3 trials) for `policy`: a Policy
    object, "expert", the path of a policy file, or "module:factory" (benchmark.study.policy_factory; given
    `policy_file`, factory(task, policy_file)). `episodes`: the plan's length for a task whose plan is a list of
    episodes (gym tasks: default 10). `result.success_rate`, `.trials`, `.to_dict()`.

    >>> evaluate(fit.policy, "GraspCube").n_trials  # doctest: +SKIP
    48
    """
    from benchmark.study.protocol import evaluate as run_plan
    from tasks.registry import get_task

    spec = get_task(task)
    return run_plan(_policy(policy, spec, policy_file), spec.name, seed, episodes=episodes)


def _policy(policy: Policy | str | Path, spec: Any, policy_file: str | Path | None) -> Policy:
    """A Policy object, "expert", a policy file's path or "module:factory" (with its file), as a Policy."""
    from benchmark.study.inputs import named_policy

    if isinstance(policy, str | Path):
        return named_policy(spec, str(policy), policy_file)[0]
    return policy


def compare(policy_a: Policy | str | Path, policy_b: Policy | str | Path, task: str,
            design: SequentialDesign | dict[str, Any] | None = None, *, seed: int = 0, batch: int = 1,
            policy_file_a: str | Path | None = None, policy_file_b: str | Path | None = None,
            on_pair: Callable[..., None] | None = None) -> Comparison:
    """A sequential comparison of a and b on `task` (benchmark.stats.sequential; docs/sequential.md): pairs
    of trials in the design's seeded order of the plan's slots, evaluated `batch` pairs at a time until the
    test decides. `design`: a SequentialDesign or its fields as a dict (test, alpha, power, max_pairs, effect,
    alternative, order_seed); default STEP at 0.05, power 0.8 at a 0.2 difference, 48 pairs, two-sided.
    `result.decision.state` is "a_better", "b_better" or "undecided"; `result.to_dict()` the record.

    >>> r = compare("expert", fit.policy, "GraspCube", {"test": "step", "alpha": 0.05, "power": 0.8,
    ...             "max_pairs": 48, "effect": 0.2})  # doctest: +SKIP
    >>> r.decision.state, r.stopped_at  # doctest: +SKIP
    ('a_better', 9)
    """
    from benchmark.stats.sequential import SequentialDesign as Design
    from benchmark.study.comparison import compare as run_comparison
    from benchmark.study.comparison import sequential_design
    from tasks.registry import get_task

    spec = get_task(task)
    if design is None:
        design = {"test": "step", "alpha": 0.05, "power": 0.8, "max_pairs": 48, "effect": 0.2}
    if not isinstance(design, Design):
        design = sequential_design(design, "design")
    names = tuple(p if isinstance(p, str) else str(p) if isinstance(p, Path) else type(p).__name__
                  for p in (policy_a, policy_b))
    return run_comparison(_policy(policy_a, spec, policy_file_a), _policy(policy_b, spec, policy_file_b), spec.name,
                          design, eval_seed=seed, batch=batch, names=names, on_pair=on_pair)


def run_study(study: str | Path | Study, *, results_dir: str | Path = "results", tracking_uri: str | None = None,
              executor: str = "local", workers: int | None = None, experiments: tuple[str, ...] = (),
              data: str | None = None, address: str | None = None,
              allow_policy_modules: tuple[str, ...] = ()) -> Summary:
    """Run a study (a shipped name, a .toml path or a loaded Study): its unfinished cells trained, evaluated
    and logged to MLflow (default: the SQLite store under `results_dir`). `summary.ok` says whether every cell
    finished. `address`: a Ray cluster's (`executor="ray"`). `allow_policy_modules`: the modules the study's
    `module:factory` policies may come from (the command line's --allow-policy-module; installed policies
    need none).

    >>> run_study("smoke", results_dir="/tmp/ccil").ok  # doctest: +SKIP
    True
    """
    from benchmark.execution.executor import make_executor
    from benchmark.running.invocation import run_study as run
    from benchmark.study.design import Study, load_study

    loaded = study if isinstance(study, Study) else load_study(study, data_path=data,
                                                               allow_policy_modules=allow_policy_modules)
    if experiments:
        loaded = loaded.select(experiments)
    return run(loaded, tracking_uri=tracking_uri, results_dir=Path(results_dir),
               executor=make_executor(executor, workers, address))


def build_report(study: str, *, results_dir: str | Path = "results", tracking_uri: str | None = None,
                 out: str | Path | None = None) -> Path:
    """Write the study's PDF report from its record (default <results_dir>/reports/<study>.pdf); its path.

    >>> build_report("smoke", results_dir="/tmp/ccil")  # doctest: +SKIP
    PosixPath('/tmp/ccil/reports/smoke.pdf')
    """
    from benchmark.record.tracking import resolve_tracking_uri
    from reports import build_report as build

    out = Path(out) if out is not None else Path(results_dir) / "reports" / f"{study}.pdf"
    return build(study, resolve_tracking_uri(tracking_uri, Path(results_dir)), out)


def claims_text(study: str, *, results_dir: str | Path = "results", tracking_uri: str | None = None) -> str:
    """The study's primary claims as the report's first page states them, as a Markdown table ("" without
    a record or claims).

    >>> print(claims_text("quick", results_dir="/tmp/ccil"))  # doctest: +SKIP
    """
    from benchmark.record.tracking import resolve_tracking_uri
    from reports import claims_text as text

    return text(study, resolve_tracking_uri(tracking_uri, Path(results_dir)))


def read_record(study: str, *, results_dir: str | Path = "results", tracking_uri: str | None = None) -> Record:
    """The study's record as the reports read it: `record.cells` (one row per finished cell: params,
    metrics, tags), `record.agents`, `record.trials` (one row per trial), all pandas DataFrames.

    >>> read_record("smoke", results_dir="/tmp/ccil").cells["method"].tolist()  # doctest: +SKIP
    ['bc', 'noise_bc', 'ccil']
    """
    from benchmark.record.tracking import resolve_tracking_uri
    from reports.record import load_record

    return load_record(study, resolve_tracking_uri(tracking_uri, Path(results_dir)))
