"""Terminal tables of scores (rich)."""

from __future__ import annotations

import sys
from collections.abc import Callable

from rich.cells import cell_len
from rich.console import Console
from rich.measure import Measurement
from rich.table import Table
from rich.text import Text

from simbench.records import METRIC_ORDER
from simbench.report.folder import counts_note, label
from simbench.report.interval import PairedDifference, describe

_UNBOUNDED = 100_000  # [characters] a console width no table reaches
_FAMILY_MIN_WIDTH = 6  # [characters] the narrowest the family column is folded to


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
    """Per-family and overall means of every sub-metric over the successful scenarios, and the counts: ``scenarios``,
    ``failed`` (scored, a multiplier below 1) and ``errors`` (raised, not averaged in)."""
    present = [m for m in METRIC_ORDER if any(m in g["means"] for g in list(summary["families"].values()) + [summary["overall"]])]
    rows = list(summary["families"].items()) + [("overall", summary["overall"])]

    def build(family_width: int, compact: bool) -> Table:
        table = Table(title=title)
        _family_column(table, family_width)
        for heading in ["scenarios", "failed", "errors"] + [m.upper() if len(m) <= 5 else m for m in present]:
            _value_column(table, heading, compact)
        for i, (name, g) in enumerate(rows):
            cells = [f"{g['means'][m]:.3f}" if m in g["means"] else "-" for m in present]
            table.add_row(Text(name, style="bold" if i == len(rows) - 1 else ""), str(g["scenarios"]), str(g["failed"]),
                          str(g["errors"]), *cells, end_section=i == len(rows) - 2)
        return table

    console = console or Console(width=None if sys.stdout.isatty() else 200)
    _print_fitted(console, build, [name for name, _ in rows])
    console.print(Text(counts_note(), style="dim"))


def eval_table(summary: dict, title: str, console: Console | None = None) -> None:
    """Per-family and overall: the counts (``scenes``, ``failed``, ``errors``), the final score and every filtered
    sub-score (raw in brackets where it differs)."""
    groups = list(summary["families"].items()) + [("overall", summary["overall"])]
    names = sorted({k for _, g in groups for k in g["filtered"]})

    def build(family_width: int, compact: bool) -> Table:
        table = Table(title=title)
        _family_column(table, family_width)
        for column in ["scenes", "failed", "errors", "score"] + [n.upper() for n in names]:
            _value_column(table, column, compact)
        for name, g in groups:
            cells = []
            for n in names:
                f, r = g["filtered"].get(n), g["raw"].get(n)
                raw = (f"\n({r:.3f})" if compact else f" ({r:.3f})") if r is not None and abs(r - f) > 5e-4 else ""
                cells.append("-" if f is None else f"{f:.3f}" + raw)
            score = "-" if g["score"] is None else f"{g['score']:.4f}"
            table.add_row(Text(name), str(g["scenes"]), str(g["failed"]), str(g["errors"]), score, *cells)
        return table

    console = console or Console(width=None if sys.stdout.isatty() else 220)
    _print_fitted(console, build, [name for name, _ in groups])
    console.print(Text(counts_note(), style="dim"))


def compare_table(comparison: dict, console: Console | None = None) -> None:
    """Print :func:`simbench.report.compare.compare_runs`: which scenarios were compared (one line), then per family
    and overall the counts A → B and each metric as "B (+Δ)", Δ = B − A (every metric is higher-is-better: green
    where B is better, red where worse), then the new failures and the fixed. Family names are never cut short."""
    a, b = comparison["a"], comparison["b"]
    metrics = comparison["metrics"]
    only = {m: side.upper() for side in ("a", "b") for m in comparison["only_in"][side]["metrics"]}
    rows = list(comparison["families"].items()) + [("overall", comparison["overall"])]

    def build(family_width: int, compact: bool) -> Table:
        table = Table(title=Text(f"B − A  (A = {a['path']}, B = {b['path']})"))
        _family_column(table, family_width)
        for heading in ["scenarios", "failed A → B", "errors A → B"] + [label(m) + (f" ({only[m]} only)" if m in only else "")
                                                                        for m in metrics]:
            _value_column(table, heading, compact)
        for i, (name, row) in enumerate(rows):
            cells = [_delta_cell(row["metrics"].get(m), compact) for m in metrics]
            table.add_row(
                Text(name, style="bold" if i == len(rows) - 1 else ""),
                str(row["scenarios"]),
                f"{_count(row['failed_a'])} → {_count(row['failed_b'])}",
                f"{_count(row['errors_a'])} → {_count(row['errors_b'])}",
                *cells,
                end_section=i == len(rows) - 2,
            )
        return table

    console = console or Console(width=None if sys.stdout.isatty() else 200)
    partial = comparison["scenarios"]["only_a"] or comparison["scenarios"]["only_b"]
    console.print(Text(comparison["scope"], style="yellow" if partial else ""))
    _print_fitted(console, build, [name for name, _ in rows])
    _print_intervals(console, comparison, label(metrics[0]) if metrics else "score")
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
        for what, names in (("families", comparison["only_in"][side]["families"]),
                            ("metrics", [label(m) for m in comparison["only_in"][side]["metrics"]])):
            if names:
                console.print(
                    Text(f"{what} only in {side.upper()} (not in {other}): {', '.join(map(str, names))}", style="yellow")
                )


