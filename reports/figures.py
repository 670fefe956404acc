"""The paper's figures (Results section), drawn from the record alone; each says why when it is skipped.

Every figure is one landscape page: panels, then a caption that names the agents it shows, what the
bands are and which test made every star. Figures that compare with BC use the paired BC agent of
each agent (same task, data size, seed, data and evaluation seeds; the runner's tag).
"""

from __future__ import annotations

import math
import textwrap
import zlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd
from matplotlib import colormaps
from matplotlib.colors import BoundaryNorm, ListedColormap, TwoSlopeNorm
from matplotlib.figure import Figure  # no pyplot: no global figure registry, no GUI backend
from matplotlib.ticker import NullFormatter

from baselines import ccil
from benchmark import names
from benchmark import statistics as st

from .estimates import Estimate, Versus, estimate, versus_bc
from .record import Record

PAGE = (11.69, 8.27)  # A4 landscape, inches
DPI = 100
METHOD_COLORS = {"bc": "0.3", "noise_bc": "tab:orange", "ccil": "tab:blue"}
METHOD_NAMES = {"bc": "BC", "noise_bc": "NoiseBC", "ccil": "CCIL"}
CLUSTER_COLORS = {0: "tab:blue", 1: "tab:green"}  # the paper's colours: blue free space, green contact
CLUSTER_NAMES = {0: "low-error cluster", 1: "high-error cluster"}
MAX_SCATTER = 4000  # labels drawn per scatter (a fixed subsample): enough to see clusters, small PDFs
STAR_NOTE = ("Stars: z = the paper's pooled two-proportion z-test (unadjusted, as in the paper); B = Boschloo's "
             "exact test, Holm-adjusted over this figure's {m} comparisons with BC; with several training seeds "
             "sf = exact sign-flip test on per-seed paired differences (Holm-adjusted), the seed being the unit, "
             "and z/seed 2+ 0- of 5 = how many seeds' agents the z-test finds better (+) or worse (-) than their own BC "
             "at p<0.05 (claims about single agents). "
             "**** p<0.001, *** p<0.01, ** p<0.05, * p<0.1, ns otherwise.")


class Unsupported(Exception):
    """The study's data cannot support a figure; the message says why."""


@dataclass
class FigureOut:
    name: str  # file stem, e.g. "fig1_data_ablation"
    title: str
    figure: Figure | None
    skipped: str | None = None  # the reason, when figure is None


# --- layout helpers -----------------------------------------------------------------------------------

def _page(title: str, rows: int, cols: int, caption: str, left: float = 0.07,
          **subplot_kw) -> tuple[Figure, np.ndarray]:
    """A landscape page with a title, a grid of panels and a wrapped caption underneath."""
    fig = Figure(figsize=PAGE, dpi=DPI)
    lines = textwrap.wrap(caption, 175)
    bottom = 0.09 + 0.021 * len(lines)
    axes = fig.subplots(rows, cols, squeeze=False, subplot_kw=subplot_kw,
                        gridspec_kw={"top": 0.88, "bottom": bottom, "left": left, "right": 0.97,
                                     "hspace": 0.45, "wspace": 0.28})
    fig.suptitle(title, fontsize=14, fontweight="bold")
    fig.text(0.05, 0.025, "\n".join(lines), fontsize=8.5, va="bottom", ha="left")
    return fig, axes


def _fmt_k(value: float) -> str:
    return "∞" if math.isinf(value) else f"{value:g}"


def _tasks(frame: pd.DataFrame) -> list[str]:
    return sorted(frame[names.P_TASK].unique())


def _by_success(record: Record, frame: pd.DataFrame) -> pd.DataFrame:
    """The rows of tasks scored by success: the ablation figures and success grids plot success rates only
    (a task scored by return appears in figure 1 and in its tables)."""
    return frame[frame[names.P_TASK].map(record.score_kind) == "success"]


def _holm_labels(versus: list[Versus | None]) -> list[str]:
    """Star labels with the exact (or sign-flip) p Holm-adjusted across the given comparisons."""
    present = [v for v in versus if v is not None]
    adjusted = iter(st.holm([v.p for v in present]))
    return ["" if v is None else v.label(next(adjusted)) for v in versus]


def _adjusted(versus: list[Versus | None]) -> list[float | None]:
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
    order = sorted(chosen, key=lambda m: (list(METHOD_COLORS).index(m) if m in METHOD_COLORS else 9, m))
    return {m: chosen[m] for m in order}


def _cells_of(record: Record, task: str, config: str, num_demos: int) -> list[str]:
    a = record.agents
    mask = (a[names.P_TASK] == task) & (a["config"] == config) & (a[names.P_NUM_DEMOS] == num_demos)
    return sorted(a.loc[mask, names.T_CELL_ID])


def _bc_estimate(record: Record, task: str, num_demos: int) -> Estimate | None:
    bc = ablation_configs(record, task).get("bc")
    cells = _cells_of(record, task, bc, num_demos) if bc else []
    return estimate(record, cells) if cells else None


