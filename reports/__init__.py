"""Figures and PDF reports, drawn from the MLflow record alone.

`build_report(study_name, tracking_uri=None, out=None) -> Path` is the one entry point (the
`report` command and `run --report` call it).
"""

from __future__ import annotations

from pathlib import Path


def build_report(study_name: str, tracking_uri: str | None = None, out: Path | None = None) -> Path:
    """Write the study's PDF report and figures, log them to its report run, and return the PDF's path."""
    from .build import build_report as build  # matplotlib and MLflow load only when a report is built

    return build(study_name, tracking_uri, out)
