"""The report's first page: the primary claims the study file declared before the run, tested as declared.

Judged per test: a test is primary only when every cell it reads (`ClaimTest.cells`: its task(s), the method
and the reference at the pooled sizes, its replicates) ran under the study file's `[analysis]` as last run (the
cells' analysis tag). A test reading a cell run under another analysis, or before one was declared, read results
recorded before the claim was: its row says "after N of its M cells ran" and it is exploratory. Cells no claim
reads demote nothing. The title:
- every test primary: "Primary claims (declared in the study file before the run)";
- some: primary claims, the tests marked late excluded from that status (`PARTLY`);
- none: declared after the run began, not primary (`LATE`);
- no `[analysis]` declared: the pooled tests of the record's data ablations (`benchmark.study.analysis.exploratory`),
  titled exploratory (post hoc), never primary.
Holm's family stays as declared (every declared test of the family, late ones included). Everything after this page
is secondary. `judge` is the one seam the PDF page and `reports.markdown` (an export's claims) share.

Two columns appear where they apply: for tasks scored by return, both methods' mean over replicates of their mean
returns +- the SD over replicates at ddof 0 (the CCIL authors' statistic, beside the paired test); where a test's
pairs ran on more than one platform (the cells' numerics platform key: another CPU vendor computes other last
bits, a training seed's spread), the replicates mixed and the same test without them.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from types import SimpleNamespace

from matplotlib.figure import Figure

from benchmark import names
from benchmark.stats.scores import get_score_kind
from benchmark.study import analysis as an
from tasks.errors import InputError

from .record import Record, study_reference

PRIMARY = "Primary claims (declared in the study file before the run)"
PARTLY = "Primary claims (declared before the run), except the tests marked late (NOT primary)"
LATE = "Claims declared after the run began (NOT primary: the study file's analysis changed)"
EXPLORATORY = "Exploratory (post hoc): pooled comparisons the study file did not declare"
BEFORE = "before the run"

COLUMNS = ["claim", "comparison", "task", "pooled", "n", "mean difference", "95% interval", "p", "p sign-flip",
           "p Holm", "detects (80%)"]
WIDTHS = [0.09, 0.1, 0.11, 0.07, 0.03, 0.1, 0.11, 0.12, 0.07, 0.1, 0.1]
DECLARED = "declared"  # the column a declared analysis adds: when each test's claim was declared
DECLARED_WIDTHS = [0.1, 0.08, 0.11, 0.06, 0.03, 0.09, 0.09, 0.09, 0.06, 0.08, 0.08, 0.13]
SEED_MEANS = "mean +- SD over seeds (ddof 0)"  # the column of tests on returns: the CCIL authors' statistic
MIXED = "pairs across platforms"  # the column of tests some of whose pairs ran on two platforms
EXTRA_WIDTH = 0.13


@dataclass(frozen=True)
class Claims:
    """What the record's study file declares and how it was tested."""

    title: str
    analysis: an.Analysis
    tests: list[an.ClaimTest]
    status: list[str]  # what the page must say about when the analysis was declared
    declared: list[str] | None = None  # per test: BEFORE, or "after N of its M cells ran"; None: none declared


def record_scores(record: Record) -> list[an.CellScore]:
    """Every finished agent cell's score, from its metrics (as the export's cells.csv has them)."""
    out = []
    for _, row in record.agents.iterrows():
        kind = record.score_kind(row[names.P_TASK])
        cell = SimpleNamespace(cell_id=row[names.T_CELL_ID], task=row[names.P_TASK], method=row[names.P_METHOD],
                               num_demos=row[names.P_NUM_DEMOS], seed=row[names.P_SEED],
                               data_seed=row[names.P_DATA_SEED], eval_seed=row[names.P_EVAL_SEED])
        out.append(an.cell_score(cell, row["experiments"], row, kind, row.get(names.T_PLATFORM, "")))
    return out


def record_claims(record: Record) -> Claims | None:
    """The claims of the record's study file (or, declaring none, the exploratory ones); None: nothing to test."""
    agents = record.agents
    tags = dict(zip(agents[names.T_CELL_ID], agents[names.T_ANALYSIS], strict=True)) if len(agents) else {}
    return judge(record.study_file, record_scores(record), tags)


