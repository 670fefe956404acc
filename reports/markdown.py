"""A data ablation of an exported record as a Markdown table, for the results document
(docs/results.md) and closing notes.

    python -m reports.markdown results/published/paper data_ablation_GraspCube
    python -m reports.markdown results/published/paper_converged data_ablation_GraspCube --beside results/published/paper

Also `python -m reports.markdown EXPORT claims` (or `exploratory`): the export's claims as the report's first
page tests them, its title first (`export_claims`, `claims_table`): the declared ones, each test judged primary
or declared late, or, where the study file declared none, the pooled tests of its data ablations chosen after
the fact (docs/results.md's exploratory section). An experiment whose grid sweeps hyperparameters prints one
row per config instead (`grid_table`), testing nothing across configs.

Several experiments (or `--pivot`, `--sums`): `sweep_table`, one row per task and size, one column per config,
the per-seed counts (docs/results.md's calibration tables: `python -m reports.markdown
results/published/calibration train_length_bc_GraspCube train_length_bc_GraspCoin --sums`).

Reads the export's plain files (`benchmark.record.transfer`: `study.toml` says which cells belong to the
experiment, `cells.csv` has their counts), keeps the training seeds whose cells are all finished, and
prints one row per data size: each method's mean success
over its training seeds with the per-seed counts, and every other method against BC by the method-level
test (`benchmark.stats.statistics.seed_t_test`, paired over seeds) and by the paper's per-agent z-test (how many
of the paired agents it calls better or worse at p < 0.05). The same function builds docs/results.md's
tables and the test that checks them.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import pandas as pd

from benchmark import names
from benchmark.stats import statistics as st
from benchmark.study.analysis import DEFAULT_REFERENCE
from tasks.errors import InputError

if TYPE_CHECKING:
    from benchmark.study.analysis import CellScore
    from benchmark.study.design import Study

    from .claims import Claims

CONFIG = "config"  # experiment_cells' column: the method and the values its grid sweeps
# The paper's own success rates, BC -> CCIL, by data size: the numbers its text gives (section V; its
# Fig. 4a plots the rest, without numbers). Shown beside this project's rows of the same experiment.
PAPER_FIGURES: dict[str, dict[int, str]] = {
    "data_ablation_GraspCube": {100: "23% -> 83%"},
    "data_ablation_GearInsertion": {20: "6% -> 17%", 100: "58% -> 72%"},
    "data_ablation_GraspCoin": {200: "17% -> 48%"},
}


def export_study(export: Path) -> Study:
    """The export's study file, expanded with the data and the method versions its cells recorded
    (`cell_config.json`): an export of a study on a file source reads without the file, and one made before a
    method's version bump keeps its cell ids."""
    import json

    from benchmark.study.design import record_versions, recorded_study
    from tasks.sources import DataRef

    refs, ran = {}, []
    for path in sorted(Path(export).glob("cells/*/cell_config.json")):
        config = json.loads(path.read_text())
        ran.append((config.get("method"), config.get("method_version")))
        if config.get("data"):
            refs[config["task"]] = DataRef(**config["data"])
    return recorded_study((Path(export) / names.A_STUDY_FILE).read_text(), str(Path(export) / names.A_STUDY_FILE),
                          refs, record_versions(ran))


def experiment_cells(export: Path, experiment: str, study: Study | None = None) -> pd.DataFrame:
    """The exported agent cells of one experiment of the study (one row per cell, cells.csv's columns), in the
    study file's order, with `config`: the method and the values its grid sweeps (`Study.swept`; the method
    alone where it runs one config), labelled as the report labels configs."""
    from .record import config_label

    study = study or export_study(export)
    mine = [c for c in study.cells if experiment in c.experiments and c.kind == names.CELL_KIND_AGENT]
    if not mine:
        agents = [e for e in study.experiment_names()
                  if any(e in c.experiments and c.kind == names.CELL_KIND_AGENT for c in study.cells)]
        kinds = sorted({c.kind for c in study.cells if experiment in c.experiments})
        what = f"its cells are of kind {', '.join(kinds)}, no success to count" if kinds else "no such experiment"
        raise ValueError(f"{export}: no agent cells in experiment {experiment!r} ({what}); allowed: "
                         f"{', '.join(agents)}")
    swept = study.swept(experiment)
    # configs in the order of their swept values (numbers as numbers), each method's cells together
    mine.sort(key=lambda c: [_order(c.config.get(k)) for k in swept[c.method]])
    labels = {c.cell_id: config_label(pd.Series({**c.config, names.P_METHOD: c.method}), swept[c.method])
              for c in mine}
    cells = pd.read_csv(Path(export) / "cells.csv")
    cells = cells[cells[names.T_CELL_ID].isin(labels)].copy()
    cells[CONFIG] = cells[names.T_CELL_ID].map(labels)
    order = {cell_id: i for i, cell_id in enumerate(labels)}
    return cells.sort_values(names.T_CELL_ID, key=lambda ids: ids.map(order))


