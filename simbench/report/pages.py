"""A run folder's report: ``report.html`` (:mod:`simbench.report.html`) and ``report.md`` (:mod:`simbench.report.markdown`).

Everything comes from what is on disk (``config.json``, ``results.jsonl`` and the replay and picture files
the records name, read by :mod:`simbench.report.folder`), so the report can be regenerated at any time.
"""

from __future__ import annotations

from pathlib import Path

from simbench.report.folder import load_results_folder
from simbench.report.html import render_html
from simbench.report.markdown import render_markdown
from simbench.util.atomic_files import write_text_atomic


def write_report(run_dir: Path) -> tuple[Path, Path]:
    """Write ``report.html`` and ``report.md`` into ``run_dir`` (each atomically) and return their paths."""
    run = load_results_folder(Path(run_dir))
    html_path, md_path = run.path / "report.html", run.path / "report.md"
    write_text_atomic(html_path, render_html(run))
    write_text_atomic(md_path, render_markdown(run))
    return html_path, md_path


__all__ = ["write_report"]
