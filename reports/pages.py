"""The report's text pages: title, protocol, results tables, skipped figures and what the statistics claim."""

from __future__ import annotations

import importlib
import math
import textwrap
from datetime import datetime
from types import ModuleType

from matplotlib.figure import Figure

from benchmark import names
from benchmark.stats import power as pw
from benchmark.stats import statistics as st
from tasks.errors import InputError

from . import tables
from .estimates import detectable_gain, seed_spread, versus_bc
from .layout import PAGE, FigureOut
from .record import Record
from .tables import format_p as _p

TABLE_ROWS = 24  # rows per table page


TEXT_TOP, TEXT_BOTTOM = 0.86, 0.04  # where a text page's paragraphs start and must end


def _text_lines(blocks: list[tuple[str, list[str]]]) -> list[tuple[str, float, float]]:
    """The page's items in order: (text, font size, height taken), headings bold-sized, lines wrapped."""
    items: list[tuple[str, float, float]] = []
    for heading, lines in blocks:
        if heading:
            items.append((heading, 11.5, 0.035))
        for line in lines:
            for wrapped in textwrap.wrap(line, 150, initial_indent="• ", subsequent_indent="   ") or [""]:
                items.append((wrapped, 9, 0.024))
        items.append(("", 0, 0.015))
    return items


def text_pages(title: str, blocks: list[tuple[str, list[str]]]) -> list[Figure]:
    """Headed paragraphs, each line wrapped to the page width, on as many pages as they need ("(2/3)")."""
    pages: list[list[tuple[str, float, float]]] = [[]]
    y = TEXT_TOP
    items = _text_lines(blocks)
    for i, item in enumerate(items):
        text, size, height = item
        if not text and (not pages[-1] or y - height < TEXT_BOTTOM):
            continue  # a blank line neither opens a page nor ends one
        # a heading keeps its first line with it (no heading alone at the foot of a page)
        needed = height + (items[i + 1][2] if size > 9 and i + 1 < len(items) else 0.0)
        if y - needed < TEXT_BOTTOM and pages[-1]:
            pages.append([])
            y = TEXT_TOP
        pages[-1].append(item)
        y -= height
    figures = []
    for index, items in enumerate(pages, start=1):
        fig = Figure(figsize=PAGE, dpi=100)
        suffix = f" ({index}/{len(pages)})" if len(pages) > 1 else ""
        fig.text(0.05, 0.93, title + suffix, fontsize=16, fontweight="bold", va="top")
        y = TEXT_TOP
        for text, size, height in items:
            if text:
                fig.text(0.05 if size > 9 else 0.06, y, text, fontsize=size, va="top",
                         fontweight="bold" if size > 9 else "normal")
            y -= height
        figures.append(fig)
    return figures


def text_page(title: str, blocks: list[tuple[str, list[str]]]) -> Figure:
    """A page of headed paragraphs that must fit on one page (the title page, the closing page)."""
    pages = text_pages(title, blocks)
    if len(pages) > 1:  # a page that overflows is a bug in the caller's split, not something to hide
        lines = {head: len(body) for head, body in blocks}
        raise ValueError(f"text page {title!r} overflows ({len(pages)} pages; paragraphs per block: {lines})")
    return pages[0]


TABLE_SIZE = 7.5  # a table's font size
NOTES_CLEARANCE = 0.06  # page heights kept between a table and the notes under it
TABLE_LEFT, TABLE_WIDTH = 0.03, 0.94  # where a table page's table sits (page fractions)
CELL_PAD = 0.12  # a table cell's text starts a tenth of the cell's width in (matplotlib's Cell.PAD), and a margin


def _wrap_cells(row: list[str], widths: list[float]) -> list[str]:
    """Each cell's text broken into lines that fit its column (at spaces, e.g. between a config's settings;
    a word longer than the column is broken too): nothing is cut off or covered by the next column."""
    from .layout import text_width

    fits = [max(4, int(w * TABLE_WIDTH * (1 - CELL_PAD) / text_width(1, TABLE_SIZE))) for w in widths]
    return ["\n".join(textwrap.wrap(cell, fit, break_on_hyphens=False)) if len(cell) > fit else cell
            for cell, fit in zip(row, fits, strict=True)]


def _lines(row: list[str]) -> int:
    return max((cell.count("\n") + 1 for cell in row), default=1)


