"""A study's declared analysis: its primary claims, fixed in the study file before the run, and their tests.

    reference = "bc"                  # top level: the method every comparison is against (default "bc")
    [analysis]                        # optional defaults for every claim below
    alpha = 0.05
    family = "primary"
    [[analysis.claim]]
    name = "ccil_over_sizes"
    methods = ["ccil", "noise_bc"]    # each compared with the reference
    reference = "bc"                  # default: the study's reference
    experiments = ["data_ablation"]   # whose agent cells the claim uses (one config per method)
    pooled_over = "num_demos"         # the factor averaged within each replicate (the ablation's sizes)
    per_task = true                   # one test per task ...
    overall = true                    # ... and one over all the claim's tasks (default: when it has several)
    test = "pooled_t"                 # or "sign_flip" (its exact companion, reported beside it either way)
    against = "authors"               # optional: a difference of differences, (method - reference) here minus the
                                      # same in that experiment, replicate by replicate (tasks scored by return)
    alpha = 0.05
    family = "primary"                # Holm's adjusted p is taken over every test of the claims in a family

A replicate is one training seed on its data seed (`data_seed = "per_seed"`: seed r on data seed r, so a
claim covers which demonstrations were drawn as well), evaluated on one evaluation seed shared by its cells
(`eval_seed = "per_seed"`: seed r on evaluation seed r, so it covers the trial noise drawn too). The test (the
task's score kind's `compare_pooled`: `statistics.compare_pooled_rates`, for returns `compare_pooled_means`): per
replicate, the mean over the pooled levels (a task's sizes; for `overall`, every task's sizes) of the paired differences method - reference, then the paired t over replicates, which
holds its level however a seed's effect persists across the sizes (tests/test_statistics_simulation.py).
Only replicates with every pair finished count. A claim's cells are recorded with the analysis's identity
(`identity`, the cell runs' `ccil_bench.analysis` tag), so a report can tell a claim declared before the
first cell from one written after; `exploratory` derives the same tests for a record that declared none,
labelled post hoc.

A claim `against` another experiment tests what the experiments' one difference does to the comparison: per
replicate (method - reference in the claim's experiments) - (method - reference in `against`), so a factor
changed in one experiment is tested against the experiment without it (a reference cell both share cancels).
Each test also carries, for tasks scored by return, the per-replicate means of both methods' mean returns
with their SD over replicates at ddof 0 (`seed_means`: the CCIL authors' statistic, mean over episodes, then
mean +- np.std over seeds), and the replicates whose paired cells ran on different platforms (`mixed`:
`CellScore.platform`, the numerics' platform key) with the test repeated without them (`within`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from benchmark import names
from benchmark.stats import power as pw
from benchmark.stats import statistics as st
from benchmark.stats.scores import get_score_kind
from benchmark.study.identity import stable_hash, to_jsonable

DEFAULT_REFERENCE = "bc"
DEFAULT_FAMILY = "primary"
EXPLORATORY_FAMILY = "exploratory"
TESTS = {"pooled_t": st.POOLED_T_TEST, "sign_flip": st.SIGN_FLIP_TEST}
POOLED_FACTORS = ("num_demos",)
ALL_TASKS = "all tasks"

_ANALYSIS_KEYS = {
    "alpha": "float in (0, 0.5]: the default significance level of every claim",
    "family": "the default family of every claim (Holm's adjustment is over a family's tests)",
    "claim": "array of tables [[analysis.claim]]",
}
_CLAIM_KEYS = {
    "name": "the claim's name (unique in the analysis)",
    "methods": "non-empty list of methods, each compared with the reference",
    "reference": "the method they are compared with (default: the study's reference)",
    "experiments": "non-empty list of the study's agent experiments whose cells the claim uses",
    "pooled_over": f"the factor averaged within each replicate: {', '.join(POOLED_FACTORS)}",
    "per_task": "bool: one test per task (default true)",
    "overall": "bool: one test over all the claim's tasks (default: true when it has several)",
    "test": f"{', '.join(TESTS)} (default pooled_t)",
    "alpha": "float in (0, 0.5] (default: [analysis].alpha, else 0.05)",
    "family": "the family whose tests Holm's adjustment is over (default: [analysis].family, else 'primary')",
    "against": "an agent experiment: test (method - reference) minus the same in that experiment, per replicate "
               "(a difference of differences; tasks scored by return)",
}


@dataclass(frozen=True)
class Claim:
    """One declared claim: its methods against the reference, pooled over a factor, per task and/or overall."""

    name: str
    methods: tuple[str, ...]
    reference: str
    experiments: tuple[str, ...]
    pooled_over: str = "num_demos"
    per_task: bool = True
    overall: bool | None = None  # None: when the claim has several tasks
    test: str = "pooled_t"
    alpha: float = pw.ALPHA
    family: str = DEFAULT_FAMILY
    against: str = ""  # an experiment: the test is the difference of the differences (see the module docstring)


@dataclass(frozen=True)
class Analysis:
    claims: tuple[Claim, ...] = ()
    identity: str = ""  # a hash of the table as written (with the study's reference); "": none declared
    declared: bool = True  # False: derived after the fact (`exploratory`)


def identity(raw_analysis: Mapping[str, Any] | None, reference: str) -> str:
    """The analysis's identity, recorded on every cell run: what it declares, not how the file spells it."""
    if not raw_analysis:
        return ""
    return stable_hash({"reference": reference, "analysis": to_jsonable(raw_analysis)})


