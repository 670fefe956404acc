"""Build a study's report from its MLflow record: the PDF, the figure files, and the report run."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from urllib.parse import unquote, urlparse

from benchmark import names

from . import pages as P
from .claims import claims_pages
from .figures import FigureOut, draw_figures, ic_grids
from .pdf import add_footer, report_date, save_figure, write_pdf
from .record import Record, load_record

DEFAULT_REPORTS_DIR = Path("results") / "reports"


def default_tracking_uri() -> str:
    """The store the runner writes by default (benchmark.tracking owns the rule when it exists)."""
    try:
        from benchmark.tracking import resolve_tracking_uri
    except ImportError:
        return os.environ.get("MLFLOW_TRACKING_URI") or f"sqlite:///{Path.cwd() / 'results' / 'mlflow.db'}"
    return resolve_tracking_uri(None)


def build_report(study_name: str, tracking_uri: str | None = None, out: Path | None = None) -> Path:
    """Write the study's PDF (default results/reports/<study>.pdf) and its figures, log them, return the path.

    Raises tasks.errors.InputError for an unknown study or one without finished cell runs.
    """
    uri = tracking_uri or default_tracking_uri()
    record = load_record(study_name, uri)
    out = Path(out) if out is not None else DEFAULT_REPORTS_DIR / f"{study_name}.pdf"
    figures_dir = out.with_name(out.stem + "_figures")
    date = report_date(record.newest_time_ms)

    figures = draw_figures(record)
    grids = ic_grids(record)
    tables = P.section_tables(record)
    files = []
    if figures_dir.exists():
        shutil.rmtree(figures_dir)  # a figure skipped this time must not survive from an older report
    for f in figures:  # the numbered figures, as files (the grids are pages of the PDF only)
        if f.figure is not None:
            files += save_figure(f.figure, f.name, figures_dir, date)

    claims, claims_contents = claims_pages(record)  # first: what the study declared before the run
    study_file = P.study_file_pages(record)
    protocol = P.protocol_pages(record)
    body = [*protocol, *study_file, *tables]
    body += [f.figure for f in figures if f.figure is not None]
    skipped = P.skipped_page(figures)
    closing = P.closing_pages(record)
    body += ([skipped] if skipped else []) + [g.figure for g in grids] + closing
    contents = claims_contents + _contents(figures, grids, len(protocol), len(study_file), len(tables),
                                           skipped is not None, len(closing), first=2 + len(claims))
    pages = [P.title_page(record, date, contents), *claims, *body]
    for number, page in enumerate(pages, start=1):
        add_footer(page, f"ccil-bench report: {record.study} - page {number} of {len(pages)}")
    write_pdf(pages, out, f"ccil-bench report: {record.study}", date)
    log_report(record, out, files)
    return out


def _span(first: int, count: int) -> str:
    return f"Page {first}" if count == 1 else f"Pages {first}-{first + count - 1}"


def _contents(figures: list[FigureOut], grids: list[FigureOut], protocol: int, study_file: int, tables: int,
              skipped: bool, closing: int, first: int = 2) -> list[str]:
    lines = [f"{_span(first, protocol)}: protocol."]
    page = first + protocol
    if study_file:
        lines.append(f"{_span(page, study_file)}: the study file as run.")
    page += study_file
    lines.append(f"{_span(page, tables)}: results tables per task (per agent; per method where several training "
                 "seeds).")
    page += tables
    for f in figures:
        if f.figure is not None:
            lines.append(f"Page {page}: figure {f.title}.")
            page += 1
    if skipped:
        numbers = [f.title.split(".")[0] for f in figures if f.figure is None]
        listed = numbers[0] if len(numbers) == 1 else ", ".join(numbers[:-1]) + " and " + numbers[-1]
        lines.append(f"Page {page}: why figure{'s' if len(numbers) > 1 else ''} {listed} "
                     f"{'are' if len(numbers) > 1 else 'is'} not drawn (the study's data cannot support them).")
        page += 1
    if grids:
        lines.append(f"{_span(page, len(grids))}: success per initial condition, per task.")
    lines.append(f"{_span(page + len(grids), closing)}: what these statistics can and cannot claim.")
    return lines


def log_report(record: Record, pdf: Path, figure_files: list[Path]) -> str:
    """Log the PDF and figures to the experiment's one report run. The previous report runs are deleted
    only once the new one is complete; a new one that fails (a full disk) is discarded, never left RUNNING."""
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=record.tracking_uri)
    old = client.search_runs([record.experiment_id],
                             filter_string=f"tags.`{names.RUN_KIND}` = '{names.RUN_KIND_REPORT}'")
    run = client.create_run(record.experiment_id, run_name=f"report-{record.study}",
                            tags={names.RUN_KIND: names.RUN_KIND_REPORT, names.T_STUDY: record.study})
    try:
        with tempfile.TemporaryDirectory() as tmp:
            named = Path(tmp) / names.A_REPORT_PDF
            shutil.copyfile(pdf, named)
            client.log_artifact(run.info.run_id, str(named))
        for path in figure_files:
            client.log_artifact(run.info.run_id, str(path), artifact_path=names.A_FIGURES_DIR)
        client.set_terminated(run.info.run_id)
    except BaseException:
        _discard(client, run)
        raise
    for previous in old:  # soft delete: the experiment keeps exactly one active report run
        client.delete_run(previous.info.run_id)
    return run.info.run_id


def _discard(client, run) -> None:
    """Remove a report run that could not be completed: its local artifact files first (on a full disk
    that frees the room the closing writes need), then the run itself. If even that fails, the next
    report deletes it with the other old report runs."""
    parsed = urlparse(run.info.artifact_uri or "")
    if parsed.scheme == "file":
        shutil.rmtree(unquote(parsed.path), ignore_errors=True)
    try:
        client.set_terminated(run.info.run_id, "FAILED")
        client.delete_run(run.info.run_id)
    except Exception:  # noqa: S110 (the error that matters is the one being raised)
        pass