def _chunks(rows: list[list[str]], budget: int = TABLE_ROWS) -> list[list[list[str]]]:
    """The rows split into pages of at most `budget` lines (a wrapped row counts its lines)."""
    chunks: list[list[list[str]]] = [[]]
    used = 0
    for row in rows:
        if chunks[-1] and used + _lines(row) > budget:
            chunks.append([])
            used = 0
        chunks[-1].append(row)
        used += _lines(row)
    return chunks


def table_pages(title: str, columns: list[str], rows: list[list[str]], notes: list[str],
                widths: list[float]) -> list[Figure]:
    """A table split over pages of up to TABLE_ROWS lines, its cells wrapped to their columns, with its notes
    under every part: fewer lines a page where long notes would run into the table (drawn and measured)."""
    header = _wrap_cells(columns, widths)
    wrapped = [_wrap_cells(row, widths) for row in rows]
    for budget in range(TABLE_ROWS, 3, -2):
        chunks = _chunks(wrapped, budget)
        # Every page carries the same notes, so only the tallest table can reach them.
        fullest = max(chunks, key=lambda chunk: sum(_lines(row) for row in chunk))
        if not _notes_overlap(_table_page(title, header, fullest, notes, widths)):
            break
    return [_table_page(title + (f" ({i}/{len(chunks)})" if len(chunks) > 1 else ""), header, chunk, notes, widths)
            for i, chunk in enumerate(chunks, start=1)]


def _notes_overlap(page: Figure) -> bool:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(page)
    canvas.draw()  # a table places its cells when drawn
    renderer = canvas.get_renderer()
    tables = [a for ax in page.axes for a in ax.tables]
    if not tables:
        return False
    # The table's measured extent misses its last wrapped row by up to a row in the PDF: keep two rows clear.
    bottom = min(table.get_window_extent(renderer).y0 for table in tables) - NOTES_CLEARANCE * page.bbox.height
    return any(text.get_window_extent(renderer).y1 > bottom for text in page.texts if text.get_va() == "bottom")


def _table_page(title: str, header: list[str], chunk: list[list[str]], notes: list[str],
                widths: list[float]) -> Figure:
    """One page of a table: its (wrapped) header and rows, the notes under them."""
    fig = Figure(figsize=PAGE, dpi=100)
    fig.text(0.05, 0.94, title, fontsize=14, fontweight="bold", va="top")
    ax = fig.add_axes((TABLE_LEFT, 0.2, TABLE_WIDTH, 0.68))
    ax.set_axis_off()
    if chunk:
        table = ax.table(cellText=chunk, colLabels=header, colWidths=widths, loc="upper center",
                         cellLoc="left", colLoc="left")
        table.auto_set_font_size(False)
        table.set_fontsize(TABLE_SIZE)
        table.scale(1.0, 1.25)
        lines = [_lines(header), *(_lines(row) for row in chunk)]
        for (r, _), cell in table.get_celld().items():
            cell.set_height(cell.get_height() * (1 + 0.8 * (lines[r] - 1)))  # a wrapped row is taller
            cell.set_linewidth(0.3)
            if r == 0:
                cell.set_text_props(fontweight="bold")
                cell.set_facecolor("0.9")
    else:
        ax.text(0.5, 0.5, "no rows", ha="center")
    text = "\n".join(w for note in notes for w in textwrap.wrap(note, 175))
    fig.text(0.05, 0.03, text, fontsize=8, va="bottom")
    return fig


def _pct(x: float) -> str:
    return f"{100 * x:.0f}%"


# --- title and protocol -----------------------------------------------------------------------------

def title_page(record: Record, date: datetime, contents: list[str]) -> Figure:
    cells = record.cells
    agents = record.agents
    policies = f", {len(record.policies)} policies from elsewhere (evaluated, not trained)" if len(record.policies) else ""
    kinds = f"{len(agents)} evaluated agents{policies}, {len(cells) - len(agents) - len(record.policies)} dynamics-only cells"
    prov = record.provenance
    blocks = [
        ("Record", [f"Study: {record.study} (MLflow experiment {record.experiment_id}); {len(cells)} finished cell "
                    f"runs: {kinds}.",
                    f"Date of the newest run in the record: {date.strftime('%Y-%m-%d %H:%M UTC')}.",
                    f"Git commit: {_few(prov['git commit'], ', ')}.",
                    f"Package versions: {_few(prov['package versions'], '; ')}.",
                    f"Machine: {_few(prov['machine'], '; ')}.",
                    f"Numerics (baselines.numerics, per worker): {_few(prov['numerics'], '; ')}."]),
        ("Contents", contents),
    ]
    if record.incomplete:  # first, where nobody can miss it
        blocks.insert(0, ("INCOMPLETE RECORD", list(record.incomplete)))
    title = f"ccil-bench report: {record.study}"
    if len(text_pages(title, blocks)) > 1:  # a long partial record: the contents as one paragraph, not a list
        blocks[-1] = ("Contents", ["; ".join(contents) + "."])
    return text_page(title, blocks)