def parse(raw: Any, reference: str, error: Callable[[str, str], Exception]) -> Analysis:
    """The `[analysis]` table, checked field by field (`error(where, message)` makes the exception to raise);
    what needs the expanded study (experiments, methods, replicates) is checked by `check`."""
    if raw is None:
        return Analysis()
    if not isinstance(raw, dict):
        raise error("analysis", f"must be a table, got {raw!r}")
    _keys(raw, _ANALYSIS_KEYS, "analysis", error)
    alpha = _alpha(raw.get("alpha", pw.ALPHA), "analysis.alpha", error)
    family = _name(raw.get("family", DEFAULT_FAMILY), "analysis.family", error)
    claims_raw = raw.get("claim")
    if not isinstance(claims_raw, list) or not claims_raw:
        raise error("analysis.claim", "missing; give at least one [[analysis.claim]] block")
    claims: list[Claim] = []
    for i, c in enumerate(claims_raw):
        where = f"analysis.claim[{i}]"
        if not isinstance(c, dict):
            raise error(where, f"must be a table, got {c!r}")
        _keys(c, _CLAIM_KEYS, where, error)
        for key in ("name", "methods", "experiments"):
            if key not in c:
                raise error(f"{where}.{key}", f"missing; {_CLAIM_KEYS[key]}")
        name = _name(c["name"], f"{where}.name", error)
        if name in {x.name for x in claims}:
            raise error(f"{where}.name", f"claim {name!r} appears twice")
        where = f"analysis.claim {name!r}"
        ref = _name(c.get("reference", reference), f"{where}.reference", error)
        methods = tuple(_names(c["methods"], f"{where}.methods", error))
        if ref in methods:
            raise error(f"{where}.methods", f"{ref!r} is the claim's reference; list the methods compared with it")
        pooled = c.get("pooled_over", POOLED_FACTORS[0])
        if pooled not in POOLED_FACTORS:
            raise error(f"{where}.pooled_over", f"got {pooled!r}; allowed: {', '.join(POOLED_FACTORS)}")
        test = c.get("test", "pooled_t")
        if test not in TESTS:
            raise error(f"{where}.test", f"got {test!r}; allowed: {', '.join(TESTS)}")
        flags = {}
        for key in ("per_task", "overall"):
            if key in c and not isinstance(c[key], bool):
                raise error(f"{where}.{key}", f"got {c[key]!r}; allowed: true, false")
            flags[key] = c.get(key)
        if flags["per_task"] is False and flags["overall"] is False:
            raise error(where, "per_task and overall are both false: the claim tests nothing")
        experiments = tuple(_names(c["experiments"], f"{where}.experiments", error))
        against = _name(c["against"], f"{where}.against", error) if "against" in c else ""
        if against in experiments:
            raise error(f"{where}.against", f"{against!r} is one of the claim's experiments; name another")
        claims.append(Claim(name, methods, ref, experiments, pooled, flags["per_task"] is not False, flags["overall"],
                            test, _alpha(c.get("alpha", alpha), f"{where}.alpha", error),
                            _name(c.get("family", family), f"{where}.family", error), against))
    alphas: dict[str, float] = {}
    for claim in claims:
        if alphas.setdefault(claim.family, claim.alpha) != claim.alpha:
            raise error(f"analysis.claim {claim.name!r}.alpha", f"{claim.alpha} differs from the {alphas[claim.family]} "
                        f"of another claim of family {claim.family!r}; one family, one alpha")
    return Analysis(tuple(claims), identity(raw, reference))


