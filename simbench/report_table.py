"""Terminal tables of scores (rich)."""

from __future__ import annotations

from rich.console import Console
from rich.table import Table


def scores_table(title: str, names: list[str], scores, console: Console | None = None) -> None:
    """Print one row per plan: the total, then each sub-score (raw value in brackets where the human filter changed it)."""
    table = Table(title=f"{title} ({scores.preset})")
    metric_names = list(scores.filtered)
    table.add_column("plan")
    table.add_column("score", justify="right")
    for name in metric_names:
        table.add_column(name.upper(), justify="right")
    table.add_column("progress [m]", justify="right")
    for i, plan in enumerate(names):
        cells = []
        for name in metric_names:
            value, raw = scores.filtered[name][i], scores.raw[name][i]
            cells.append(f"{value:.3g}" + (f" ({raw:.3g})" if raw != value else ""))
        table.add_row(plan, f"{scores.score[i]:.4f}", *cells, f"{scores.progress[i]:.1f}")
    (console or Console()).print(table)