def _few(values: list[str], sep: str, shown: int = 3) -> str:
    """At most `shown` values and how many more (a record made across sessions holds many; every one is in
    each cell run's tags): the first page must hold them."""
    if not values:
        return "not recorded"
    more = f"{sep}and {len(values) - shown} more (each cell run's tags name its own)" if len(values) > shown else ""
    return sep.join(values[:shown]) + more


def _task_notes(task: str, version: int) -> list[str]:
    """The task code's own word on its success predicate and noise (this checkout's version of it)."""
    import inspect

    from tasks.registry import get_task

    try:
        spec = get_task(task)
    except InputError:  # a task the record has but this checkout does not: say so rather than guess
        return [f"{task}: not in this checkout's task registry; see the task's code at the recorded commit."]
    notes = []
    if spec.version != version:
        notes.append(f"{task}: this checkout has version {spec.version}, the record version {version}; what "
                     "follows describes the checkout's version.")
    paragraphs = [" ".join(p.split()) for p in (inspect.getmodule(type(spec)).__doc__ or "").split("\n\n")]
    success = [p for p in paragraphs if p.startswith("Success")]
    if paragraphs and paragraphs[0]:
        first = paragraphs[0]
        notes.append(first if first.startswith(task) else f"{task}: {first}")
    if success:
        notes.append(f"{task} - {success[0]}")
    noise = getattr(spec, "noise", None)
    if noise is not None and hasattr(noise, "to_dict"):
        notes.append(f"{task} - noise (standard deviations, m and rad): "
                     + ", ".join(f"{k} {v:g}" for k, v in noise.to_dict().items()) + ".")
    return notes


def protocol_pages(record: Record) -> list[Figure]:
    lines = []
    for task in sorted(record.agents[names.P_TASK].unique()):
        a = record.agents[record.agents[names.P_TASK] == task]
        shapes = sorted({record.outcomes(c).shape for c in a[names.T_CELL_ID]})
        versions = sorted({int(v) for v in a[names.P_TASK_VERSION]})
        protocol = ", ".join(record.scores(task).protocol(ics, trials) for ics, trials in shapes)
        seeds = {k: sorted({int(v) for v in a[k] if not math.isnan(v)})
                 for k in (names.P_DATA_SEED, names.P_EVAL_SEED, names.P_SEED)}
        lines.append(f"{task} (version {', '.join(map(str, versions))}): {protocol}; data seeds {seeds['data_seed']}, "
                     f"evaluation seeds {seeds['eval_seed']}, training seeds {seeds['seed']}; "
                     f"demonstrations {sorted({int(n) for n in a[names.P_NUM_DEMOS]})}.")
        lines += _task_notes(task, versions[-1])
    kinds = dict.fromkeys(record.scores(t) for t in sorted(record.agents[names.P_TASK].unique()))
    kind_notes = [k.protocol_note for k in kinds if k.protocol_note]  # how a kind other than success is evaluated
    methods = []
    for method, g in record.agents.groupby(names.P_METHOD, sort=True):
        versions = sorted({int(v) for v in g[names.P_METHOD_VERSION] if not math.isnan(v)})
        methods.append(f"{method} (version {', '.join(map(str, versions))}): {len(g)} agents, configs: "
                       + ", ".join(sorted(g["config"].unique())) + ".")
    blocks = [
        ("Evaluation", ["Every agent is evaluated on the task's fixed initial conditions (object placements across "
                        "the workspace), several trials each; a trial is a binary success by the task's success "
                        "predicate. The trial noise (actuation and sensing) is drawn from seeds derived from the "
                        "task, the initial condition, the trial and the evaluation seed, so two agents with the "
                        "same evaluation seed meet the same noise: a paired comparison.", *kind_notes, *lines]),
        ("Methods", methods),
        ("Pairing", ["Every non-BC agent is compared with the BC agent of the same task, number of demonstrations, "
                     "training seed, data seed and evaluation seed (the runner's paired_bc_cell_id tag)."]),
    ]
    return text_pages("Protocol", blocks)