def check(analysis: Analysis, cells: Sequence[Any], score_kind: Callable[[str], str],
          error: Callable[[str, str], Exception]) -> Analysis:
    """Each claim against the expanded study: its experiments are agent experiments holding its methods and
    reference, one config per method and cell, at least 2 replicates, and an overall test only over tasks
    scored alike. Returns the analysis with `overall` resolved."""
    from benchmark import names

    out = []
    for claim in analysis.claims:
        where = f"analysis.claim {claim.name!r}"
        mine = []
        for experiment in (*claim.experiments, *([claim.against] if claim.against else [])):
            of = [c for c in cells if experiment in c.experiments]
            if not of:
                known = sorted({e for c in cells for e in c.experiments})
                raise error(f"{where}.experiments", f"no experiment {experiment!r}; allowed: {', '.join(known)}")
            if any(c.kind != names.CELL_KIND_AGENT for c in of):
                raise error(f"{where}.experiments", f"{experiment!r} is not an agent experiment (kind 'agent')")
            present = {c.method for c in of}
            for method in (claim.reference, *claim.methods):
                if method not in present:
                    raise error(f"{where}.methods" if method != claim.reference else f"{where}.reference",
                                f"{method!r} is not a method of experiment {experiment!r} "
                                f"({', '.join(sorted(present))})")
            if experiment != claim.against:
                mine += [c for c in of if c.method in (claim.reference, *claim.methods)]
        seen: dict[tuple, Any] = {}
        for c in mine:
            key = (c.method, *_pair_key(c))
            if key in seen and seen[key].cell_id != c.cell_id:
                raise error(f"{where}.experiments", f"{c.method} has several configs at {c.task} demos={c.num_demos} "
                            f"seed={c.seed}: a claim compares one config per method (not a grid experiment)")
            seen[key] = c
        replicates = {(c.seed, c.data_seed) for c in mine}
        if len(replicates) < 2:
            raise error(f"{where}.experiments", f"{len(replicates)} replicate (training seed): a claim about a "
                        "method needs at least 2")
        tasks = sorted({c.task for c in mine})
        overall = claim.overall if claim.overall is not None else len(tasks) > 1
        kinds = {score_kind(t) for t in tasks}
        if claim.against and not all(get_score_kind(k).differences_of_differences for k in kinds):
            raise error(f"{where}.against", "a difference of differences is tested on tasks scored by return only "
                        "(the success test's binomial floor is for one difference of rates)")
        if overall and len(kinds) > 1:
            raise error(f"{where}.overall", f"its tasks are scored differently ({', '.join(sorted(kinds))}): "
                        "pool tasks scored alike only")
        out.append(dataclasses.replace(claim, overall=overall))
    return dataclasses.replace(analysis, claims=tuple(out))