def _annotate(ax, x: float, y: float, text: str, **kw) -> None:
    ax.annotate(text, (x, y), textcoords="offset points", xytext=(0, 4), ha="center", va="bottom",
                fontsize=7.5, **kw)


def _errorbar(ax, x, est: Estimate, color) -> None:
    """The estimate with its interval, and each seed's rate as a faint dot when there are several."""
    ax.errorbar([x], [est.rate], yerr=[[est.rate - est.low], [est.high - est.rate]], fmt="o", color=color,
                capsize=3)
    if est.n_seeds > 1:
        ax.scatter([x] * est.n_seeds, est.seed_rates, color=color, s=10, alpha=0.45, zorder=3)


# --- 1. data ablation ---------------------------------------------------------------------------------

def data_ablation(record: Record) -> Figure:
    tasks = [t for t in _tasks(record.agents)
             if record.agents.loc[record.agents[names.P_TASK] == t, names.P_NUM_DEMOS].nunique() >= 2]
    if not tasks:
        raise Unsupported("every task was run at a single data size; a data ablation needs two or more")
    panels = []
    for task in tasks:
        configs = ablation_configs(record, task)
        curves = {}
        for method, config in configs.items():
            sizes = sorted(record.agents.loc[(record.agents[names.P_TASK] == task)
                                             & (record.agents["config"] == config), names.P_NUM_DEMOS].unique())
            curves[method] = (config, sizes, [estimate(record, _cells_of(record, task, config, n)) for n in sizes])
        stars_for = []
        if "ccil" in curves:
            config, sizes, _ = curves["ccil"]
            stars_for = [(n, versus_bc(record, _cells_of(record, task, config, n))) for n in sizes]
        panels.append((task, curves, stars_for))
    all_versus = [v for _, _, s in panels for _, v in s]
    labels = iter(_holm_labels(all_versus))
    shown = "; ".join(f"{t}: " + ", ".join(f"{c[0]}" for c in curves.values()) for t, curves, _ in panels)
    seeds = sorted({int(s) for s in record.agents[names.P_SEED]})
    kinds = {record.score_kind(t) for t in tasks}
    caption = ""
    if "success" in kinds:
        caption += (f"Success rate against the number of demonstrations, one panel per task. Agents: {shown}. "
                    f"Lines: success rate (mean over training seeds {seeds} where several); bands: Wilson 95% "
                    "interval for one seed, percentile bootstrap over seeds and initial conditions for several "
                    "(faint dots: single seeds). ")
    if "return" in kinds:
        caption += (("Panels of tasks scored by return: " if "success" in kinds else
                     f"Mean episode return against the number of demonstrations, one panel per task. Agents: {shown}. ")
                    + f"Lines: mean return (over training seeds {seeds} where several); bands: percentile bootstrap "
                    "over episodes for one seed, over seeds and episodes for several (faint dots: single seeds); stars "
                    "by Welch's t-test (W) for one seed, the seed t-test over seeds for several. ")
    caption += ("Stars above each size compare CCIL with its paired BC agent. "
                + STAR_NOTE.format(m=len([v for v in all_versus if v is not None])))
    fig, axes = _page("1. Data ablation: BC, NoiseBC and CCIL", 1, len(panels), caption)
    for ax, (task, curves, stars_for) in zip(axes[0], panels, strict=True):
        for method, (config, sizes, ests) in curves.items():
            color = METHOD_COLORS.get(method, "tab:purple")
            ax.plot(sizes, [e.rate for e in ests], "o-", color=color, label=f"{METHOD_NAMES.get(method, method)}"
                    f" ({config})" if config != method else METHOD_NAMES.get(method, method))
            ax.fill_between(sizes, [e.low for e in ests], [e.high for e in ests], color=color, alpha=0.15, lw=0)
            for n, e in zip(sizes, ests, strict=True):
                if e.n_seeds > 1:
                    ax.scatter([n] * e.n_seeds, e.seed_rates, color=color, s=9, alpha=0.4)
        by_return = record.score_kind(task) == "return"
        for n, _ in stars_for:
            text = next(labels)
            top = max(e.high for _, sizes, ests in curves.values() for m, e in zip(sizes, ests, strict=True) if m == n)
            _annotate(ax, n, top if by_return else min(top, 1.0), text)
        all_sizes = sorted({n for _, sizes, _ in curves.values() for n in sizes})
        ax.set(title=task, xlabel="number of demonstrations", xticks=all_sizes)
        if by_return:
            ax.set(ylabel="mean episode return")
            ax.margins(y=0.15)
        else:
            ax.set(ylabel="success rate", ylim=(-0.02, 1.12))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7.5, loc="lower right")
    return fig


# --- 2. local Lipschitz coefficients against K ------------------------------------------------------