def _order(value: object) -> tuple:
    """A sort key for a hyperparameter's value: numbers (and "inf") by size, before anything else by its text."""
    if isinstance(value, bool) or not isinstance(value, int | float | str):
        return (1, str(value))
    try:
        return (0, float(value))
    except ValueError:
        return (1, str(value))


def ablation_table(cells: pd.DataFrame, methods: tuple[str, ...], paper: dict[int, str] | None = None,
                   beside: tuple[str, pd.DataFrame] | None = None, reference: str = DEFAULT_REFERENCE) -> str:
    """Markdown rows per data size (see the module docstring); `paper`: size -> the paper's figure text;
    `beside`: (its name, its cells) another record of the experiment (an earlier design), each method's mean
    over its complete seeds at the same size; every other method against the study's `reference`."""
    header = ["demos", *(f"{m} (seeds)" for m in methods),
              *(f"{m} - {reference}: seed t-test; z-test per agent" for m in methods if m != reference)]
    if beside is not None:
        header.append(f"record `{beside[0]}`: {' / '.join(methods)} (seeds)")
    if paper is not None:
        header.append("paper (BC -> CCIL)")
    lines = ["| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
    for size in sorted(cells[names.P_NUM_DEMOS].unique()):
        at = cells[cells[names.P_NUM_DEMOS] == size]
        by = {m: at[at[names.P_METHOD] == m].sort_values(names.P_SEED) for m in methods}
        row = [str(size)]
        for m in methods:
            counts = by[m][names.M_N_SUCCESS].astype(int).tolist()
            row.append(f"{_percent(by[m])} ({', '.join(map(str, counts))})" if counts else "-")
        for m in methods:
            if m != reference:
                row.append(_versus_bc(by[m], by[reference]))
        if beside is not None:
            row.append(_means(beside[1][beside[1][names.P_NUM_DEMOS] == size], methods))
        if paper is not None:
            row.append(paper.get(int(size), ""))
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def _percent(rows: pd.DataFrame) -> str:
    """The mean success of `rows` (one method's cells at one size, one per seed) in percent of its trials."""
    return f"{100 * rows[names.M_N_SUCCESS].astype(int).mean() / int(rows[names.M_N_TRIALS].iloc[0]):.0f}%"


def _means(at: pd.DataFrame, methods: tuple[str, ...]) -> str:
    """Each method's mean success at one size, '58% / 34% / 58% (5)' with the seeds' number last, or each
    with its own where they differ ('62% (3) / -'; '-': no cells)."""
    rows = [at[at[names.P_METHOD] == m] for m in methods]
    means = [_percent(r) if len(r) else "-" for r in rows]
    seeds = [len(r) for r in rows]
    if len(set(seeds)) == 1:
        return f"{' / '.join(means)} ({seeds[0]})"
    return " / ".join(f"{m} ({n})" if n else m for m, n in zip(means, seeds, strict=True))


def _versus_bc(method: pd.DataFrame, bc: pd.DataFrame) -> str:
    paired = method.merge(bc, on=names.P_SEED, suffixes=("", "_bc"))
    if paired.empty:
        return "-"
    n = int(paired[names.M_N_TRIALS].iloc[0])
    a, b = paired[names.M_N_SUCCESS].astype(int).to_numpy(), paired[f"{names.M_N_SUCCESS}_bc"].astype(int).to_numpy()
    diff = 100 * (a.mean() - b.mean()) / n
    better, worse = st.better_worse(st.two_proportion_ztest(int(x), n, int(y), n) for x, y in zip(a, b, strict=True))
    if len(a) < 2:
        test = "1 seed"
    else:
        p = st.seed_t_test(a / n, b / n, n)
        test = f"p = {p:.2g} {st.stars(p)}"
    return f"{diff:+.0f} pts, {test}; {better} better, {worse} worse of {len(a)}"


def grid_table(cells: pd.DataFrame, methods: tuple[str, ...]) -> str:
    """Markdown rows per config (the swept values) and data size of an experiment that sweeps hyperparameters:
    the mean success over its training seeds and the per-seed counts. Nothing is tested across configs: a grid's
    configs are not replicates, and picking its best is no claim."""
    lines = ["| config | demos | seeds | success: mean (per-seed counts) |", "| --- | --- | --- | --- |"]
    for method in methods:
        of = cells[cells[names.P_METHOD] == method]
        for config in dict.fromkeys(of[CONFIG]):
            at = of[of[CONFIG] == config]
            for size in sorted(at[names.P_NUM_DEMOS].unique()):
                rows = at[at[names.P_NUM_DEMOS] == size].sort_values(names.P_SEED)
                counts = rows[names.M_N_SUCCESS].astype(int).tolist()
                rate = 100 * rows[names.M_N_SUCCESS].sum() / rows[names.M_N_TRIALS].sum()
                seeds = ", ".join(str(int(x)) for x in rows[names.P_SEED])
                lines.append(f"| {config} | {size} | {seeds} | {rate:.0f}% ({', '.join(map(str, counts))}) |")
    return "\n".join(lines)


def sweep_table(export: Path, experiments: Sequence[str], sums: bool = False) -> str:
    """Markdown: one row per task and size of the experiments' agent cells, one column per config (the method
    and what differs among its cells of that task, as the report labels configs; a setting not made last),
    each entry the per-seed counts of success. `sums`: under each task's rows its sums per config, the
    largest in bold (ties to the earlier column) and named in a last column "chosen". Counts only: nothing is
    tested (docs/results.md's calibration tables: sweeps that choose, on one or two seeds)."""
    from benchmark.study.design import swept

    from .record import config_label, is_unset, method_order

    study = export_study(export)
    mine = [c for c in study.cells if c.kind == names.CELL_KIND_AGENT and set(c.experiments) & set(experiments)]
    missing = [e for e in experiments if not any(e in c.experiments for c in mine)]
    if missing:
        raise ValueError(f"{export}: no agent cells in experiment {missing[0]!r}; experiments: "
                         f"{', '.join(study.experiment_names())}")
    counts = pd.read_csv(Path(export) / "cells.csv").set_index(names.T_CELL_ID)
    done = [c for c in mine if c.cell_id in counts.index]
    tasks = list(dict.fromkeys(c.task for c in mine))
    label: dict[str, str] = {}
    order: dict[str, tuple] = {}
    for task in tasks:
        of = [c for c in mine if c.task == task]
        axes = swept(of)
        for c in of:
            label[c.cell_id] = config_label(pd.Series({**c.config, names.P_METHOD: c.method}), axes[c.method])
            values = [c.config.get(k) for k in axes[c.method]]
            made = [not is_unset(c.method, k, v) for k, v in zip(axes[c.method], values, strict=True)]
            order.setdefault(label[c.cell_id], (method_order(c.method), sum(made), [_order(v) for v in values]))
    columns = sorted(dict.fromkeys(label[c.cell_id] for c in mine), key=lambda x: order[x])
    seeds = sorted({c.seed for c in done})
    trials = sorted({int(counts.loc[c.cell_id, names.M_N_TRIALS]) for c in done})
    corner = f"successes of {'/'.join(map(str, trials))}, training seeds {' / '.join(map(str, seeds))}"
    lines = ["| " + " | ".join([corner, *columns, *(["chosen"] if sums else [])]) + " |",
             "|" + " --- |" * (len(columns) + 1 + sums)]
    for task in tasks:
        total: dict[str, int] = {}
        for size in sorted({c.num_demos for c in mine if c.task == task}):
            row = [f"{task} {size} demos"]
            for column in columns:
                at = sorted((c for c in done if c.task == task and c.num_demos == size and label[c.cell_id] == column),
                            key=lambda c: c.seed)
                got = [int(counts.loc[c.cell_id, names.M_N_SUCCESS]) for c in at]
                row.append(" / ".join(map(str, got)))
                if got:
                    total[column] = total.get(column, 0) + sum(got)
            lines.append("| " + " | ".join(row + ([""] if sums else [])) + " |")
        if sums:
            best = max(total, key=lambda col: (total[col], -columns.index(col))) if total else ""
            row = [f"{task}, sum", *(("" if col not in total else f"**{total[col]}**" if col == best else
                                      str(total[col])) for col in columns), best]
            lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def experiment_table(export: Path, experiment: str, methods: tuple[str, ...] | None = None,
                     beside: Path | None = None) -> str:
    """The table of one experiment of an export, its methods in the registry's order: a data ablation's
    (`ablation_table`, the paper's figures beside it where it gives some, and `beside`'s means: another export
    of the experiment, e.g. the previous record), or, for an experiment whose grid sweeps hyperparameters, one
    row per config (`grid_table`)."""
    from baselines.registry import method_names
    from benchmark.stats.scores import get_score_kind
    from tasks.registry import get_task

    study = export_study(export)
    cells = complete_seeds(experiment_cells(export, experiment, study))
    uncounted = sorted(t for t in set(cells[names.P_TASK]) if not get_score_kind(get_task(t).score_kind).binary)
    if uncounted:  # the table counts successes; another kind's table is the report's (`benchmark report`)
        kinds = ", ".join(sorted({get_task(t).score_kind for t in uncounted}))
        raise InputError(f"{export}: experiment {experiment!r} is scored by {kinds} ({', '.join(uncounted)}); "
                         "allowed: experiments of tasks scored by success")
    methods = methods or tuple(m for m in method_names() if m in set(cells[names.P_METHOD]))
    if any(study.swept(experiment).values()):
        if beside is not None:
            raise InputError(f"{export}: experiment {experiment!r} sweeps hyperparameters; --beside is for data "
                             "ablations")
        return grid_table(cells, methods)
    other = None if beside is None else (Path(beside).name, complete_seeds(experiment_cells(beside, experiment)))
    return ablation_table(cells, methods, PAPER_FIGURES.get(experiment), other, study.reference)


def complete_seeds(cells: pd.DataFrame) -> pd.DataFrame:
    """Only the training seeds whose every cell of the experiment is finished (an interrupted run's last
    seed is left out until it is whole, so every column and comparison has the same seeds)."""
    by = [names.P_METHOD, *([CONFIG] if CONFIG in cells else []), names.P_NUM_DEMOS]
    groups = cells.groupby(by)[names.P_SEED].apply(set)
    whole = set.intersection(*groups) if len(groups) else set()
    return cells[cells[names.P_SEED].isin(whole)]


def export_scores(export: Path, study: Study | None = None,
                  platforms: dict[str, str] | None = None) -> list[CellScore]:
    """Every finished agent cell of an export as the claims need it (benchmark.study.analysis.CellScore): its
    experiments from the export's study file (`study`, if already loaded), its score from cells.csv, its
    platform from `platforms` (cell id -> the run's numerics platform tag) where given."""
    from benchmark.study import analysis as an
    from tasks.registry import get_task

    study = study or export_study(export)
    cells = pd.read_csv(Path(export) / "cells.csv").set_index(names.T_CELL_ID)
    return [an.cell_score(c, c.experiments, cells.loc[c.cell_id], get_task(c.task).score_kind,
                          (platforms or {}).get(c.cell_id, ""))
            for c in study.cells if c.kind == names.CELL_KIND_AGENT and c.cell_id in cells.index]


def export_claims(export: Path) -> Claims:
    """The export's claims as the report's first page has them (`reports.claims.judge`): the declared ones, each
    test judged primary or declared late by the analysis tags of the cells it reads; or, the study file declaring
    none, the pooled tests of its data ablations, post hoc."""
    from benchmark.record.transfer import read_export

    from .claims import judge

    study = export_study(export)
    _, cells, study_text = read_export(Path(export))
    tags = {c.cell_id: str(c.run["tags"].get(names.T_ANALYSIS, "")) for c in cells}
    platforms = {c.cell_id: str(c.run["tags"].get(names.T_PLATFORM, "")) for c in cells}
    claims = judge(study_text, export_scores(export, study, platforms), tags)
    if claims is None:
        raise InputError(f"{export}: no claims to test (no [analysis] declared, and no data ablation compares "
                         "a method with the reference over 2 complete replicates)")
    return claims


def claims_table(claims: Claims) -> str:
    """The claims' table (`reports.claims.table`, the page's columns and rows) in Markdown, for docs/results.md."""
    from .claims import table

    columns, rows, _ = table(claims)
    lines = ["| " + " | ".join(columns) + " |", "|" + " --- |" * len(columns)]
    return "\n".join(lines + ["| " + " | ".join(row) + " |" for row in rows])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("export", type=Path)
    parser.add_argument("experiment", help="an experiment of the export, or 'claims' (or 'exploratory'): its "
                        "claims as the report's first page tests them (post hoc where it declared none)")
    parser.add_argument("more", nargs="*", metavar="EXPERIMENT", help="with --pivot: more experiments, one table")
    parser.add_argument("--methods", nargs="+", default=None, help="default: every registered method, BC first")
    parser.add_argument("--beside", type=Path, default=None, metavar="EXPORT", help="a data ablation: another "
                        "export's means of the same experiment beside each row (e.g. the previous record)")
    parser.add_argument("--pivot", action="store_true", help="one row per task and size, one column per config, "
                        "the per-seed counts (sweep_table)")
    parser.add_argument("--sums", action="store_true", help="with --pivot: each task's sums per config, the "
                        "largest named")
    args = parser.parse_args(argv)
    try:
        if args.pivot or args.more:
            print(sweep_table(args.export, [args.experiment, *args.more], args.sums))
            return
        if args.experiment in ("claims", "exploratory"):
            claims = export_claims(args.export)
            print(f"{claims.title}\n\n{claims_table(claims)}")
            return
        print(experiment_table(args.export, args.experiment, tuple(args.methods) if args.methods else None,
                               args.beside))
    except (InputError, ValueError) as exc:  # one line naming the problem, not a traceback
        raise SystemExit(f"error: {exc}") from None


if __name__ == "__main__":
    main()