STUDY_FILE_LINES = 62  # lines per page of the study file, in a 7.5 pt monospace font


def study_file_pages(record: Record) -> list[Figure]:
    """The study file as run, verbatim (it says how the headline K and q were chosen)."""
    if not record.study_file.strip():
        return []
    lines = [w for line in record.study_file.rstrip().splitlines()
             for w in (textwrap.wrap(line, 150, subsequent_indent="    ") or [""])]
    chunks = [lines[i:i + STUDY_FILE_LINES] for i in range(0, len(lines), STUDY_FILE_LINES)]
    pages = []
    for index, chunk in enumerate(chunks, start=1):
        fig = Figure(figsize=PAGE, dpi=100)
        suffix = f" ({index}/{len(chunks)})" if len(chunks) > 1 else ""
        fig.text(0.05, 0.95, f"Study file: {record.study}{suffix}", fontsize=14, fontweight="bold", va="top")
        fig.text(0.05, 0.9, "\n".join(chunk), family="monospace", fontsize=7.5, va="top", linespacing=1.25)
        pages.append(fig)
    return pages


# --- results tables ----------------------------------------------------------------------------------

AGENT_COLUMNS = ["agent", "demos", "seed", "successes", "rate", "Wilson 95%", "p z-test", "p Boschloo",
                 "p Boschloo (Holm)", "detects (80%)", "final loss"]
AGENT_WIDTHS = [0.21, 0.06, 0.05, 0.08, 0.06, 0.1, 0.1, 0.1, 0.12, 0.09, 0.08]


def loss_cell(row: object) -> str:
    """The per-agent table's last column: the final loss (held-out where demos were held out) and whether
    training had flattened (benchmark.study.progress.curve_metrics); blank for a cell recorded before either."""
    held = getattr(row, names.M_FINAL_HELDOUT_LOSS, math.nan)
    loss = held if not math.isnan(held) else getattr(row, names.M_FINAL_TRAIN_LOSS, math.nan)
    if math.isnan(loss):
        return ""
    flat = getattr(row, names.M_LOSS_FLATTENED, math.nan)
    judged = "" if math.isnan(flat) else (" flat" if flat else " falling")
    return f"{loss:.3g}{' (h)' if not math.isnan(held) else ''}{judged}"


def agent_table(record: Record, task: str) -> list[Figure]:
    """One row per agent of the task: its counts, Wilson interval and both tests against its paired BC."""
    lines = tables.agent_lines(record, task)
    rows = []
    present = [line.versus for line in lines if line.versus is not None]
    adjusted = iter(st.holm([v.agent.p_exact for v in present]))
    for line in lines:
        est, v = line.est, line.versus
        cells = [*line.lead, f"{est.n_success}/{est.n_trials}", _pct(est.rate), f"{_pct(est.low)}-{_pct(est.high)}"]
        rows.append(cells)
        if v is None:
            cells += [line.unpaired, "", "", ""]
        else:
            holm_p = next(adjusted)
            a = v.agent
            base = a.success_b / a.trials_b
            gain = pw.agent_detectable_effect(a.trials_a, a.trials_b, base)
            cells += [f"{_p(a.p_z)} {a.stars_z}", f"{_p(a.p_exact)} {a.stars_exact}",
                      f"{_p(holm_p)} {st.stars(holm_p)}", pw.format_effect(gain, base)]
        cells.append(loss_cell(line.row))
    notes = [f"Each row is one trained agent (one training seed): claims here are about that agent, not about its "
             f"method. p-values against the paired BC agent, two-sided: the paper's pooled two-proportion z-test, "
             f"Boschloo's exact test, and the exact test Holm-adjusted over this table's {len(present)} comparisons. "
             "**** p<0.001, *** p<0.01, ** p<0.05, * p<0.1, ns otherwise. A table of all failures (or all successes) "
             "on both sides has p = 1. Detects (80%): the gain over the BC agent's rate that the exact test detects at "
             "p < 0.05 with power 0.8 at this many trials, at most (computed exactly for Fisher's test, which "
             "Boschloo's is never less powerful than; before the Holm adjustment). Final loss: the policy's "
             "training loss at the end (its held-out loss, marked (h), where demos were held out), and whether "
             "training had flattened: improved by under 2% over its last 20% of steps (flat) or not (falling)."]
    return table_pages(f"Results: {task} (per agent)", AGENT_COLUMNS, rows, notes, AGENT_WIDTHS)