def local_lipschitz(record: Record) -> Figure:
    c = record.cells
    models = c[c[ccil.P_LIPSCHITZ].notna() & c[ccil.M_LOCAL_L_MEAN].notna()].copy()
    # One point per dynamics model: agents sharing a model (task, demos, seed, K) report the same numbers.
    models["dynamics_first"] = (models[names.P_CELL_KIND] != "dynamics").astype(int)
    models = models.sort_values(["dynamics_first", names.T_CELL_ID]).drop_duplicates(
        [names.P_TASK, names.P_NUM_DEMOS, names.P_SEED, ccil.P_LIPSCHITZ])
    panels = []
    for task in _tasks(models):
        m = models[models[names.P_TASK] == task]
        counts = m.groupby(names.P_NUM_DEMOS)[ccil.P_LIPSCHITZ].nunique()
        if counts.max() >= 2:
            n = int(counts.sort_index().idxmax())
            panels.append((task, n, m[m[names.P_NUM_DEMOS] == n]))
    if not panels:
        raise Unsupported("no task has dynamics models trained at two or more Lipschitz constraints K "
                          f"with the {ccil.M_LOCAL_L_MEAN} metrics")
    caption = ("Local Lipschitz coefficients of the learned dynamics model f (spectral norm of its Jacobian with "
               "respect to (s, a), in the normalised coordinates the network sees), over the demonstration "
               "data, against the Lipschitz constraint K (∞ = unconstrained). Dots: mean; bars: middle 95% "
               "(2.5th to 97.5th percentile); averaged over training seeds where several. Dashed: the constraint K "
               "itself, which bounds every coefficient. "
               + " ".join(f"{t}: {n} demos, {len(g)} models." for t, n, g in panels))
    fig, axes = _page("2. Local Lipschitz coefficients against the Lipschitz constraint", 1, len(panels), caption)
    for ax, (task, _, m) in zip(axes[0], panels, strict=True):
        per_k = m.groupby(ccil.P_LIPSCHITZ)[[ccil.M_LOCAL_L_MEAN, ccil.M_LOCAL_L_P2_5,
                                               ccil.M_LOCAL_L_P97_5]].mean().sort_index()
        x = np.arange(len(per_k))
        mean = per_k[ccil.M_LOCAL_L_MEAN].to_numpy()
        ax.errorbar(x, mean, yerr=[mean - per_k[ccil.M_LOCAL_L_P2_5], per_k[ccil.M_LOCAL_L_P97_5] - mean],
                    fmt="o-", color="tab:blue", capsize=4, label="mean, middle 95%")
        finite = [(i, k) for i, k in enumerate(per_k.index) if not math.isinf(k)]
        if finite:
            ax.plot([i for i, _ in finite], [k for _, k in finite], "--", color="0.5", label="constraint K")
        ax.set_xticks(x, [_fmt_k(k) for k in per_k.index])
        ax.set(title=task, xlabel="Lipschitz constraint K", ylabel="local Lipschitz coefficient")
        _log(ax, "y")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return fig


# --- 3. and 4. labels --------------------------------------------------------------------------------

LABEL_ARRAYS = ("local_lipschitz", "label_distance", "label_bound", "label_cluster", "source_state",
                "demo_index", "time_index")


def _label_cell(record: Record, task: str, unconstrained: bool = False) -> tuple[str, dict] | None:
    """The CCIL agent whose labels a figure shows: the data-ablation config at its smallest size.

    Falls back to other CCIL agents of the task (in a fixed order) when that one has no diagnostics.
    """
    a = record.agents
    agents = a[(a[names.P_TASK] == task) & (a[names.P_METHOD] == "ccil")].copy()
    if unconstrained:
        agents = agents[np.isinf(agents[ccil.P_LIPSCHITZ].astype(float))]
    if agents.empty:
        return None
    headline = ablation_configs(record, task).get("ccil")
    agents["not_headline"] = (agents["config"] != headline).astype(int)
    agents = agents.sort_values(["not_headline", names.P_NUM_DEMOS, names.P_SEED, names.T_CELL_ID])
    for cell_id in agents[names.T_CELL_ID][:5]:
        diag = record.diagnostics(cell_id)
        if diag is not None and all(k in diag for k in LABEL_ARRAYS) and len(diag["label_bound"]):
            return cell_id, diag
    return None


def _describe(record: Record, cell_id: str) -> str:
    row = record.cell(cell_id)
    return f"{row['config']}, {row[names.P_NUM_DEMOS]} demos, seed {row[names.P_SEED]}"


def _subsample(n: int, cell_id: str) -> np.ndarray:
    if n <= MAX_SCATTER:
        return np.arange(n)
    # crc32, not hash(): Python's hash is salted per process and would change the report's bytes.
    rng = np.random.default_rng(zlib.crc32(cell_id.encode()))
    return np.sort(rng.choice(n, MAX_SCATTER, replace=False))


