"""The report's first page: the primary claims the study file declared before the run, tested as declared.

Three cases, said in the page's title:
- the record's study file declares an `[analysis]` and every agent cell was run under it (the cells' analysis
  tag): "Primary claims (declared in the study file before the run)";
- it declares one that differs from what some cells (the first ones, typically) were run under, or that they
  were run without: the same tests, titled and marked as declared after the run began, not primary;
- it declares none: the pooled tests of the record's data ablations (`benchmark.study.analysis.exploratory`), titled
  exploratory (post hoc), never primary.
Everything after this page is secondary.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

from matplotlib.figure import Figure

from benchmark import names
from benchmark.study import analysis as an
from tasks.errors import InputError

from .record import Record

PRIMARY = "Primary claims (declared in the study file before the run)"
LATE = "Claims declared after the run began (NOT primary: the study file's analysis changed)"
EXPLORATORY = "Exploratory (post hoc): pooled comparisons the study file did not declare"

COLUMNS = ["claim", "comparison", "task", "pooled", "n", "mean difference", "95% interval", "p", "p sign-flip",
           "p Holm", "detects (80%)"]
WIDTHS = [0.09, 0.1, 0.11, 0.07, 0.03, 0.1, 0.11, 0.12, 0.07, 0.1, 0.1]


@dataclass(frozen=True)
class Claims:
    """What the record's study file declares and how it was tested."""

    title: str
    analysis: an.Analysis
    tests: list[an.ClaimTest]
    status: list[str]  # what the page must say about when the analysis was declared


def record_scores(record: Record) -> list[an.CellScore]:
    """Every finished agent cell's score, from its metrics (as the export's cells.csv has them)."""
    out = []
    for _, row in record.agents.iterrows():
        kind = record.score_kind(row[names.P_TASK])
        cell = SimpleNamespace(cell_id=row[names.T_CELL_ID], task=row[names.P_TASK], method=row[names.P_METHOD],
                               num_demos=row[names.P_NUM_DEMOS], seed=row[names.P_SEED],
                               data_seed=row[names.P_DATA_SEED], eval_seed=row[names.P_EVAL_SEED])
        out.append(an.cell_score(cell, row["experiments"], row, kind))
    return out


def record_claims(record: Record) -> Claims | None:
    """The claims of the record's study file (or, declaring none, the exploratory ones); None: nothing to test."""
    from baselines.registry import method_names

    status = []
    try:
        declared = an.read(record.study_file) if record.study_file.strip() else an.Analysis()
    except InputError as exc:
        declared = an.Analysis()
        status.append(f"The study file's [analysis] could not be read ({exc}); shown instead: exploratory tests.")
    scores = record_scores(record)
    if declared.claims:
        tags = record.agents[names.T_ANALYSIS] if names.T_ANALYSIS in record.agents else []
        other = sum(1 for t in tags if t != declared.identity)
        if other:
            status.append(f"{other} of the record's {len(tags)} agent cells were run under another [analysis] of the "
                          "study file, or before it declared one: the claims below were written or changed after the "
                          "run began, so they are not primary (a forking path: read them as exploratory).")
        analysis, title = declared, LATE if other else PRIMARY
    else:
        reference = _reference(record.study_file)
        analysis, title = an.exploratory(scores, reference, method_names()), EXPLORATORY
        status.append("The study file declares no [analysis]: these tests were chosen after seeing the record (post "
                      "hoc). They are exploratory, never primary; a claim needs a study file whose [analysis] is "
                      "fixed before its first cell runs.")
    if not analysis.claims:
        return None
    return Claims(title, analysis, an.evaluate(analysis, scores), status)


def _reference(study_text: str) -> str:
    import tomllib

    try:
        value = tomllib.loads(study_text).get("reference", an.DEFAULT_REFERENCE) if study_text else an.DEFAULT_REFERENCE
    except tomllib.TOMLDecodeError:
        return an.DEFAULT_REFERENCE
    return value if isinstance(value, str) else an.DEFAULT_REFERENCE