METHOD_COLUMNS = ["config", "demos", "seeds", "per-seed rates", "mean (bootstrap)", "diff vs BC",
                  "diff 95% (seed t)", "p seed t", "p sign-flip", "detectable (80%)"]
METHOD_WIDTHS = [0.17, 0.05, 0.05, 0.14, 0.12, 0.07, 0.12, 0.1, 0.07, 0.12]


def method_table(record: Record, task: str) -> list[Figure]:
    """Configs run with several training seeds: the method-level estimate, comparison with BC, and the
    smallest gain the comparison could have detected."""
    spread = seed_spread(record, task)
    rows = []
    for line in tables.config_lines(record, task):
        est, v = line.est, line.versus
        rates = ", ".join(_pct(r) for r in est.seed_rates)
        row = [*line.lead, rates, f"{_pct(est.rate)} ({_pct(est.low)}-{_pct(est.high)})"]
        if v is None or v.method is None:
            row += ["reference" if line.is_bc else "no paired BC seeds", "", "", "", ""]
        else:
            m = v.method
            n_trials = est.n_trials // est.n_seeds
            row += [f"{100 * m.mean_difference:+.0f} pts", f"{100 * m.ci_low:+.0f} to {100 * m.ci_high:+.0f} pts",
                    f"{_p(m.p_value)} {m.stars} (k={m.n_seeds})", _p(m.p_sign_flip),
                    pw.format_effect(detectable_gain(v, spread, n_trials), float(sum(m.rates_b) / m.n_seeds))]
        rows.append(row)
    if not rows:
        return []
    notes = ["Configs trained with several seeds: claims here are about the method at that config. The training seed "
             "is the unit, and seed s of each method shares its data and trial noise with seed s of BC. The test is the "
             "seed t-test: a paired t-test on the per-seed differences in success rate (k - 1 degrees of freedom); its "
             "interval is the one beside it. Measured by simulation (48 trials per agent, seed SD 0.10) it rejects "
             "equal methods at most 6% of the time from 2 to 10 seeds. The sign-flip test assumes nothing about the "
             "distribution but cannot go below 2/2^k (k = 5: 0.0625). The mean's bootstrap interval (seeds, then "
             "initial conditions) is descriptive: with few seeds it is too narrow.",
             f"Detectable (80%): the smallest gain over BC's mean rate that this many seeds and trials detect by the seed "
             f"t-test at p < 0.05 with power 0.8 (simulated, benchmark.stats.power) at this task's {spread.text}. A 'ns' "
             "row says only that no gain of at least that size was likely to be missed."]
    return table_pages(f"Results: {task} (per method, over training seeds)", METHOD_COLUMNS, rows, notes,
                       METHOD_WIDTHS)


# --- skipped figures and the closing page --------------------------------------------------------

def skipped_page(figures: list[FigureOut]) -> Figure | None:
    skipped = [f for f in figures if f.figure is None]
    if not skipped:
        return None
    return text_page("Figures this study cannot support",
                     [("", [f"{f.title}: skipped, because {f.skipped}." for f in skipped])])


def findings(record: Record) -> list[str]:
    """Per task: how many agents, and how many multi-seed configs, differ from BC at p < 0.05 (and which way)."""
    return [_tables(record, task).task_findings(record, task) for task in sorted(record.agents[names.P_TASK].unique())]