def _label_panels(record: Record) -> list[tuple[str, tuple[str, dict]]]:
    """(task, (cell id, diagnostics)) for each task with a CCIL agent whose labels figures 3 and 4 show."""
    panels = [(t, found) for t in _tasks(record.agents) if (found := _label_cell(record, t))]
    if not panels:
        raise Unsupported("no CCIL agent with label diagnostics (ccil_diagnostics.npz) in the record")
    return panels


def label_scatter(record: Record) -> Figure:
    panels = _label_panels(record)
    caption = ("Every corrective label of one CCIL agent per task: the local Lipschitz coefficient of the dynamics "
               "model at the expert state-action it came from, against the label's distance from that state "
               "(normalised coordinates), coloured by the k-means cluster the method assigned (the low-error "
               "cluster has the smaller mean error bound). Agents: "
               + "; ".join(f"{t}: {_describe(record, c)} ({len(d['label_bound'])} labels"
                           f"{', ' + str(MAX_SCATTER) + ' shown' if len(d['label_bound']) > MAX_SCATTER else ''})"
                           for t, (c, d) in panels) + ".")
    fig, axes = _page("3. Corrective labels: local Lipschitz coefficient against label distance", 1, len(panels),
                      caption)
    for ax, (task, (cell_id, d)) in zip(axes[0], panels, strict=True):
        idx = _subsample(len(d["label_bound"]), cell_id)
        for cluster in (0, 1):
            sel = idx[d["label_cluster"][idx] == cluster]
            ax.scatter(d["label_distance"][sel], d["local_lipschitz"][sel], s=5, alpha=0.5, rasterized=True,
                       color=CLUSTER_COLORS[cluster], label=f"{CLUSTER_NAMES[cluster]} ({int(np.sum(d['label_cluster'] == cluster))})")
        _log_if_wide(ax, d["label_distance"], d["local_lipschitz"])
        ax.set(title=task, xlabel="label distance ||s_G - s*||", ylabel="local Lipschitz coefficient")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, markerscale=3)
    return fig


def _log(ax, which: str) -> None:
    """A log scale on axis which ("x" or "y"), labelled on the decades only (minor labels collide)."""
    getattr(ax, f"set_{which}scale")("log")
    getattr(ax, f"{which}axis").set_minor_formatter(NullFormatter())


def _wide(values) -> bool:
    """Positive values spanning two decades or more: worth a log scale (and it gets decade labels)."""
    v = np.asarray(values, dtype=float)
    return v.size > 0 and bool(np.all(v > 0)) and float(v.max() / v.min()) >= 100.0


def _log_if_wide(ax, x=None, y=None) -> None:
    if x is not None and _wide(x):
        _log(ax, "x")
    if y is not None and _wide(y):
        _log(ax, "y")


def trajectory_labels(record: Record) -> Figure:
    panels = _label_panels(record)
    caption = ("The labels generated along one expert demonstration (the first in the agent's data), coloured by "
               "cluster. Left: the end-effector path, x against z, from the `ee_pos` part of the task's "
               "observation layout (positions as observed; a task without one, such as a gymnasium "
               "locomotion env, has no path panel). "
               "Right: the local Lipschitz coefficient at each step. A large coefficient means a small trust region "
               "around the data (the paper finds these near contact), a small one a large trust region (free "
               "motion). Agents: "
               + "; ".join(f"{t}: {_describe(record, c)}" for t, (c, _) in panels) + ".")
    fig, axes = _page("4. Labels along one expert trajectory", len(panels), 2, caption)
    for row, (task, (_, d)) in zip(axes, panels, strict=True):
        demo = int(np.min(d["demo_index"]))
        mask = d["demo_index"] == demo
        order = np.argsort(d["time_index"][mask], kind="stable")
        t = d["time_index"][mask][order]
        cluster = d["label_cluster"][mask][order]
        path, local = row
        ee = _ee_position(task)
        if ee is None:
            path.axis("off")
            path.text(0.5, 0.5, f"{task}: no end-effector position\nin its observation layout", ha="center",
                      va="center", transform=path.transAxes)
        else:
            pos = d["source_state"][mask][order, ee]
            path.plot(pos[:, 0], pos[:, 2], color="0.7", lw=1, zorder=1)
            path.scatter(pos[:1, 0], pos[:1, 2], marker="s", s=60, facecolors="none", edgecolors="k", zorder=3,
                         label="start")
            for c in (0, 1):
                sel = cluster == c
                path.scatter(pos[sel, 0], pos[sel, 2], s=14, color=CLUSTER_COLORS[c], label=CLUSTER_NAMES[c],
                             zorder=2)
            path.set(title=f"{task}: demo {demo}, end-effector path", xlabel="ee x", ylabel="ee z")
            path.grid(alpha=0.3)
            path.legend(fontsize=8)
        for c in (0, 1):
            sel = cluster == c
            local.scatter(t[sel], d["local_lipschitz"][mask][order][sel], s=14, color=CLUSTER_COLORS[c],
                          label=CLUSTER_NAMES[c])
        local.set(title=f"{task}: demo {demo}, along time", xlabel="time step",
                  ylabel="local Lipschitz coefficient")
        _log_if_wide(local, y=d["local_lipschitz"][mask])
        local.grid(alpha=0.3)
        local.legend(fontsize=8)
    return fig


