"""A run folder's report: ``report.html`` (:mod:`simbench.report_html`) and ``report.md`` (:mod:`simbench.report_markdown`).

Everything comes from what is on disk (``config.json``, ``results.jsonl`` and the replay and picture files
the records name, read by :mod:`simbench.run_folder`), so the report can be regenerated at any time.
The run-folder and renderer names are re-exported here, so ``from simbench.report import ...`` keeps working.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from simbench.report_html import SUMMARY_HEADER_COLOUR, render_html, score_colour
from simbench.report_markdown import render_markdown
from simbench.run_folder import (
    BINS,
    KINDS,
    NOT_RECORDED,
    TOTALS,
    WORST_COUNT,
    Attachment,
    Group,
    RunFolder,
    WorstRow,
    columns,
    failure_counts,
    groups,
    histogram,
    label,
    load_run,
    ordered,
    results_date,
    sub_metrics,
    worst,
)


def write_report(run_dir: Path) -> tuple[Path, Path]:
    """Write ``report.html`` and ``report.md`` into ``run_dir`` (each atomically) and return their paths."""
    run = load_run(Path(run_dir))
    html_path, md_path = run.path / "report.html", run.path / "report.md"
    _write_atomic(html_path, render_html(run))
    _write_atomic(md_path, render_markdown(run))
    return html_path, md_path


def _write_atomic(path: Path, text: str) -> None:
    """Write to a temporary file beside ``path``, then rename it over ``path``: a reader sees the old file or the new, never half."""
    # Hand-written rather than the atomicwrites package: that package is archived, and this is a few stdlib lines.
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


__all__ = ["BINS", "KINDS", "NOT_RECORDED", "SUMMARY_HEADER_COLOUR", "TOTALS", "WORST_COUNT", "Attachment", "Group", "RunFolder",
           "WorstRow", "columns", "failure_counts", "groups", "histogram", "label", "load_run", "ordered", "render_html",
           "render_markdown", "results_date", "score_colour", "sub_metrics", "worst", "write_report"]
