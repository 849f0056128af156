"""``report.md``: a run folder's report as markdown, the same sections as ``report.html`` with text bars and a text histogram."""

from __future__ import annotations

from simbench.report.folder import (
    BINS,
    NOT_RECORDED,
    Attachment,
    ResultsFolder,
    columns,
    config_rows,
    count_cells,
    count_headings,
    counts_note,
    error_records,
    failed_rows,
    failures_text,
    groups,
    headline,
    histogram,
    label,
    results_date,
    sub_metrics,
    title,
    two_stage_line,
    worst,
)


def _md(value) -> str:
    """Text for a markdown table cell: pipes escaped, on one line."""
    return " ".join(str(value).split()).replace("|", "\\|")


# A pipe table is three lines here; tabulate's "github" format would add a dependency and pad every cell.
def _md_table(head: list[str], rows: list[list[str]], right: set[int]) -> str:
    rule = ["--:" if i in right else "---" for i in range(len(head))]
    lines = [head, rule] + rows
    return "\n".join("| " + " | ".join(cells) + " |" for cells in lines)


def _text_bar(value: float, width: int = 20) -> str:
    filled = round(min(max(value, 0.0), 1.0) * width)
    return "█" * filled + "░" * (width - filled)


def _md_picture(a: Attachment, scenario_id: str) -> str:
    """The picture itself, linked to the full-size file."""
    return f"[![{_md(scenario_id)}]({a.href})]({a.href})" if a.href else _md(a.note)


def _md_attachment(a: Attachment, text: str) -> str:
    return f"[{text}]({a.href})" if a.href else _md(a.note)


def render_markdown(run: ResultsFolder) -> str:
    """The report as markdown: the same sections as the HTML page, with text bars and a text histogram."""
    page_title = title(run)
    kind = "closed loop" if run.kind == "run" else "open-loop eval"
    unit = "scenario" if run.kind == "run" else "scene"
    out = [
        f"# simbench report: {page_title}",
        "",
        f"{kind} · results of {results_date(run)} · {len(run.scenes)} {unit}s · {run.path.name}",
        "",
        " · ".join(f"**{name}: {text}**" if i == 0 else f"{name}: {text}" for i, (name, text, _) in enumerate(headline(run))),
        "",
    ]

    cols = columns(run)
    rows = [
        [f"**{g.name}**" if g.overall else _md(g.name), *count_cells(g)]
        + [f"{g.means[m]:.3f}" if m in g.means else "-" for m in cols]
        for g in groups(run)
    ]
    out += [
        "## Summary per family",
        "",
        _md_table(["family", *count_headings(run)] + [label(m) for m in cols], rows, set(range(1, len(cols) + 4))),
        "",
        f"Means over successful {unit}s. {counts_note()}",
    ]
    two_stage = two_stage_line(run)
    if two_stage:
        out += ["", two_stage]

    overall = groups(run)[-1]
    names = [m for m in sub_metrics(run) if m in overall.means]
    out += ["", "## Sub-metrics (overall mean)", "", "```text"]
    out += [f"{label(m):<11} {_text_bar(overall.means[m])} {overall.means[m]:.3f}" for m in names] or ["no sub-metrics recorded"]
    out += ["```", "", f"## Distribution of scores ({label(run.score_key)} per {unit})", "", "```text"]
    counts = histogram(run)
    top = max(max(counts), 1)
    for i, c in enumerate(counts):
        hi = "]" if i == BINS - 1 else ")"
        out.append(f"[{i / BINS:.1f}, {(i + 1) / BINS:.1f}{hi}  {'█' * round(30 * c / top):<30} {c}")
    out += ["```", "", f"## Worst {unit}s", ""]
    rows = [
        [
            str(i),
            _md(w.id),
            _md(w.family),
            "error" if w.score is None else f"{w.score:.3f}",
            _md(w.failed),
            "-" if w.at_s is None else f"{w.at_s:.1f}",
            _md(w.termination or "-"),
            _md_attachment(w.replay, "replay"),
            _md_attachment(w.picture, "picture"),
        ]
        for i, w in enumerate(worst(run), 1)
    ]
    out += [
        _md_table(
            ["#", "id", "family", label(run.score_key), "what failed", "at [s]", "termination", "replay", "picture"],
            rows,
            {0, 3, 5},
        ),
        "",
    ]
    out += ["## Failures", "", failures_text(run), ""]
    failed = [
        [
            _md(w.id),
            _md(w.family),
            f"{w.score:.3f}",
            _md(w.failed),
            "-" if w.at_s is None else f"{w.at_s:.1f}",
            _md_attachment(w.replay, "replay"),
            _md_picture(w.picture, w.id),
        ]
        for w in failed_rows(run)
    ]
    if failed:
        out += [
            _md_table(["id", "family", label(run.score_key), "what failed", "at [s]", "replay", "picture"], failed, {2, 4}),
            "",
        ]
    out += ["## Errors", ""]
    errors = error_records(run)
    for r in errors:
        text = str(r.get("error", ""))
        out.append(f"- {_md(r[run.key])} ({_md(r['family'])}): {_md(text.splitlines()[0] if text.strip() else '(no message)')}")
    if not errors:
        out.append("none")
    out += ["", "## Configuration", ""]
    if run.config is None:
        out.append(f"{NOT_RECORDED} (no config.json in the run folder)")
    else:
        out += [_md_table(["setting", "value"], [[_md(k), _md(v)] for k, v in config_rows(run)], set()), ""]
        packages = run.config.get("packages")
        if isinstance(packages, dict) and packages:
            out += [
                "Packages:",
                "",
                _md_table(["package", "version"], [[_md(k), _md(v)] for k, v in sorted(packages.items())], set()),
            ]
        else:
            out.append(f"packages: {NOT_RECORDED}")
        options = run.config.get("config")
        if isinstance(options, dict) and options:
            out += [
                "",
                "Options:",
                "",
                _md_table(["option", "value"], [[_md(k), _md(v)] for k, v in sorted(options.items())], set()),
            ]
    return "\n".join(out) + "\n"


__all__ = ["render_markdown"]