def _ee_position(task: str) -> slice | None:
    """Where the end-effector position sits in the task's observation, if it has one."""
    from tasks.registry import get_task

    parts = [p for p in get_task(task).obs_layout.parts if p.name == "ee_pos"]
    return parts[0].slice if parts else None


# --- 5. and 6. label selection ---------------------------------------------------------------------

CLUSTER_SELECTIONS = ("low", "high", "all")
SELECTION_NAMES = {"low": "low-error cluster", "high": "high-error cluster", "all": "both clusters"}


def cluster_ablation(record: Record) -> Figure:
    a = _by_success(record, record.agents)
    clusters = a[a[ccil.P_LABEL_SELECTION].isin(CLUSTER_SELECTIONS)] if ccil.P_LABEL_SELECTION in a else a[:0]
    if clusters.empty:
        raise Unsupported("no CCIL agents trained with label_selection low, high or all (the cluster ablation)")
    panels = []
    for (task, n), group in clusters.groupby([names.P_TASK, names.P_NUM_DEMOS], sort=True):
        bars = []
        bc = _bc_estimate(record, task, n)
        if bc is not None:
            bars.append(("BC", bc, None, METHOD_COLORS["bc"]))
        for sel in CLUSTER_SELECTIONS:
            configs = group[group[ccil.P_LABEL_SELECTION] == sel].groupby("config", sort=True)
            for config, cells in configs:
                ids = sorted(cells[names.T_CELL_ID])
                color = {"low": CLUSTER_COLORS[0], "high": CLUSTER_COLORS[1], "all": "tab:purple"}[sel]
                name = SELECTION_NAMES[sel] + (f"\n({config})" if len(configs) > 1 else "")
                bars.append((name, estimate(record, ids), versus_bc(record, ids), color))
        panels.append((task, n, bars))
    versus = [b[2] for _, _, bars in panels for b in bars if b[0] != "BC"]
    labels = iter(_holm_labels(versus))
    configs = "; ".join(f"{t}, {n} demos: " + ", ".join(sorted(set(clusters.loc[(clusters[names.P_TASK] == t)
                        & (clusters[names.P_NUM_DEMOS] == n), "config"]))) for t, n, _ in panels)
    caption = ("Success when CCIL trains on the labels of the low-error cluster only, the high-error cluster only, or "
               f"both, against BC with the same data ({configs}). Bars: success rate with its 95% interval (Wilson for one seed, "
               "bootstrap over seeds and initial conditions for several). "
               + STAR_NOTE.format(m=len([v for v in versus if v is not None])))
    fig, axes = _page("5. Cluster ablation", 1, len(panels), caption)
    for ax, (task, n, bars) in zip(axes[0], panels, strict=True):
        for i, (name, est, v, color) in enumerate(bars):
            ax.bar(i, est.rate, color=color, alpha=0.75)
            _errorbar(ax, i, est, "black")
            if name != "BC":
                _annotate(ax, i, est.high, next(labels) if v is not None else "no paired BC")
        ax.set_xticks(range(len(bars)), [b[0] for b in bars], fontsize=8)
        ax.set(title=f"{task}, {n} demos", ylabel="success rate", ylim=(0, 1.12))
        ax.grid(alpha=0.3, axis="y")
    return fig


def _quantile_cells(record: Record) -> pd.DataFrame:
    a = _by_success(record, record.agents)
    if ccil.P_QUANTILE not in a or ccil.P_LABEL_SELECTION not in a:
        return a[:0]
    return a[(a[names.P_METHOD] == "ccil") & (a[ccil.P_LABEL_SELECTION] == "quantile") & a[ccil.P_QUANTILE].notna()]


def _sweep_key(record: Record) -> list[str]:
    """The hyperparameters (besides quantile) that define one quantile sweep."""
    return [names.P_TASK, names.P_NUM_DEMOS] + [h for h in record.hyperparameters if h != ccil.P_QUANTILE]


