"""The figures any study has, whatever its methods: the data ablation (figure 1) and success per initial
condition; and how a figure picks its cells (each method's data-ablation config, the paired BC agent).

Figures that compare with BC use the paired BC agent of each agent (same task, data size, seed, data and
evaluation seeds; the runner's tag).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib import colormaps
from matplotlib.colors import BoundaryNorm, ListedColormap
from matplotlib.figure import Figure

from benchmark import names
from benchmark.stats import statistics as st

from .estimates import Estimate, Versus, estimate, versus_bc
from .layout import (
    FigureOut,
    ReportFigure,
    Unsupported,
    figure_legend,
    key_room,
    log_axis,
    one_line,
    page,
    star_key,
    text_width,
)
from .record import Record, method_order

# The colours a method that declares none gets (`Method.color`), in its order among those: none of the
# shipped methods' own.
PALETTE = ("tab:purple", "tab:green", "tab:red", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")


def method_color(method: str) -> str:
    """The method's colour in figures: its declaration's (`Method.color`), else a colour of PALETTE by its
    place among the registered methods that declare none (an unregistered name: the palette's first)."""
    from baselines.registry import METHODS

    if method in METHODS and METHODS[method].color:
        return METHODS[method].color
    plain = [m for m in METHODS if not METHODS[m].color]
    return PALETTE[plain.index(method) % len(PALETTE) if method in plain else 0]


def method_label(method: str) -> str:
    """The method's name in figures (`Method.label`, else its registered name)."""
    from baselines.registry import METHODS

    return METHODS[method].label or method if method in METHODS else method
STAR_NOTE = ("Stars: z = the paper's pooled two-proportion z-test (unadjusted, as in the paper); B = Boschloo's "
             "exact test, Holm-adjusted over this figure's {m} comparisons with BC; with several training seeds "
             "t = the seed t-test on per-seed paired differences (Holm-adjusted), the seed being the unit, "
             "and z/seed 2+ 0- of 5 = how many seeds' agents the z-test finds better (+) or worse (-) than their own BC "
             "at p<0.05 (claims about single agents). "
             "**** p<0.001, *** p<0.01, ** p<0.05, * p<0.1, ns otherwise; a star's sign is its direction: +** "
             "above BC, \u2212** below BC (a significant loss).")


def tasks_of(frame: pd.DataFrame) -> list[str]:
    return sorted(frame[names.P_TASK].unique())


def by_success(record: Record, frame: pd.DataFrame) -> pd.DataFrame:
    """The rows of tasks scored by success: the ablation figures and success grids plot success rates only
    (a task scored by return appears in figure 1 and in its tables)."""
    return frame[frame[names.P_TASK].map(lambda task: record.scores(task).binary).astype(bool)]


def holm_labels(versus: list[Versus | None]) -> list[str]:
    """Star labels with the exact (or seed-test) p Holm-adjusted across the given comparisons."""
    return ["" if v is None else v.label(p) for v, p in zip(versus, adjusted_p(versus), strict=True)]


def adjusted_p(versus: list[Versus | None]) -> list[float | None]:
    present = [v for v in versus if v is not None]
    adjusted = iter(st.holm([v.p for v in present]))
    return [None if v is None else next(adjusted) for v in versus]


def ablation_configs(record: Record, task: str) -> dict[str, str]:
    """Per method, the config of its data ablation: the one run at the most data sizes."""
    agents = record.agents[record.agents[names.P_TASK] == task]
    chosen = {}
    for method, group in agents.groupby(names.P_METHOD, sort=False):
        stats = group.groupby("config").agg(sizes=(names.P_NUM_DEMOS, "nunique"), cells=(names.T_CELL_ID, "size"))
        stats = stats.reset_index().sort_values(["sizes", "cells", "config"], ascending=[False, False, True])
        chosen[method] = stats["config"].iloc[0]
    order = sorted(chosen, key=lambda m: (method_order(m), m))
    return {m: chosen[m] for m in order}


def cells_of(record: Record, task: str, config: str, num_demos: int) -> list[str]:
    a = record.agents
    mask = (a[names.P_TASK] == task) & (a["config"] == config) & (a[names.P_NUM_DEMOS] == num_demos)
    return sorted(a.loc[mask, names.T_CELL_ID])


def describe(record: Record, cell_id: str) -> str:
    row = record.cell(cell_id)
    return f"{row['config']}, {row[names.P_NUM_DEMOS]} demos, seed {row[names.P_SEED]}"


def errorbar(ax, x, est: Estimate, color) -> None:
    """The estimate with its interval, and each seed's rate as a faint dot when there are several."""
    ax.errorbar([x], [est.rate], yerr=[[est.rate - est.low], [est.high - est.rate]], fmt="o", color=color,
                capsize=3)
    if est.n_seeds > 1:
        ax.scatter([x] * est.n_seeds, est.seed_rates, color=color, s=10, alpha=0.45, zorder=3)


# --- 1. data ablation ---------------------------------------------------------------------------------

def _closest(x: np.ndarray) -> float:
    """The smallest gap between neighbouring values, as a fraction of their range (0 for one value)."""
    span = float(x.max() - x.min())
    return float(np.min(np.diff(np.sort(x)))) / span if span > 0 else 0.0


def data_ablation(record: Record) -> Figure:
    tasks = [t for t in tasks_of(record.agents)
             if record.agents.loc[record.agents[names.P_TASK] == t, names.P_NUM_DEMOS].nunique() >= 2]
    tasks.sort(key=lambda t: not record.scores(t).binary)  # success panels side by side, one y label
    if not tasks:
        raise Unsupported("every task was run at a single data size; a data ablation needs two or more")
    panels = []
    for task in tasks:
        configs = ablation_configs(record, task)
        curves = {}
        for method, config in configs.items():
            sizes = sorted(record.agents.loc[(record.agents[names.P_TASK] == task)
                                             & (record.agents["config"] == config), names.P_NUM_DEMOS].unique())
            curves[method] = (config, sizes, [estimate(record, cells_of(record, task, config, n)) for n in sizes])
        stars_for = []
        if "ccil" in curves:
            config, sizes, _ = curves["ccil"]
            stars_for = [(n, versus_bc(record, cells_of(record, task, config, n))) for n in sizes]
        panels.append((task, curves, stars_for))
    all_versus = [v for _, _, s in panels for _, v in s]
    labels = iter(holm_labels(all_versus))
    shown = "; ".join(f"{t}: " + ", ".join(f"{c[0]}" for c in curves.values()) for t, curves, _ in panels)
    seeds = sorted({int(s) for s in record.agents[names.P_SEED]})
    kinds = list(dict.fromkeys(record.scores(t) for t in tasks))  # in the panels' order
    caption = "".join(kind.curve_caption(shown, seeds, first=i == 0) for i, kind in enumerate(kinds))
    caption += ("Under each panel, per number of demonstrations: CCIL against its paired BC agent. "
                + STAR_NOTE.format(m=len([v for v in all_versus if v is not None])))
    key_lines = max(len(s) for _, _, s in panels) + 1
    fig, axes = page("1. Data ablation: BC, NoiseBC and CCIL", 1, len(panels), caption, left=0.06, legend=True,
                     below=key_room(key_lines), wspace=0.6 if len(kinds) > 1 else 0.25)
    previous_kind = None
    for ax, (task, curves, stars_for) in zip(axes[0], panels, strict=True):
        kind = record.scores(task)
        all_sizes = sorted({n for _, sizes, _ in curves.values() for n in sizes})
        if _closest(np.log(all_sizes)) > _closest(np.asarray(all_sizes, dtype=float)):
            log_axis(ax, "x")  # sizes such as 3, 5, 10, 25, 50: a log axis keeps their labels apart
        for method, (_, sizes, ests) in curves.items():
            color = method_color(method)
            ax.plot(sizes, [e.rate for e in ests], "o-", color=color, label=method_label(method))
            ax.fill_between(sizes, [e.low for e in ests], [e.high for e in ests], color=color, alpha=0.15, lw=0)
            for n, e in zip(sizes, ests, strict=True):
                if e.n_seeds > 1:
                    ax.scatter([n] * e.n_seeds, e.seed_rates, color=color, s=9, alpha=0.4)
        key = [f"{n}: {one_line(next(labels)) or 'no paired BC'}" for n, _ in stars_for]
        star_key(ax, ["CCIL vs BC, per size:", *key] if key else [])
        ax.set_xticks(all_sizes, [str(n) for n in all_sizes], fontsize=8)
        ax.set(title=task, xlabel="demonstrations")
        if kind.name != previous_kind:  # the y quantity is named where it changes, not beside every panel
            ax.set_ylabel(kind.label)
        previous_kind = kind.name
        if kind.ylim is None:
            ax.margins(y=0.1)
        else:
            ax.set_ylim(*kind.ylim)
        ax.grid(alpha=0.3)
    figure_legend(fig, axes)
    return fig


# --- per-task success grids over the initial conditions -------------------------------------------

GRID_ROWS = 26  # agents per page


def ic_grids(record: Record) -> list[FigureOut]:
    """Per task, successes (of the trials) at each initial condition for each agent; pages of GRID_ROWS."""
    out = []
    for task in tasks_of(by_success(record, record.agents)):
        agents = record.agents[record.agents[names.P_TASK] == task]
        ids = list(agents[names.T_CELL_ID])
        pages = [ids[i:i + GRID_ROWS] for i in range(0, len(ids), GRID_ROWS)]
        for number, chunk in enumerate(pages, start=1):
            grid = np.stack([record.outcomes(c).sum(axis=1) for c in chunk])
            trials = record.outcomes(chunk[0]).shape[1]
            suffix = f" ({number}/{len(pages)})" if len(pages) > 1 else ""
            caption = (f"Successes at each of the {grid.shape[1]} initial conditions (of {trials} trials each), one row "
                       f"per agent of {task}, and the agent's total on the right. A column that is dark for every "
                       "agent is an easy placement; one that fails everywhere is hard for every method.")
            rows = [describe(record, c) for c in chunk]
            left = min(0.6, 0.04 + text_width(max(len(r) for r in rows), 7))  # room for the longest row name
            fig, axes = page(f"Success per initial condition: {task}{suffix}", 1, 1, caption, left=left)
            ax = axes[0, 0]
            cmap = ListedColormap(colormaps["Greens"](np.linspace(0.05, 0.9, trials + 1)))
            # Square cells: a few agents give a short grid, not a few very tall rows.
            ax.imshow(grid, cmap=cmap, norm=BoundaryNorm(np.arange(-0.5, trials + 1), trials + 1), aspect="equal")
            for i in range(grid.shape[0]):
                for j in range(grid.shape[1]):
                    ax.text(j, i, str(int(grid[i, j])), ha="center", va="center", fontsize=7,
                            color="white" if grid[i, j] > trials / 2 else "black")
                total = record.outcomes(chunk[i])
                ax.text(grid.shape[1] - 0.3, i, f"{int(total.sum())}/{total.size}", va="center", fontsize=7.5)
            ax.set_yticks(range(len(chunk)), rows, fontsize=7)
            ax.set_xticks(range(grid.shape[1]), [str(i) for i in range(grid.shape[1])], fontsize=7)
            ax.set_xlabel("initial condition")
            ax.set_xlim(-0.5, grid.shape[1] + 1.2)
            ax.set_anchor("N")  # a short grid sits under the title, not in the middle of the page
            out.append(FigureOut(f"ic_grid_{task}_{number}", f"Success per initial condition: {task}{suffix}", fig))
    return out


DATA_ABLATION = ReportFigure("fig1_data_ablation", "Data ablation", data_ablation, order=1)