def read(study_text: str) -> Analysis:
    """The analysis of a study file's text as recorded (structure checked only: the record, not this checkout's
    registries, says what ran). InputError if it cannot be read."""
    import tomllib

    from tasks.errors import InputError

    try:
        raw = tomllib.loads(study_text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"the recorded study file is not valid TOML: {exc}") from None
    return parse(raw.get("analysis"), raw.get("reference", DEFAULT_REFERENCE),
                 lambda where, message: InputError(f"the recorded study file: {where}: {message}"))


# --- evaluation ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class CellScore:
    """One finished agent cell's score, as the claims need it (from a record or an export)."""

    cell_id: str
    task: str
    method: str
    num_demos: int
    seed: int
    data_seed: int
    eval_seed: int
    experiments: tuple[str, ...]
    score: float  # success rate, or mean return
    n_trials: int
    kind: str = "success"  # or "return"
    platform: str = ""  # the numerics' platform key it ran on (names.T_PLATFORM); "": not known


def cell_score(cell: Any, experiments: Sequence[str], metrics: Mapping[str, float], kind: str,
               platform: str = "") -> CellScore:
    """A cell's score from its metrics (n_success / n_trials, or mean_return); `cell` has the cell's fields
    (a study Cell, or a record row as a namespace); `platform`: where it ran (names.T_PLATFORM)."""
    score, n = get_score_kind(kind).cell_score(metrics)
    return CellScore(str(cell.cell_id), str(cell.task), str(cell.method), int(cell.num_demos), int(cell.seed),
                     int(cell.data_seed), int(cell.eval_seed), tuple(experiments), score, n, kind, str(platform or ""))


@dataclass(frozen=True)
class ClaimTest:
    """One test of a claim: one method against the reference on one task (or all the claim's tasks)."""

    claim: str
    family: str
    method: str
    reference: str
    task: str  # a task, or ALL_TASKS
    kind: str  # "success" (differences in rate) or "return"
    levels: tuple[tuple[str, int], ...]  # the pooled (task, num_demos)
    replicates: tuple[tuple[int, int], ...]  # (training seed, data seed) with every pair finished
    data_seeds: tuple[int, ...]
    eval_seeds: tuple[int, ...]
    test: str
    alpha: float
    comparison: st.PooledComparison | None  # None: fewer than 2 complete replicates
    p_adjusted: float = math.nan
    family_size: int = 0
    detectable: float | None = None  # the smallest mean pooled gain detected with power 0.8 at this spread
    cells: tuple[str, ...] = ()  # the ids of the cells it reads: both methods at its levels, its complete replicates
    against: str = ""  # the experiment whose difference is subtracted (Claim.against)
    seed_means: tuple[tuple[str, float, float], ...] = ()  # return tasks: (method, mean, SD ddof 0) over replicates
    mixed: tuple[tuple[int, int], ...] = ()  # complete replicates whose paired cells ran on different platforms
    within: st.PooledComparison | None = None  # the test without the `mixed` replicates (None: fewer than 2 left)

    @property
    def p(self) -> float:
        if self.comparison is None:
            return math.nan
        return self.comparison.p_sign_flip if self.test == st.SIGN_FLIP_TEST else self.comparison.p_value

    @property
    def covers(self) -> str:
        """What the replicates vary: training seeds only, or the demonstrations (and trial noise) drawn as well."""
        data, evals = _ints(self.data_seeds), _ints(self.eval_seeds)
        if len(set(self.eval_seeds)) > 1:
            if len(set(self.data_seeds)) > 1:
                return f"training seeds, data draws and evaluation draws (data seeds {data}; evaluation seeds {evals})"
            return f"training seeds and evaluation draws (every replicate on data seed {data}; evaluation seeds {evals})"
        if len(set(self.data_seeds)) > 1:
            return f"training seeds and data draws (data seeds {data})"
        return f"training seeds only (every replicate on data seed {data}, evaluation seed {evals})"


def _ints(values: Iterable[int]) -> str:
    return ", ".join(str(v) for v in sorted(set(values)))