def quantile_ablation(record: Record) -> Figure:
    cells = _quantile_cells(record)
    panels = []
    for task in _tasks(cells):
        best = None
        for key, group in cells[cells[names.P_TASK] == task].groupby(_sweep_key(record), sort=True, dropna=False):
            count = group[ccil.P_QUANTILE].nunique()
            if count >= 3 and (best is None or count > best[0]):
                best = (count, key, group)
        if best:
            panels.append((task, best[2]))
    if not panels:
        raise Unsupported("no task has CCIL agents at three or more label rejection quantiles with everything "
                          "else equal")
    series = []
    for task, group in panels:
        n = int(group[names.P_NUM_DEMOS].iloc[0])
        points = []
        for q, g in group.groupby(ccil.P_QUANTILE, sort=True):
            ids = sorted(g[names.T_CELL_ID])
            points.append((float(q), estimate(record, ids), versus_bc(record, ids)))
        series.append((task, n, group, points, _bc_estimate(record, task, n)))
    versus = [v for *_, points, _ in series for _, _, v in points]
    labels = iter(_holm_labels(versus))
    k_text = "; ".join(f"{t}: {n} demos, K = {_fmt_k(float(g[ccil.P_LIPSCHITZ].iloc[0]))}"
                       for t, n, g, _, _ in series)
    caption = ("Success against the label rejection quantile q (labels with error bounds at or above the q-quantile "
               f"are rejected: q = 0 keeps none, so CCIL trains on BC's data; q = 1 keeps all). {k_text}. Band: 95% "
               "interval (Wilson for one seed, bootstrap over seeds and initial conditions for several). Grey line and "
               "band: BC with the same data. " + STAR_NOTE.format(m=len([v for v in versus if v is not None])))
    fig, axes = _page("6. Quantile ablation", 1, len(series), caption)
    for ax, (task, n, _, points, bc) in zip(axes[0], series, strict=True):
        qs = [p[0] for p in points]
        ax.plot(qs, [p[1].rate for p in points], "o-", color=METHOD_COLORS["ccil"], label="CCIL")
        ax.fill_between(qs, [p[1].low for p in points], [p[1].high for p in points], color=METHOD_COLORS["ccil"],
                        alpha=0.15, lw=0)
        if bc is not None:
            ax.axhline(bc.rate, color=METHOD_COLORS["bc"], ls="--", label=f"BC ({bc.rate:.0%})")
            ax.axhspan(bc.low, bc.high, color=METHOD_COLORS["bc"], alpha=0.1, lw=0)
        for q, est, _ in points:
            _annotate(ax, q, est.high, next(labels))
        ax.set(title=f"{task}, {n} demos", xlabel="label rejection quantile q", ylabel="success rate",
               ylim=(-0.02, 1.12), xticks=qs)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    return fig


# --- 7. Lipschitz x quantile grid -------------------------------------------------------------------

def lipschitz_quantile_grid(record: Record) -> Figure:
    cells = _quantile_cells(record)
    panels = []
    for task in _tasks(cells):
        t = cells[cells[names.P_TASK] == task]
        # Candidates: each data size, and each of the study's experiments at one data size; a study that
        # names a K x q experiment gets that rectangle, not its union with other sweeps at the same size.
        candidates = [(0, n, g) for n, g in t.groupby(names.P_NUM_DEMOS, sort=True)]
        for experiment in sorted({e for es in t["experiments"] for e in es}):
            in_experiment = t[t["experiments"].map(lambda es, e=experiment: e in es)]
            candidates += [(1, n, g) for n, g in in_experiment.groupby(names.P_NUM_DEMOS, sort=True)]
        best = None
        for named, n, g in candidates:
            if g[ccil.P_LIPSCHITZ].nunique() >= 2 and g[ccil.P_QUANTILE].nunique() >= 2:
                rank = (named, len(g.groupby([ccil.P_LIPSCHITZ, ccil.P_QUANTILE])))
                if best is None or rank > best[0]:
                    best = (rank, n, g)
        if best:
            panels.append((task, int(best[1]), best[2]))
    if not panels:
        raise Unsupported("no task has CCIL agents at two or more Lipschitz constraints crossed with two or more "
                          "quantiles at one data size")
    grids = []
    for task, n, g in panels:
        ks = sorted(g[ccil.P_LIPSCHITZ].unique())
        qs = sorted(g[ccil.P_QUANTILE].unique())
        entries = {}
        for (k, q), cell in g.groupby([ccil.P_LIPSCHITZ, ccil.P_QUANTILE], sort=True):
            # Several configs per (K, q) (e.g. other generators) would overwrite: take the first config only.
            config = sorted(cell["config"].unique())[0]
            ids = sorted(cell.loc[cell["config"] == config, names.T_CELL_ID])
            entries[(k, q)] = (estimate(record, ids), versus_bc(record, ids))
        grids.append((task, n, ks, qs, entries, _bc_estimate(record, task, n)))
    versus = [v for *_, entries, _ in grids for _, v in entries.values()]
    adjusted = iter(_adjusted(versus))
    m = len([v for v in versus if v is not None])
    caption = ("Success of CCIL for each Lipschitz constraint K (rows; ∞ = unconstrained) and label rejection quantile "
               "q (columns). Colour: success minus BC's with the same data (green above BC, red below). A cell is "
               f"crossed out unless it differs from BC at p < 0.05 by the exact test (Boschloo; sign-flip over seeds "
               f"when several), Holm-adjusted over the figure's {m} cells; each cell also shows the paper's "
               "unadjusted z-test stars (per seed when several). " + "; ".join(f"{t}: {n} demos, BC {bc.rate:.0%}" if bc else f"{t}: no BC"
                                                         for t, n, _, _, _, bc in grids) + ".")
    fig, axes = _page("7. Lipschitz constraint x label rejection quantile", 1, len(grids), caption)
    for ax, (task, n, ks, qs, entries, bc) in zip(axes[0], grids, strict=True):
        diff = np.full((len(ks), len(qs)), np.nan)
        for (k, q), (est, _) in entries.items():
            diff[ks.index(k), qs.index(q)] = est.rate - (bc.rate if bc else np.nan)
        span = max(0.05, float(np.nanmax(np.abs(diff))) if np.isfinite(diff).any() else 0.05)
        ax.imshow(diff, cmap="RdYlGn", norm=TwoSlopeNorm(0.0, -span, span), aspect="auto")
        for (k, q), (est, v) in entries.items():
            i, j = ks.index(k), qs.index(q)
            p = next(adjusted) if v is not None else None
            if v is None:
                z = ""
            elif v.agent is not None:
                z = f"z {v.agent.stars_z}"
            else:
                z = v.seed_counts()
            exact = f"{'B' if v is not None and v.agent is not None else 'sf'} {st.stars(p)}" if p is not None else "no BC"
            ax.text(j, i, f"{est.rate:.0%}\n{z}\n{exact}", ha="center", va="center", fontsize=8)
            if p is None or p >= 0.05:
                ax.plot([j - 0.45, j + 0.45], [i - 0.45, i + 0.45], color="0.2", lw=1)
                ax.plot([j - 0.45, j + 0.45], [i + 0.45, i - 0.45], color="0.2", lw=1)
        ax.set_xticks(range(len(qs)), [f"{q:g}" for q in qs])
        ax.set_yticks(range(len(ks)), [_fmt_k(k) for k in ks])
        ax.set(title=f"{task}, {n} demos", xlabel="label rejection quantile q", ylabel="Lipschitz constraint K")
    return fig