def _print_intervals(console: Console, comparison: dict, metric: str) -> None:
    """The overall score delta's paired bootstrap interval, then the families whose interval excludes 0."""
    overall = comparison["overall"].get("interval")
    if overall is None:
        return
    difference = PairedDifference(**overall)
    console.print(Text(describe(difference, metric), style=("green" if difference.delta > 0 else "red")
                       if difference.excludes_zero else ""))
    family = [(name, PairedDifference(**row["interval"])) for name, row in comparison["families"].items() if row.get("interval")]
    clear = [(name, d) for name, d in family if d.excludes_zero]
    if clear:
        console.print(Text(f"families whose {metric} interval excludes 0: " + ", ".join(
            f"{name} {d.delta:+.3f} [{d.low:+.3f}, {d.high:+.3f}]" for name, d in clear)))


def _family_column(table: Table, width: int) -> None:
    """The first column, ``width`` characters wide: a longer name folds onto more lines."""
    table.add_column("family", width=width, overflow="fold")


def _value_column(table: Table, heading: str, compact: bool) -> None:
    """A right-aligned column that folds rather than cuts; ``compact``: its heading on two lines (at its first space), so
    that no heading is wider than the compact cells below it need and the measured narrowest table is the one drawn."""
    table.add_column(heading.replace(" ", "\n", 1) if compact else heading, justify="right", overflow="fold")


def _print_fitted(console: Console, build: Callable[[int, bool], Table], families: list[str]) -> None:
    """Print ``build(family_width, compact)`` with no family name cut short, the first of these that fits the console:
    every cell on one line; names on one line and compact cells (a delta or raw value under its value); names
    folded to the width the other columns leave, compact cells. Where none fits, the compact table with names
    folded to :data:`_FAMILY_MIN_WIDTH` is printed at its own narrowest width, wider than the console (the
    terminal wraps its lines): a table squeezed further would drop characters."""
    longest = max(map(cell_len, families), default=1)
    table = build(longest, False)
    if _width(console, table).maximum <= console.width:
        console.print(table)
        return
    table = build(longest, True)
    over = _width(console, table).minimum - console.width
    if over <= 0:
        console.print(table)
    elif longest - over >= _FAMILY_MIN_WIDTH:
        console.print(build(longest - over, True))
    else:
        table = build(min(longest, _FAMILY_MIN_WIDTH), True)
        table.width = _width(console, table).minimum  # a table's own width overrides the console's
        console.print(table, crop=False)


def _width(console: Console, table: Table) -> Measurement:
    """[characters] The narrowest ``table`` can be drawn (every cell wrapped at its spaces and newlines) and its natural width."""
    # Measured on a very wide console: measured on ``console``, both would be capped at its width.
    return Measurement.get(console, console.options.update_width(_UNBOUNDED), table)


def _count(n: int | None) -> str:
    return "-" if n is None else str(n)


def _delta_cell(cell: dict | None, compact: bool = False) -> Text:
    """ "B (+Δ)" (``compact``: "B" over "+Δ"), coloured by the sign of Δ rounded to the 3 decimals shown; a value
    in one run only is dim (its column heading says which run has it)."""
    if cell is None:
        return Text("-")
    if cell["delta"] is None:
        return Text(f"{cell['b']:.3f}" if cell["b"] is not None else f"{cell['a']:.3f}", style="dim")
    delta = round(cell["delta"], 3) + 0.0  # + 0.0: no "-0.000"
    style = "green" if delta > 0 else "red" if delta < 0 else ""
    return Text(f"{cell['b']:.3f}\n{delta:+.3f}" if compact else f"{cell['b']:.3f} ({delta:+.3f})", style=style)
