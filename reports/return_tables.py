"""The results tables and findings of a task scored by episode return (`Record.score_kind(task)`)."""

from __future__ import annotations

import math

from matplotlib.figure import Figure

from benchmark import names
from benchmark.stats import statistics as st

from . import tables
from .estimates import versus_bc
from .record import Record
from .tables import format_p as _p

AGENT_COLUMNS = ["agent", "demos", "seed", "episodes", "mean return", "bootstrap 95%", "D4RL score",
                 "p Welch", "p Welch (Holm)"]
AGENT_WIDTHS = [0.3, 0.06, 0.05, 0.07, 0.09, 0.13, 0.09, 0.1, 0.11]
METHOD_COLUMNS = ["config", "demos", "seeds", "per-seed mean returns", "mean (bootstrap)", "D4RL score",
                  "diff vs BC", "diff 95% (seed t)", "p seed t", "p sign-flip"]
METHOD_WIDTHS = [0.16, 0.05, 0.05, 0.2, 0.13, 0.07, 0.07, 0.12, 0.09, 0.06]


def _d4rl(record: Record, cell_ids: list[str]) -> str:
    """The mean over the cells of their D4RL-normalised mean return ("" if the task has no reference)."""
    scores = [float(record.cell(c).get(names.M_D4RL_SCORE, math.nan)) for c in cell_ids]
    return "" if any(math.isnan(s) for s in scores) else f"{sum(scores) / len(scores):.1f}"


def agent_table(record: Record, task: str) -> list[Figure]:
    """One row per agent: its mean return, bootstrap interval, D4RL score and Welch's t against its paired BC."""
    from .pages import table_pages

    lines = tables.agent_lines(record, task)
    rows = []
    present = [line.versus for line in lines if line.versus is not None]
    adjusted = iter(st.holm([v.p for v in present]))
    for line in lines:
        est, v = line.est, line.versus
        cells = [*line.lead, str(est.n_trials), f"{est.rate:.0f}", f"{est.low:.0f} to {est.high:.0f}",
                 _d4rl(record, [getattr(line.row, names.T_CELL_ID)])]
        rows.append(cells)
        if v is None:
            cells += [line.unpaired, ""]
        else:
            holm_p = next(adjusted)
            cells += [f"{_p(v.p)} {st.stars(v.p)}", f"{_p(holm_p)} {st.stars(holm_p)}"]
    notes = ["Each row is one trained agent (one training seed): claims here are about that agent, not about its "
             "method. Its episodes (one per reset seed of the task's fixed plan, the same for every agent) are the "
             "sample: mean return, percentile bootstrap over episodes, D4RL-normalised mean (100 = D4RL's expert, "
             "0 = random). p-values against the paired BC agent, two-sided: Welch's t-test on the episode returns, "
             f"and Holm-adjusted over this table's {len(present)} comparisons; with 10 episodes and returns that are "
             "often bimodal (the robot falls or it does not) the t-test is approximate. "
             "**** p<0.001, *** p<0.01, ** p<0.05, * p<0.1, ns otherwise."]
    return table_pages(f"Results: {task} (per agent, episode return)", AGENT_COLUMNS, rows, notes, AGENT_WIDTHS)


def method_table(record: Record, task: str) -> list[Figure]:
    """Configs run with several training seeds: mean return over seeds and the comparison with BC."""
    from .pages import table_pages

    rows = []
    for line in tables.config_lines(record, task):
        est, v = line.est, line.versus
        row = [*line.lead, ", ".join(f"{r:.0f}" for r in est.seed_rates),
               f"{est.rate:.0f} ({est.low:.0f} to {est.high:.0f})", _d4rl(record, line.cell_ids)]
        if v is None or v.method is None:
            row += ["reference" if line.is_bc else "no paired BC seeds", "", "", ""]
        else:
            m = v.method
            row += [f"{m.mean_difference:+.0f}", f"{m.ci_low:+.0f} to {m.ci_high:+.0f}",
                    f"{_p(m.p_value)} {m.stars} (k={m.n_seeds})", _p(m.p_sign_flip)]
        rows.append(row)
    if not rows:
        return []
    notes = ["Configs trained with several seeds: claims here are about the method at that config. The training seed "
             "is the unit, and seed s of each method shares its data and evaluation reset seeds with seed s of BC. The "
             "test is a paired t-test on the per-seed differences in mean return (k - 1 degrees of freedom); its "
             "interval is the one beside it. The sign-flip test assumes nothing about the distribution but cannot go "
             "below 2/2^k (k = 5: 0.0625). The mean's bootstrap interval (seeds, then episodes) is descriptive: with "
             "few seeds it is too narrow."]
    return table_pages(f"Results: {task} (per method, over training seeds, episode return)", METHOD_COLUMNS, rows,
                       notes, METHOD_WIDTHS)


def task_findings(record: Record, task: str) -> str:
    """How many agents and multi-seed configs of the task differ from BC in mean return, and which way."""
    a = tables.non_bc_agents(record, task)
    agent_v = [v for c in a[names.T_CELL_ID] if (v := versus_bc(record, [c])) is not None]
    adjusted = st.holm([v.p for v in agent_v])
    up, down = st.better_worse((v.agent.difference, p) for v, p in zip(agent_v, adjusted, strict=True))
    line = (f"{task} (scored by episode return): of {len(agent_v)} agents compared with their paired BC agent, "
            f"{up} have a higher and {down} a lower mean return at p < 0.05 (Welch's t, Holm over the task's table).")
    method_v = tables.method_comparisons(record, a)
    if method_v:
        line += tables.seed_test_sentence(method_v)
    return line