def ran_before(cells: Iterable[str], tags: Mapping[str, str], identity: str) -> set[str]:
    """The `cells` that ran under another analysis than `identity`, or under none (tag "" or no tag)."""
    return {c for c in cells if tags.get(c, "") != identity}


def declared_when(test: an.ClaimTest, tags: Mapping[str, str], identity: str) -> str:
    """BEFORE when every cell the test reads ran under the declared analysis `identity`; else how many did not."""
    late = len(ran_before(test.cells, tags, identity))
    return BEFORE if not late else f"after {late} of its {len(test.cells)} cells ran"


def judge(study_text: str, scores: Sequence[an.CellScore], tags: Mapping[str, str]) -> Claims | None:
    """The claims of a study file's text (or, declaring none, the exploratory ones) tested on `scores`, each test
    judged primary or declared late by the analysis tags of the cells it reads (`tags`: cell id -> the identity
    of the analysis it ran under, "" for none); None: nothing to test."""
    from baselines.registry import method_names

    status = []
    try:
        declared = an.read(study_text) if study_text.strip() else an.Analysis()
    except InputError as exc:
        declared = an.Analysis()
        status.append(f"The study file's [analysis] could not be read ({exc}); shown instead: exploratory tests.")
    if not declared.claims:
        analysis = an.exploratory(scores, study_reference(study_text), method_names())
        status.append("The study file declares no [analysis]: these tests were chosen after seeing the record (post "
                      "hoc). They are exploratory, never primary; a claim needs a study file whose [analysis] is "
                      "fixed before its first cell runs.")
        return Claims(EXPLORATORY, analysis, an.evaluate(analysis, scores), status) if analysis.claims else None
    tests = an.evaluate(declared, scores)
    when = [declared_when(t, tags, declared.identity) for t in tests]
    late = [t for t, w in zip(tests, when, strict=True) if w != BEFORE]
    if late:
        read = ran_before({c for t in late for c in t.cells}, tags, declared.identity)
        status.append(
            f"Declared late (NOT primary): {_names(late)}. {len(read)} of the cells they read ran under another "
            "[analysis] of the study file, or before it declared one: their results were recorded before the claim "
            "was declared, so read these tests as exploratory (rerunning those cells would give the same bits: "
            "it would not make them primary).")
    unread = ran_before(tags, tags, declared.identity) - {c for t in tests for c in t.cells}
    if unread:
        status.append(f"{len(unread)} agent cell{'s' if len(unread) != 1 else ''} ran under another [analysis] or "
                      "none, but no test reads them: they demote nothing.")
    if late and len(late) < len(tests):
        status.append("Holm's families are kept as declared: the late tests stay in their family's adjustment (not "
                      "dropped to make it smaller), so a primary test's p Holm is no smaller for them being late.")
    title = PRIMARY if not late else LATE if len(late) == len(tests) else PARTLY
    return Claims(title, declared, tests, status, when)


def _names(tests: Sequence[an.ClaimTest]) -> str:
    """'claim: method - reference on task, task; ...' for the tests named, grouped by claim and comparison."""
    groups: dict[tuple[str, str], list[str]] = {}
    for t in tests:
        groups.setdefault((t.claim, f"{t.method} - {t.reference}"), []).append(t.task)
    return "; ".join(f"{claim}: {pair} on {', '.join(tasks)}" for (claim, pair), tasks in groups.items())


def table(claims: Claims) -> tuple[list[str], list[list[str]], list[float]]:
    """The columns, rows and column widths of the claims as the page (and docs/results.md) show them: a declared
    analysis adds the column saying when each test's claim was declared; tests on returns the authors' statistic,
    tests with pairs across platforms the test without them (module docstring)."""
    rows = [test_row(t) for t in claims.tests]
    if claims.declared is None:
        columns, widths = list(COLUMNS), list(WIDTHS)
    else:
        columns, widths = [*COLUMNS, DECLARED], list(DECLARED_WIDTHS)
        rows = [[*r, w] for r, w in zip(rows, claims.declared, strict=True)]
    for name, cell, wanted in ((SEED_MEANS, seed_means_cell, any(t.seed_means for t in claims.tests)),
                               (MIXED, mixed_cell, any(t.mixed for t in claims.tests))):
        if wanted:
            columns.append(name)
            rows = [[*r, cell(t)] for r, t in zip(rows, claims.tests, strict=True)]
            widths.append(EXTRA_WIDTH)
    total = sum(widths)
    width = sum(DECLARED_WIDTHS if claims.declared is not None else WIDTHS)
    return columns, rows, [w * width / total for w in widths]


