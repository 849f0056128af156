"""A run folder's report: ``report.html`` (:mod:`simbench.report_html`) and ``report.md`` (:mod:`simbench.report_markdown`).

Everything comes from what is on disk (``config.json``, ``results.jsonl`` and the replay and picture files
the records name, read by :mod:`simbench.run_folder`), so the report can be regenerated at any time.
"""

from __future__ import annotations

from pathlib import Path

from simbench.atomic_files import write_text_atomic
from simbench.report_html import render_html
from simbench.report_markdown import render_markdown
from simbench.run_folder import load_run


def write_report(run_dir: Path) -> tuple[Path, Path]:
    """Write ``report.html`` and ``report.md`` into ``run_dir`` (each atomically) and return their paths."""
    run = load_run(Path(run_dir))
    html_path, md_path = run.path / "report.html", run.path / "report.md"
    write_text_atomic(html_path, render_html(run))
    write_text_atomic(md_path, render_markdown(run))
    return html_path, md_path


__all__ = ["write_report"]