# --- 8. tuning aids ----------------------------------------------------------------------------------

def _k_of(record: Record, cell_id: str) -> float:
    return float(record.cell(cell_id)[ccil.P_LIPSCHITZ])


def _dynamics_cell(record: Record, task: str) -> tuple[str, dict] | None:
    """The model whose local coefficients figure 8 shows: unconstrained if the study has one, else the
    least constrained (dynamics-only cells first: they cover every transition)."""
    c = record.cells
    models = c[(c[names.P_TASK] == task) & c[ccil.P_LIPSCHITZ].notna()]
    models = models.assign(agent=(models[names.P_CELL_KIND] == "agent").astype(int),
                           minus_k=-models[ccil.P_LIPSCHITZ].astype(float))
    order = models.sort_values(["minus_k", "agent", names.P_NUM_DEMOS, names.P_SEED, names.T_CELL_ID])
    for cell_id in order[names.T_CELL_ID][:5]:
        diag = record.diagnostics(cell_id)
        if diag is not None and "local_lipschitz" in diag and len(diag["local_lipschitz"]):
            return cell_id, diag
    return None


def tuning_aids(record: Record) -> Figure:
    rows = []
    for task in _tasks(record.cells):
        hist = _dynamics_cell(record, task)
        cdf = _label_cell(record, task, unconstrained=True) or _label_cell(record, task)
        if hist or cdf:
            rows.append((task, hist, cdf))
    if not rows:
        raise Unsupported("no dynamics model with diagnostics (ccil_diagnostics.npz) in the record")
    constrained = any(not math.isinf(_k_of(record, x[0])) for _, h, c in rows for x in (h, c) if x)
    caption = ("The paper's tuning procedure, which picks K and q without looking at test success. Left: the "
               "distribution of local Lipschitz coefficients of a dynamics model over the demonstration data; for an "
               "unconstrained model (K = ∞) a constraint K well above its bulk leaves the model as it is. Right: the "
               "CDF of the labels' error bounds; the rejection quantile q cuts its tail (dashed: the quantiles this "
               "study ran). "
               + ("Where this study has no unconstrained model, a panel shows the least constrained one (its K in the "
                  "title); the procedure proper needs K = ∞. " if constrained else "")
               + "; ".join(f"{t}: " + ", ".join(x for x in (f"histogram {_describe(record, h[0])}" if h else "",
                                                            f"CDF {_describe(record, c[0])}" if c else "") if x)
                           for t, h, c in rows) + ".")
    fig, axes = _page("8. Tuning aids: local Lipschitz coefficients and label error bounds", len(rows), 2, caption)
    quantiles = sorted(record.agents.loc[record.agents[names.P_METHOD] == "ccil", ccil.P_QUANTILE].dropna().unique())
    for (task, hist, cdf), (left, right) in zip(rows, axes, strict=True):
        if hist:
            values = np.asarray(hist[1]["local_lipschitz"], dtype=float)
            bins = np.geomspace(values.min(), values.max(), 50) if _wide(values) else 50
            left.hist(values, bins=bins, color="tab:blue", alpha=0.8)
            _log_if_wide(left, x=values)
            left.axvline(np.mean(values), color="k", ls="--", lw=1, label=f"mean {np.mean(values):.3g}")
            k = _k_of(record, hist[0])
            if not math.isinf(k):
                left.axvline(k, color="tab:red", ls=":", lw=1.5, label=f"constraint K = {k:g}")
            left.legend(fontsize=8)
            left.set(title=f"{task}: local Lipschitz coefficients, K = {_fmt_k(_k_of(record, hist[0]))}",
                     xlabel="local Lipschitz coefficient", ylabel="count")
        else:
            left.set_axis_off()
            left.text(0.5, 0.5, "no dynamics diagnostics", ha="center", transform=left.transAxes)
        if cdf:
            bounds = np.sort(np.asarray(cdf[1]["label_bound"], dtype=float))
            right.plot(bounds, np.arange(1, len(bounds) + 1) / len(bounds), color="tab:blue")
            _log_if_wide(right, x=bounds)
            for q in quantiles:
                if 0 < q < 1:
                    right.axvline(np.quantile(bounds, q), color="0.5", ls="--", lw=0.8)
                    right.text(np.quantile(bounds, q), 0.02, f"q={q:g}", rotation=90, fontsize=7, va="bottom")
            right.set(title=f"{task}: label error bounds, K = {_fmt_k(_k_of(record, cdf[0]))}",
                      xlabel="label error bound", ylabel="CDF", ylim=(0, 1.02))
        else:
            right.set_axis_off()
            right.text(0.5, 0.5, "no CCIL agent with labels", ha="center", transform=right.transAxes)
        for ax in (left, right):
            ax.grid(alpha=0.3)
    return fig