def format_difference(value: float, kind: str) -> str:
    return f"{value:+.0f}" if kind == "return" else f"{100 * value:+.2f} pts"


def format_p(p: float) -> str:
    return "-" if p != p else f"{p:.2g}" if p >= 0.0001 else f"{p:.1e}"


def test_row(t: an.ClaimTest) -> list[str]:
    """One test as the page's (and docs/results.md's) table shows it."""
    sizes = len({n for _, n in t.levels})
    pooled = f"{len(t.levels)} cells" if t.task == an.ALL_TASKS else f"{sizes} size{'s' if sizes != 1 else ''}"
    lead = [t.claim, f"{t.method} - {t.reference}", t.task, pooled]
    m = t.comparison
    if m is None:
        return [*lead, str(len(t.replicates)), "fewer than 2 complete replicates", "", "", "", "", ""]
    unit = (lambda v: f"{v:+.0f}") if t.kind == "return" else (lambda v: f"{100 * v:+.1f}")
    detects = "none possible" if t.detectable is None else format_difference(t.detectable, t.kind).lstrip("+")
    return [*lead, str(m.n_replicates), format_difference(m.mean_difference, t.kind),
            f"{unit(m.ci_low)} to {unit(m.ci_high)}", f"{format_p(t.p)} ({t.test})", format_p(m.p_sign_flip),
            f"{format_p(t.p_adjusted)} (of {t.family_size})", detects]


def notes(claims: Claims) -> list[str]:
    families = sorted({(t.family, t.family_size, t.alpha) for t in claims.tests if t.family_size})
    untested = sorted({t.family for t in claims.tests} - {f for f, _, _ in families})
    holm = [f"'{f}' {m} tests at alpha {a:g}" for f, m, a in families]
    holm += [f"'{f}' none yet (no test of it has 2 complete replicates)" for f in untested]
    covers = sorted({f"{t.claim}: {t.covers}" for t in claims.tests if t.comparison is not None})
    covers = covers or ["nothing tested yet (every test has fewer than 2 complete replicates)"]
    return [
        *claims.status,
        "The test: per replicate (a training seed on its data seed), the mean over the pooled sizes (for 'all tasks': "
        "every task's sizes) of the paired differences method - reference, then the paired t-test over replicates "
        "(two-sided), its 95% interval, and the exact sign-flip test beside it (smallest possible p with k "
        "replicates: 2/2^k). It holds its level however a seed's effect persists across the sizes "
        "(tests/test_statistics_simulation.py). Mean differences are in points of success rate (or in return); n: "
        "the replicates with every pair of the test finished.",
        "p Holm: Holm's step-down adjustment over every test of the family: " + "; ".join(holm) + ".",
        "Detects (80%): the smallest mean pooled difference the t-test over this many replicates finds with power 0.8 "
        "at the spread of the per-replicate differences this record shows (noncentral t; benchmark.stats.power; the trials' "
        "binomial noise where every replicate's difference is equal), before the Holm adjustment.",
        "What each claim covers: " + "; ".join(covers) + ".",
        "Everything after this page is secondary: per-size and per-agent tables and figures test or describe one "
        "size, one agent or one config at a time and are not adjusted for this family.",
    ]


def claims_pages(record: Record, first: int = 2) -> tuple[list[Figure], list[str]]:
    """The pages right after the title: the declared claims (or the exploratory ones) as a table, and the title
    page's contents line for them (both empty when the record has nothing to test), from page `first`."""
    from .pages import table_pages

    claims = record_claims(record)
    if claims is None:
        return [], []
    pages = table_pages(claims.title, COLUMNS, [test_row(t) for t in claims.tests], notes(claims), WIDTHS)
    span = f"Page {first}" if len(pages) == 1 else f"Pages {first}-{first + len(pages) - 1}"
    return pages, [f"{span}: {claims.title}; everything after it is secondary."]
