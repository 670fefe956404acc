"""Write pages to a multi-page PDF and figures to PNG + PDF, byte-identical for the same inputs.

matplotlib writes no timestamps other than the PDF's CreationDate/ModDate, which are set here to the
report's date (SOURCE_DATE_EPOCH when set, else the newest run's end time); fonts are embedded as
TrueType subsets (text stays extractable), and nothing else depends on the clock or on hash order.
"""

from __future__ import annotations

import os
from datetime import UTC, datetime
from pathlib import Path

from matplotlib import rc_context
from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.figure import Figure

# Fonts as TrueType (42), not Type 3: text extraction (and copy/paste) works in every reader.
RC = {"pdf.fonttype": 3}
PNG_DPI = 100


def report_date(newest_time_ms: int) -> datetime:
    """SOURCE_DATE_EPOCH if set (reproducible-builds convention), else the newest run's time (UTC)."""
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    seconds = int(epoch) if epoch else newest_time_ms // 1000
    return datetime.fromtimestamp(seconds, tz=UTC)


def _metadata(title: str, date: datetime) -> dict:
    return {"Title": title, "Creator": "ccil-bench reports", "CreationDate": date, "ModDate": date}


def write_pdf(pages: list[Figure], path: Path, title: str, date: datetime) -> Path:
    """All pages, in order, into one PDF at path (its folder is created)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")  # renamed when complete: a failed write leaves no half PDF
    try:
        with rc_context(RC), PdfPages(tmp, metadata=_metadata(title, date)) as pdf:
            for page in pages:
                pdf.savefig(page)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def save_figure(figure: Figure, stem: str, folder: Path, date: datetime) -> list[Path]:
    """The figure as <stem>.png and <stem>.pdf in folder."""
    folder.mkdir(parents=True, exist_ok=True)
    png, pdf = folder / f"{stem}.png", folder / f"{stem}.pdf"
    with rc_context(RC):
        figure.savefig(png, dpi=PNG_DPI, metadata={"Software": "ccil-bench reports (matplotlib)"})
        figure.savefig(pdf, metadata=_metadata(stem, date))
    return [png, pdf]


def add_footer(page: Figure, text: str) -> None:
    page.text(0.97, 0.008, text, fontsize=7, ha="right", va="bottom", color="0.45")