# --- per-task success grids over the initial conditions -------------------------------------------

GRID_ROWS = 26  # agents per page


def ic_grids(record: Record) -> list[FigureOut]:
    """Per task, successes (of the trials) at each initial condition for each agent; pages of GRID_ROWS."""
    out = []
    for task in _tasks(_by_success(record, record.agents)):
        agents = record.agents[record.agents[names.P_TASK] == task]
        ids = list(agents[names.T_CELL_ID])
        pages = [ids[i:i + GRID_ROWS] for i in range(0, len(ids), GRID_ROWS)]
        for page, chunk in enumerate(pages, start=1):
            grid = np.stack([record.outcomes(c).sum(axis=1) for c in chunk])
            trials = record.outcomes(chunk[0]).shape[1]
            suffix = f" ({page}/{len(pages)})" if len(pages) > 1 else ""
            caption = (f"Successes at each of the {grid.shape[1]} initial conditions (of {trials} trials each), one row "
                       f"per agent of {task}, and the agent's total on the right. A column that is dark for every "
                       "agent is an easy placement; one that fails everywhere is hard for every method.")
            fig, axes = _page(f"Success per initial condition: {task}{suffix}", 1, 1, caption, left=0.3)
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
            ax.set_yticks(range(len(chunk)), [f"{_describe(record, c)}" for c in chunk], fontsize=7)
            ax.set_xticks(range(grid.shape[1]), [str(i) for i in range(grid.shape[1])], fontsize=7)
            ax.set_xlabel("initial condition")
            ax.set_xlim(-0.5, grid.shape[1] + 1.2)
            ax.set_anchor("N")  # a short grid sits under the title, not in the middle of the page
            out.append(FigureOut(f"ic_grid_{task}_{page}", f"Success per initial condition: {task}{suffix}", fig))
    return out


# The numbered figures, in the paper's order: (file stem, title, function).
FIGURES: tuple[tuple[str, str, Callable[[Record], Figure]], ...] = (
    ("fig1_data_ablation", "1. Data ablation", data_ablation),
    ("fig2_local_lipschitz", "2. Local Lipschitz coefficients against K", local_lipschitz),
    ("fig3_label_scatter", "3. Labels: local Lipschitz against label distance", label_scatter),
    ("fig4_trajectory_labels", "4. Labels along one expert trajectory", trajectory_labels),
    ("fig5_cluster_ablation", "5. Cluster ablation", cluster_ablation),
    ("fig6_quantile_ablation", "6. Quantile ablation", quantile_ablation),
    ("fig7_lipschitz_quantile_grid", "7. Lipschitz x quantile grid", lipschitz_quantile_grid),
    ("fig8_tuning_aids", "8. Tuning aids", tuning_aids),
)


def draw_figures(record: Record) -> list[FigureOut]:
    """Every numbered figure (drawn or skipped with its reason)."""
    out = []
    for name, title, draw in FIGURES:
        try:
            out.append(FigureOut(name, title, draw(record)))
        except Unsupported as exc:
            out.append(FigureOut(name, title, None, skipped=str(exc)))
    return out