def _pair_key(c: Any) -> tuple:
    return (c.task, c.num_demos, c.seed, c.data_seed, c.eval_seed)


def evaluate(analysis: Analysis, scores: Sequence[CellScore]) -> list[ClaimTest]:
    """Every test of every claim, in the analysis's order, Holm-adjusted within each family over all its tests
    (every claim of the family counted). A test not yet computable (fewer than 2 complete replicates) whose
    method has cells in its scope enters at p = 1: Holm's adjusted p never falls when any p rises, so an interim
    p Holm bounds the final one whatever the missing tests give, and a claim significant on a part of the record
    stays so on the whole. A test whose method has no cell in its scope is no test of this record."""
    tests: list[ClaimTest] = []
    by_family: dict[str, list[int]] = {}  # the tests each family's adjustment is over
    for claim in analysis.claims:
        mine = [s for s in scores if set(s.experiments) & set(claim.experiments)]
        tasks = sorted({s.task for s in mine})
        overall = claim.overall if claim.overall is not None else len(tasks) > 1
        for method in claim.methods:
            scopes = [(t, [t]) for t in tasks] if claim.per_task else []
            scopes += [(ALL_TASKS, tasks)] if overall and tasks else []
            for label, scope in scopes:
                in_scope = [s for s in mine if s.task in scope]
                base = [s for s in scores if claim.against in s.experiments and s.task in scope] if claim.against else []
                test = _test(claim, method, scope, in_scope, label, base)
                # post hoc, the family is what could be computed: nothing was declared that a missing test would keep
                declared_and_started = (claim.family != EXPLORATORY_FAMILY
                                        and any(s.method == method for s in in_scope))
                if test.comparison is not None or declared_and_started:
                    by_family.setdefault(claim.family, []).append(len(tests))
                tests.append(test)
    for members in by_family.values():
        adjusted = st.holm([1.0 if tests[i].comparison is None else tests[i].p for i in members])
        for i, p in zip(members, adjusted, strict=True):
            if tests[i].comparison is not None:
                tests[i] = dataclasses.replace(tests[i], p_adjusted=p, family_size=len(members))
    return tests


def _keyed(claim: Claim, method: str, scores: Sequence[CellScore]) -> dict[tuple, CellScore]:
    """The scores of `method` and the claim's reference by (method, pair key), one cell each."""
    by_key: dict[tuple, CellScore] = {}
    for s in scores:
        if s.method in (method, claim.reference):
            key = (s.method, *_pair_key(s))
            if key in by_key and by_key[key].cell_id != s.cell_id:
                raise ValueError(f"claim {claim.name!r}: {s.method} has several cells at {s.task} "
                                 f"demos={s.num_demos} seed={s.seed}; a claim compares one config per method")
            by_key[key] = s
    return by_key


