"""The report's sequential comparisons: where the study file declares `[protocol] sequential`, each agent
against its paired reference agent, decided by the declared test (benchmark.stats.sequential) over the two
agents' trials taken pair by pair in the design's seeded order of the plan's slots.

A simulated study evaluates every cell on the whole plan; the sequential decision is then computed over the
prefix of the order (the stopping point is where it would have stopped), and the fixed-size tests of the other
tables use all the trials, a separate analysis that is valid as such. A cell whose record lacks trials of the
order's prefix (a comparison stopped early, e.g. on a robot) is decided over the pairs it has, and its row
says that the fixed-size tests do not apply to it: a stopped comparison is not a full sample.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass

import numpy as np
from matplotlib.figure import Figure

from benchmark import names
from benchmark.stats.sequential import Decision, SequentialDesign, make_test, trial_order
from benchmark.study.comparison import sequential_design

from .estimates import paired_bc
from .pages import table_pages
from .record import Record

COLUMNS = ["agent", "demos", "seed", "reference", "decision", "stopped at", "agent (prefix)", "reference (prefix)",
           "statistic", "fixed-size tests"]
WIDTHS = [0.2, 0.05, 0.05, 0.1, 0.11, 0.08, 0.09, 0.09, 0.07, 0.16]


def declared_design(record: Record) -> SequentialDesign | None:
    """The study file's `[protocol] sequential` design, as recorded (None when it declares none)."""
    try:
        raw = tomllib.loads(record.study_file) if record.study_file.strip() else {}
    except tomllib.TOMLDecodeError:
        return None
    table = raw.get("protocol", {}).get("sequential") if isinstance(raw.get("protocol"), dict) else None
    if table is None:
        return None
    return sequential_design(table, "the recorded study file: protocol.sequential")


@dataclass(frozen=True)
class SequentialRow:
    """One agent against its reference: the decision over the order's prefix and what the record holds."""

    cell_id: str
    reference_id: str
    decision: Decision
    pairs_recorded: int  # pairs of the order both agents have trials for (before the first missing one)
    plan_pairs: int  # the plan's slots (chopsticks: 48)
    prefix_agent: int  # successes in the decision's prefix
    prefix_reference: int

    @property
    def complete(self) -> bool:
        """Both agents ran the whole plan: the fixed-size tests see a full sample."""
        return self.pairs_recorded == self.plan_pairs


def ordered_pairs(design: SequentialDesign, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two agents' outcomes ([initial conditions, trials], NaN where not recorded) as pairs in the design's
    order, up to the first pair missing on either side (and at most the plan's slots)."""
    n_ics, n_trials = a.shape
    order = trial_order(n_ics, n_trials, min(design.max_pairs, n_ics * n_trials), design.order_seed)
    seq_a = np.array([a[ic, t] for ic, t in order], dtype=float)
    seq_b = np.array([b[ic, t] for ic, t in order], dtype=float)
    missing = np.isnan(seq_a) | np.isnan(seq_b)
    k = int(missing.argmax()) if missing.any() else len(order)
    return seq_a[:k].astype(int), seq_b[:k].astype(int)


def sequential_rows(record: Record, design: SequentialDesign, task: str) -> list[SequentialRow]:
    """Every agent of the task with a finished paired reference agent, in record order."""
    test = make_test(design)
    rows = []
    for row in record.agents[record.agents[names.P_TASK] == task].itertuples(index=False):
        cell_id = getattr(row, names.T_CELL_ID)
        reference = paired_bc(record, cell_id)
        if reference is None:
            continue
        b, a = record.outcomes(cell_id), record.outcomes(reference)  # b: the agent, a: its reference
        if a.shape != b.shape:
            continue
        seq_a, seq_b = ordered_pairs(design, a, b)
        decision = test.decide(seq_a, seq_b)
        n = decision.n_pairs
        rows.append(SequentialRow(cell_id, reference, decision, len(seq_a), a.size, int(seq_b[:n].sum()),
                                  int(seq_a[:n].sum())))
    return rows


def _decision_text(row: SequentialRow, design: SequentialDesign) -> str:
    state = row.decision.state
    if state == "b_better":
        return "agent better"
    if state == "a_better":
        return "reference better"
    if state == "undecided":
        return "undecided (budget spent)" if row.decision.n_pairs >= design.max_pairs else "undecided"
    return f"open after {row.pairs_recorded} pairs"


def sequential_pages(record: Record) -> list[Figure]:
    """Per task scored by success, one row per agent with a paired reference; none without a declared design."""
    design = declared_design(record)
    if design is None:
        return []
    pages = []
    agents = record.agents.set_index(names.T_CELL_ID)
    for task in record.evaluated_tasks():
        if not record.scores(task).binary:
            continue
        rows = []
        for r in sequential_rows(record, design, task):
            agent, ref = agents.loc[r.cell_id], agents.loc[r.reference_id]
            d = r.decision
            fixed = (f"on all {r.plan_pairs} trials (the whole plan was run)" if r.complete else
                     f"not applicable: {r.pairs_recorded} of {r.plan_pairs} pairs recorded (a stopped comparison)")
            rows.append([str(agent["config"]), str(agent[names.P_NUM_DEMOS]), str(agent[names.P_SEED]),
                         str(ref["config"]), _decision_text(r, design), f"{d.n_pairs} of {design.max_pairs}",
                         f"{r.prefix_agent}/{d.n_pairs}", f"{r.prefix_reference}/{d.n_pairs}", f"{d.statistic:.3g}",
                         fixed])
        if not rows:
            continue
        statistic = ("b's successes minus the reference's over the prefix" if design.test == "step" else
                     "the e-value (reject at 1/alpha)")
        notes = [f"Each agent against its paired reference agent, decided sequentially by {design.test} "
                 f"(docs/sequential.md) at level {design.alpha} ({design.alternative}), at most {design.max_pairs} "
                 f"pairs, the plan's slots in the order of seed {design.order_seed}, the same for both agents. "
                 "Stopped at: the pairs the decision used; the prefix columns count successes over them. In a "
                 "simulated study every agent ran the whole plan: the sequential decision is where the comparison "
                 "would have stopped, and the per-agent table's fixed-size tests (all trials) are a separate "
                 f"analysis. Statistic: {statistic}. Claims about single agents, not their methods."]
        pages += table_pages(f"Sequential comparisons: {task}", COLUMNS, rows, notes, WIDTHS)
    return pages