def seed_means_cell(t: an.ClaimTest) -> str:
    """'ccil 1405 +- 500; bc 1645 +- 300': each method's mean over replicates of its mean return, SD at ddof 0."""
    return "; ".join(f"{m} {mean:.0f} +- {sd:.0f}" for m, mean, sd in t.seed_means)


def mixed_cell(t: an.ClaimTest) -> str:
    """The replicates whose pairs ran on two platforms, and the test without them."""
    if not t.mixed:
        return "none" if t.comparison is not None else ""
    seeds = ", ".join(str(r) for r, _ in t.mixed)
    if t.within is None:
        return f"seed{'s' if len(t.mixed) > 1 else ''} {seeds}; without them fewer than 2 replicates"
    w = t.within
    unit = get_score_kind(t.kind).bound_text
    return (f"seed{'s' if len(t.mixed) > 1 else ''} {seeds}; without: {format_difference(w.mean_difference, t.kind)} "
            f"({unit(w.ci_low)} to {unit(w.ci_high)}), p {format_p(w.p_value)}, n {w.n_replicates}")


def format_difference(value: float, kind: str) -> str:
    """A difference of scores of the kind named `kind`, as the claims' tables print it."""
    return get_score_kind(kind).difference_text(value)


def format_p(p: float) -> str:
    return "-" if p != p else f"{p:.2g}" if p >= 0.0001 else f"{p:.1e}"


def test_row(t: an.ClaimTest) -> list[str]:
    """One test as the page's (and docs/results.md's) table shows it."""
    sizes = len({n for _, n in t.levels})
    pooled = f"{len(t.levels)} cells" if t.task == an.ALL_TASKS else f"{sizes} size{'s' if sizes != 1 else ''}"
    pair = f"{t.method} - {t.reference}"
    lead = [t.claim, f"({pair}) - (same in {t.against})" if t.against else pair, t.task, pooled]
    m = t.comparison
    if m is None:
        return [*lead, str(len(t.replicates)), "fewer than 2 complete replicates", "", "", "", "", ""]
    unit = get_score_kind(t.kind).bound_text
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
    extra = []
    if any(t.against for t in claims.tests):
        extra.append("(a - b) - (same in E): a difference of differences, per replicate the pair's difference in the "
                     "claim's experiment less the same pair's in experiment E, then the same test over replicates: "
                     "what the one factor the two experiments differ in does to the comparison.")
    if any(t.seed_means for t in claims.tests):
        extra.append(f"{SEED_MEANS}: each method's mean return per replicate (over its episodes), then their mean "
                     "and np.std (ddof 0) over the test's replicates: the CCIL authors' statistic "
                     "(tabulate_results.py), descriptive; the test is the paired one beside it.")
    if any(t.mixed for t in claims.tests):
        extra.append(f"{MIXED}: replicates whose cells (method, reference) ran on more than one numerics platform "
                     "(another CPU vendor or instruction set computes other last bits: a training seed's spread, "
                     "not a method's effect), and the same test over the other replicates.")
    return [
        *extra,
        *claims.status,
        "The test: per replicate (a training seed on its data seed), the mean over the pooled sizes (for 'all tasks': "
        "every task's sizes) of the paired differences method - reference, then the paired t-test over replicates "
        "(two-sided), its 95% interval, and the exact sign-flip test beside it (smallest possible p with k "
        "replicates: 2/2^k). It holds its level however a seed's effect persists across the sizes "
        "(tests/test_statistics_simulation.py). Mean differences are in points of success rate (or in return); n: "
        "the replicates with every pair of the test finished.",
        "p Holm: Holm's step-down adjustment over every test of the family, a test with fewer than 2 complete "
        "replicates counted at p = 1 (so a part of the record can only overstate p Holm, never understate it): "
        + "; ".join(holm) + ".",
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
    columns, rows, widths = table(claims)
    pages = table_pages(claims.title, columns, rows, notes(claims), widths)
    span = f"Page {first}" if len(pages) == 1 else f"Pages {first}-{first + len(pages) - 1}"
    return pages, [f"{span}: {claims.title}; everything after it is secondary."]