def _test(claim: Claim, method: str, scope: list[str], scores: list[CellScore], task: str,
          against: Sequence[CellScore] = ()) -> ClaimTest:
    by_key = _keyed(claim, method, scores)
    keyed = [by_key, _keyed(claim, method, against)] if claim.against else [by_key]
    levels = sorted({(s.task, s.num_demos) for s in by_key.values()})
    eval_seeds = sorted({s.eval_seed for s in by_key.values()})
    # Each replicate's evaluation seed: the one its cells share (one per study, or its own with "per_seed");
    # a replicate whose cells were evaluated on several is no pairing and is left out.
    evals: dict[tuple[int, int], set[int]] = {}
    for s in by_key.values():
        evals.setdefault((s.seed, s.data_seed), set()).add(s.eval_seed)
    replicate_eval = {rep: next(iter(seeds)) for rep, seeds in evals.items() if len(seeds) == 1}
    replicates = []
    for rep, e in sorted(replicate_eval.items()):
        if all((m, t, n, rep[0], rep[1], e) in k for k in keyed for t, n in levels for m in (method, claim.reference)):
            replicates.append(rep)
    kind = next((s.kind for s in by_key.values()), "success")
    # Untested yet: every cell it has so far (what it will read); tested: the cells of its complete replicates
    every = tuple(sorted({s.cell_id for k in keyed for s in k.values()}))
    base = ClaimTest(claim.name, claim.family, method, claim.reference, task, kind, tuple(levels), tuple(replicates),
                     tuple(sorted({d for _, d in replicates})), tuple(eval_seeds), TESTS[claim.test], claim.alpha, None,
                     cells=every, against=claim.against)
    if len(replicates) < 2:
        return base
    complete = set(replicates)
    pooled = tuple(sorted({s.cell_id for k in keyed for s in k.values() if (s.seed, s.data_seed) in complete}))

    def grid(k: dict[tuple, CellScore], m: str, reps: Sequence[tuple[int, int]]) -> np.ndarray:
        return np.array([[k[(m, t, n, r, d, replicate_eval[(r, d)])].score for t, n in levels] for r, d in reps])

    def pair(reps: Sequence[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray]:
        """(a, b) whose pooled difference a - b is the test's: method - reference, less the same in `against`."""
        a, b = grid(by_key, method, reps), grid(by_key, claim.reference, reps)
        if claim.against:
            a, b = a + grid(keyed[1], claim.reference, reps), b + grid(keyed[1], method, reps)
        return a, b

    def platforms(r: tuple[int, int], t: str, n: int) -> set[str]:
        """The known platforms of the cells one level's difference reads (its pair; with `against`, both pairs)."""
        return {k[(m, t, n, *r, replicate_eval[r])].platform for k in keyed for m in (method, claim.reference)} - {""}

    # Pairs across platforms: a replicate one of whose levels' differences reads cells of two platforms
    mixed = tuple(r for r in replicates if any(len(platforms(r, t, n)) > 1 for t, n in levels))
    a, b = pair(replicates)
    scored = get_score_kind(kind)
    n_trials = min(s.n_trials for s in by_key.values())
    comparison = scored.compare_pooled(a, b, n_trials)
    floor = scored.pooled_floor(b, n_trials)
    # The observed spread, which shared trial noise makes smaller than two independent agents' binomial noise;
    # only where every replicate's difference is the same (no spread seen) does the binomial noise stand in.
    sd = comparison.sd if comparison.sd > 1e-12 else floor
    detectable = None
    if claim.test != "sign_flip" or 2.0 / 2 ** len(replicates) < claim.alpha:
        detectable = pw.t_detectable_difference(len(replicates), sd, claim.alpha) if sd > 0 else 0.0
    within = None
    rest = [r for r in replicates if r not in mixed]
    if mixed and len(rest) >= 2:
        within = scored.compare_pooled(*pair(rest), n_trials)
    seed_means: tuple[tuple[str, float, float], ...] = ()
    if scored.seed_means:  # the CCIL authors' statistic: mean over episodes (a cell's score), then over seeds
        seed_means = tuple((m, float(g.mean()), float(np.std(g, ddof=0)))
                           for m in (method, claim.reference) for g in [grid(by_key, m, replicates).mean(axis=1)])
    return dataclasses.replace(base, comparison=comparison, detectable=detectable, cells=pooled, mixed=mixed,
                               within=within, seed_means=seed_means)


def exploratory(scores: Sequence[CellScore], reference: str = DEFAULT_REFERENCE,
                method_order: Sequence[str] = ()) -> Analysis:
    """The same tests for a record that declared none, chosen after the fact (so: exploratory, never primary):
    every agent experiment with the reference, one config per method and at least 2 complete replicates,
    each other method against the reference pooled over the sizes per task and over all tasks scored alike."""
    experiments: dict[str, list[CellScore]] = {}
    for s in scores:
        for e in s.experiments:
            experiments.setdefault(e, []).append(s)
    kept: dict[str, list[str]] = {}
    for name, cells in sorted(experiments.items()):
        methods = {s.method for s in cells}
        keys = [(s.method, *_pair_key(s)) for s in cells]
        if reference not in methods or len(methods) < 2 or len(set(keys)) != len(keys):
            continue
        claim = Claim(name, tuple(sorted(methods - {reference})), reference, (name,), family=EXPLORATORY_FAMILY)
        if any(_test(claim, m, sorted({s.task for s in cells}), cells, "").comparison is not None
               for m in claim.methods):
            kept.setdefault(cells[0].kind, []).append(name)
    order = {m: i for i, m in enumerate(method_order)}
    claims = []
    for kind, names_ in sorted(kept.items()):
        base = EXPLORATORY_FAMILY if len(kept) == 1 else f"{EXPLORATORY_FAMILY}_{kind}"
        pooled = [s for s in scores if set(s.experiments) & set(names_)]
        keys = [(s.method, *_pair_key(s)) for s in pooled]
        # Experiments that each run one config per method but different ones at the same place (e.g. two
        # configurations of one study) cannot pool: a claim each.
        groups = [(base, names_)] if len(set(keys)) == len(keys) else [(f"{base}_{n}", [n]) for n in names_]
        for name, group in groups:
            methods = sorted({s.method for s in scores if set(s.experiments) & set(group)} - {reference},
                             key=lambda m: (order.get(m, len(order)), m))
            claims.append(Claim(name, tuple(methods), reference, tuple(group), family=EXPLORATORY_FAMILY))
    return Analysis(tuple(claims), "", declared=False)


def _keys(table: Mapping[str, Any], allowed: Mapping[str, str], where: str,
          error: Callable[[str, str], Exception]) -> None:
    for key in table:
        if key not in allowed:
            raise error(f"{where}.{key}", f"unknown field; allowed: {', '.join(allowed)}")


def _alpha(value: Any, where: str, error: Callable[[str, str], Exception]) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0 < value <= 0.5:
        raise error(where, f"got {value!r}; allowed: a number in (0, 0.5]")
    return float(value)


def _name(value: Any, where: str, error: Callable[[str, str], Exception]) -> str:
    if not names.is_plain_name(value):
        raise error(where, f"got {value!r}; allowed: {names.PLAIN_NAME_RULE}")
    return value


def _names(value: Any, where: str, error: Callable[[str, str], Exception]) -> list[str]:
    if not isinstance(value, list) or not value:
        raise error(where, f"must be a non-empty list, got {value!r}")
    out = [_name(v, where, error) for v in value]
    if len(set(out)) != len(out):
        raise error(where, f"repeated values in {value!r}")
    return out


# --- what the declared claims can detect (`plan STUDY`) --------------------------------------------------------

ASSUMED_RHO = 0.5  # before a record shows the spread: a seed's effect half shared across a task's sizes


def describe_power(study: Any, finished: Mapping[str, Any], n_trials: int = 48, effect: float = 0.15,
                   return_effect: float | None = None, return_sd: float | None = None,
                   pooled_sd: float | None = None) -> str:
    """Text for `plan STUDY`: per test of the study's declared claims, the replicates the design has, the
    smallest pooled gain they detect with power 0.8 (before the Holm adjustment), and the replicates a wanted
    pooled gain needs, at the spread of that test's own per-replicate pooled differences in the record (for a
    test over all tasks, the pooled one's), else assumed: seed SD 0.10, rho 0.5 within a task's sizes and
    independent across tasks, BC at 50%. A success claim's wanted gain is `effect` (in rate); a return claim's
    is one SD of its per-replicate pooled difference (returns have no common scale), stated in return as well
    where the record gives the SD; `return_effect` (in return) is the wanted gain instead, and `return_sd` the SD
    assumed where the record has none (e.g. the spread of an earlier record's test); `pooled_sd` (in rate) is that
    SD for a success claim, in place of the assumed spread."""
    from benchmark import names
    from tasks.registry import get_task

    if not study.analysis.claims:
        return "primary claims: none declared (no [analysis] in the study file): every test is secondary"

    def kind(task: str) -> str:
        return get_task(task).score_kind

    agents = [c for c in study.cells if c.kind == names.CELL_KIND_AGENT]
    design = [CellScore(c.cell_id, c.task, c.method, c.num_demos, c.seed, c.data_seed, c.eval_seed, c.experiments,
                        0.0, n_trials, kind(c.task)) for c in agents]
    record = [cell_score(c, c.experiments, finished[c.cell_id].data.metrics, kind(c.task)) for c in agents
              if c.cell_id in finished]
    seen = {(t.claim, t.method, t.task): t for t in evaluate(study.analysis, record)}
    lines = [f"power of the declared claims (pooled t over replicates, power {pw.POWER}, at each claim's alpha before "
             "Holm's adjustment; benchmark.study.analysis):"]
    for t in evaluate(study.analysis, design):
        k = len(t.replicates)
        pair = f"{t.method} - {t.reference}"
        pair = f"({pair}) - (same in {t.against})" if t.against else pair
        head = f"  {t.claim}: {pair} on {t.task} ({len(t.levels)} pooled cells, {k} replicates)"
        got = seen.get((t.claim, t.method, t.task))
        measured = got is not None and got.comparison is not None and got.comparison.sd > 0
        if t.kind == "return":
            # in SDs of the per-replicate pooled difference; the record's SD (or the one given) in return as well
            sd = got.comparison.sd if measured else return_sd
            where = (f"the record's spread ({got.comparison.n_replicates} replicates)" if measured else
                     "no spread in the record yet: the SD given" if sd else
                     "no spread in the record yet: in SDs of the per-replicate pooled difference")
            detects = pw.t_detectable_difference(k, 1.0, t.alpha) if k >= 2 else None
            gain = return_effect / sd if return_effect and sd else 1.0
            needed = pw.t_replicates_needed(gain, 1.0, t.alpha)
            spread = f"{sd:.0f} return" if sd else "1 SD"
            reach = ("fewer than 2 replicates" if detects is None else
                     f"detects +{detects:.2f} SD{_in_return(detects, sd)}")
            wanted = f"+{gain:.2f} SD{_in_return(gain, sd)}" if return_effect and sd else f"+1 SD{_in_return(1.0, sd)}"
        else:
            if measured:
                sd, where = got.comparison.sd, f"the record's spread ({got.comparison.n_replicates} replicates)"
            elif pooled_sd:
                sd, where = pooled_sd, "no spread in the record yet: the SD given"
            else:
                blocks = [sum(1 for task, _ in t.levels if task == one) for one in sorted({x for x, _ in t.levels})]
                sd = pw.pooled_difference_sd([pw.DEFAULT_BASE_RATE] * len(t.levels), n_trials, pw.DEFAULT_SEED_SD,
                                             ASSUMED_RHO, blocks)
                across = ", independent across tasks" if len(blocks) > 1 else ""
                where = f"assumed spread (seed SD {pw.DEFAULT_SEED_SD:.2f}, rho {ASSUMED_RHO}{across}, BC at 50%)"
            detects = pw.t_detectable_difference(k, sd, t.alpha) if k >= 2 else None
            needed = pw.t_replicates_needed(effect, sd, t.alpha)
            spread = f"{100 * sd:.2f} pts"
            reach = ("fewer than 2 replicates" if detects is None else "detects no gain up to +100 pts"
                     if detects > 1.0 else f"detects +{100 * detects:.1f} pts")
            wanted = f"+{100 * effect:.0f} pts"
        lines.append(f"{head}: SD of the pooled difference {spread} ({where}); {reach}; {wanted} needs "
                     + (f"{needed} replicates" if needed else f"more than {pw.MAX_SEEDS} replicates"))
    return "\n".join(lines)


def _in_return(sds: float, sd: float | None) -> str:
    """' (= +N return)' for a gain of `sds` SDs where the record gives the SD, else ''."""
    return "" if sd is None else f" (= {sds * sd:+.0f} return)"