def task_findings(record: Record, task: str) -> str:
    """A task scored by success: how many of its agents, and of its multi-seed configs, differ from BC."""
    a = tables.non_bc_agents(record, task)
    agent_v = [(c, versus_bc(record, [c])) for c in a[names.T_CELL_ID]]
    agent_v = [(c, v) for c, v in agent_v if v is not None]
    adjusted = st.holm([v.agent.p_exact for _, v in agent_v])
    up, down = st.better_worse((v.agent.z, p) for (_, v), p in zip(agent_v, adjusted, strict=True))
    z_up, z_down = st.better_worse((v.agent.z, v.agent.p_z) for _, v in agent_v)
    line = (f"{task}: of {len(agent_v)} agents compared with their paired BC agent, {up} succeed more often and "
            f"{down} less often at p < 0.05 by the exact test (Holm over the task's table); by the paper's "
            f"unadjusted z-test {z_up} more often and {z_down} less often.")
    method_v = tables.method_comparisons(record, a)
    if method_v:
        line += tables.seed_test_sentence(method_v)
        spread = seed_spread(record, task)
        null = [v for v in method_v if v.method.p_value >= 0.05]
        gains = [detectable_gain(v, spread, v.per_seed[0].trials_a) for v in null]
        if null:
            found = [g for g in gains if g is not None]
            none = sum(g is None for g in gains)
            reach = (f"the smallest gain their designs detect with power 0.8 is {100 * min(found):.0f} to "
                     f"{100 * max(found):.0f} points" + (f" ({none} could detect none)" if none else "")
                     if found else "their designs could detect no gain at all with power 0.8")
            line += f" Of the {len(null)} method-level null results, {reach} ({spread.text})."
    return line


def closing_pages(record: Record) -> list[Figure]:
    seeds = record.agents.groupby(["task", "config", names.P_NUM_DEMOS])[names.P_SEED].nunique()
    most = int(seeds.max()) if len(seeds) else 0
    min_p = 2.0 / 2 ** most if most else 1.0
    blocks = [
        ("In this record", findings(record)),
        ("What these statistics can claim", [
            "Per agent (the results tables, figures with one seed): whether this trained agent succeeds more or less "
            "often than its paired BC agent on this task's initial conditions and trial noise (or, for a task scored "
            "by return, has a higher mean return on the same reset seeds). Its trials (48 for a chopstick task) are "
            "the sample; the agent is fixed.",
            "Per method (the tables over seeds, figures with several seeds): whether the method at that config beats "
            f"BC over training seeds, by the seed t-test (it holds its 5% level in simulation). The most seeds of any "
            f"config here is {most}; the smallest sign-flip p-value {most} seeds can give is {min_p:.3g}. A null "
            "result is read beside its 'detectable (80%)' gain: the design could easily have missed anything smaller.",
            "Wilson intervals are sound at n = 48 near 0% and 100%, where Wald intervals under-cover badly.",
        ]),
        ("What they cannot claim", [
            "A star on one agent says nothing about training-seed variance: another seed of the same method may "
            "land elsewhere. The paper's stars are of this kind.",
            "The z-test is the paper's and is shown for comparison; near 0% or 100% its normal approximation is "
            "unreliable at this n, which is why Boschloo's exact test stands beside it. Where they disagree, trust "
            "the exact test.",
            "Many comparisons in one figure inflate false positives: the exact-test stars in figures are "
            "Holm-adjusted within the figure, the z-test stars are not (as in the paper).",
            "Hyperparameters chosen by looking at test success (as the reference code's were) would make every p "
            "here optimistic; the study file says how its K and q were chosen.",
            "Results hold for these simulated tasks, initial conditions and noise; they are not real-robot results.",
        ]),
    ]
    return text_pages("What these statistics can and cannot claim", blocks)


def _tables(record: Record, task: str) -> ModuleType:
    """The module drawing the tables of the task's score kind (its `tables`: this one for success; for a return
    `reports.return_tables`), with agent_table, method_table and task_findings of (record, task)."""
    return importlib.import_module(record.scores(task).tables)


def method_tables(record: Record) -> list[Figure]:
    """Per task, the configs run with several training seeds: the claims about methods."""
    return [page for task in record.evaluated_tasks() for page in _tables(record, task).method_table(record, task)]


def agent_tables(record: Record) -> list[Figure]:
    """Per task, one row per trained agent: the claims about single agents (the report's appendix)."""
    return [page for task in record.evaluated_tasks() for page in _tables(record, task).agent_table(record, task)]


def appendix_page(parts: list[tuple[str, str]]) -> Figure:
    """The appendix's cover: its parts (letter and title, with their pages) and what they hold."""
    return text_page("Appendix", [
        ("", ["The detail behind the figures and the method tables before it: each trained agent against its "
              "paired BC agent (claims about that agent alone, not its method), where each agent succeeds, and the "
              "study file as run (it says how the hyperparameters were chosen). Each page's footer names its part."]),
        ("Parts", [f"{part}: {what}" for part, what in parts])])
