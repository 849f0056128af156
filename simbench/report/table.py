"""Terminal tables of scores (rich)."""

from __future__ import annotations

import sys

from rich.console import Console
from rich.table import Table
from rich.text import Text

from simbench.records import METRIC_ORDER
from simbench.report.folder import label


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


def summary_table(summary: dict, title: str, console: Console | None = None) -> None:
    """Per-family and overall means of every sub-metric (failed scenarios counted, not averaged)."""
    present = [m for m in METRIC_ORDER if any(m in g["means"] for g in list(summary["families"].values()) + [summary["overall"]])]
    table = Table(title=title)
    table.add_column("family")
    table.add_column("ok/all", justify="right")
    for m in present:
        table.add_column(m.upper() if len(m) <= 5 else m, justify="right")
    rows = list(summary["families"].items()) + [("overall", summary["overall"])]
    for name, g in rows:
        cells = [f"{g['means'][m]:.3f}" if m in g["means"] else "-" for m in present]
        table.add_row(name if name != "overall" else "[bold]overall[/bold]", f"{g['ok']}/{g['scenarios']}", *cells,
                      end_section=name == rows[-2][0] if len(rows) > 1 else False)
    (console or Console(width=None if sys.stdout.isatty() else 200)).print(table)


def eval_table(summary: dict, title: str, console: Console | None = None) -> None:
    """Per-family and overall: the final score and every filtered sub-score (raw in brackets where it differs)."""
    groups = list(summary["families"].items()) + [("overall", summary["overall"])]
    names = sorted({k for _, g in groups for k in g["filtered"]})
    table = Table(title=title)
    for column in ["family", "ok/all", "score"] + [n.upper() for n in names]:
        table.add_column(column, justify="left" if column == "family" else "right")
    for name, g in groups:
        cells = []
        for n in names:
            f, r = g["filtered"].get(n), g["raw"].get(n)
            cells.append("-" if f is None else f"{f:.3f}" + (f" ({r:.3f})" if r is not None and abs(r - f) > 5e-4 else ""))
        score = "-" if g["score"] is None else f"{g['score']:.4f}"
        table.add_row(name, f"{g['ok']}/{g['scenes']}", score, *cells)
    (console or Console(width=None if sys.stdout.isatty() else 220)).print(table)


def compare_table(comparison: dict, console: Console | None = None) -> None:
    """Print :func:`simbench.report.compare.compare_runs`: per family and overall, each metric as "B (+Δ)", Δ = B − A
    (every metric is higher-is-better: green where B is better, red where worse), then the new failures and the fixed."""
    a, b = comparison["a"], comparison["b"]
    metrics = comparison["metrics"]
    table = Table(title=Text(f"B − A  (A = {a['path']}, B = {b['path']})"))
    table.add_column("family")
    table.add_column("ok A → B", justify="right")
    for m in metrics:
        table.add_column(label(m), justify="right")
    rows = list(comparison["families"].items()) + [("overall", comparison["overall"])]
    for i, (name, row) in enumerate(rows):
        only = " (only A)" if row["ok_b"] is None else " (only B)" if row["ok_a"] is None else ""
        counts = f"{_count(row['ok_a'], row['total_a'])} → {_count(row['ok_b'], row['total_b'])}"
        cells = [_delta_cell(row["metrics"].get(m)) for m in metrics]
        table.add_row(
            Text(name + only, style="bold" if i == len(rows) - 1 else ""), counts, *cells, end_section=i == len(rows) - 2
        )
    console = console or Console(width=None if sys.stdout.isatty() else 200)
    console.print(table)
    for key, heading, style in (
        ("new_failures", "new failures (failed in B, not in A)", "red"),
        ("fixed", "fixed (failed in A, not in B)", "green"),
    ):
        ids = comparison[key]
        line = Text(f"{heading}: {len(ids)}", style=style if ids else "")
        if ids:
            line.append(": " + ", ".join(map(str, ids)))
        console.print(line)
    for side, other in (("a", "B"), ("b", "A")):
        only = comparison["only_in"][side]
        missing = comparison["scenarios"][f"only_{side}"]
        for what, names in (("families", only["families"]), ("metrics", [label(m) for m in only["metrics"]]), ("ids", missing)):
            if names:
                console.print(
                    Text(f"{what} only in {side.upper()} (not in {other}): {', '.join(map(str, names))}", style="yellow")
                )


def _count(ok: int | None, total: int | None) -> str:
    return "-" if ok is None else f"{ok}/{total}"


def _delta_cell(cell: dict | None) -> Text:
    """ "B (+Δ)", coloured by the sign of Δ rounded to the 3 decimals shown; a value in one run only is marked."""
    if cell is None:
        return Text("-")
    if cell["delta"] is None:
        return Text(f"{cell['b']:.3f} (only B)" if cell["b"] is not None else f"- (only A: {cell['a']:.3f})", style="dim")
    delta = round(cell["delta"], 3) + 0.0  # + 0.0: no "-0.000"
    style = "green" if delta > 0 else "red" if delta < 0 else ""
    return Text(f"{cell['b']:.3f} ({delta:+.3f})", style=style)
