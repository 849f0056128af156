"""``report.html``: a run folder's report as one static page (inline CSS and SVG, no scripts, nothing fetched)."""

from __future__ import annotations

import html

from simbench.report.folder import (
    BINS,
    METRIC_NAMES,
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

SUMMARY_HEADER_COLOUR = "#1d3557"  # header background of the summary table (and nothing else on the page)
_SCALE = ((0.0, (244, 166, 166)), (0.5, (252, 211, 127)), (1.0, (150, 214, 155)))  # red, amber, green


def score_colour(value: float) -> str:
    """Background of a cell holding ``value`` in [0, 1]: red at 0, amber at 0.5, green at 1, linear between (``#rrggbb``)."""
    v = min(max(float(value), 0.0), 1.0)
    (a, ca), (b, cb) = (_SCALE[0], _SCALE[1]) if v <= 0.5 else (_SCALE[1], _SCALE[2])
    t = (v - a) / (b - a)
    return "#" + "".join(f"{round(x + (y - x) * t):02x}" for x, y in zip(ca, cb))


_CSS = """
:root { --ink: #1f2933; --muted: #616e7c; --line: #d9e2ec; --zebra: #f3f6f9; --head: #e6ebf1; --accent: HEAD; }
* { box-sizing: border-box; }
body { margin: 0; background: #fff; color: var(--ink);
       font: 14px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, "Helvetica Neue", Arial, "Liberation Sans", sans-serif; }
main { max-width: 1240px; margin: 0 auto; padding: 24px 28px 48px; }
h1 { font-size: 22px; margin: 0 0 2px; }
h2 { font-size: 16px; margin: 30px 0 10px; padding-bottom: 4px; border-bottom: 1px solid var(--line); }
.meta, .muted, .legend { color: var(--muted); }
td .muted { font-size: 12px; }
.meta { margin: 0 0 16px; }
.legend { font-size: 12px; margin: 6px 0 0; }
.cards { display: flex; flex-wrap: wrap; gap: 12px; }
.card { border: 1px solid var(--line); border-radius: 8px; padding: 8px 14px; min-width: 120px; }
.card .value { font-size: 22px; font-weight: 650; font-variant-numeric: tabular-nums; }
.card .label { color: var(--muted); font-size: 12px; }
table { border-collapse: collapse; font-size: 13px; }
th, td { padding: 5px 9px; border-bottom: 1px solid var(--line); text-align: left; vertical-align: middle; }
thead th { background: var(--head); font-weight: 600; white-space: nowrap; }
#summary thead th { background: var(--accent); color: #fff; }
tbody tr:nth-child(even) { background: var(--zebra); }
.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
tr.overall td { font-weight: 700; border-top: 2px solid var(--accent); }
td.error { background: #f4a6a6; font-weight: 600; }
.charts { display: flex; flex-wrap: wrap; gap: 48px; }
svg.chart text { font-size: 12px; fill: var(--ink); }
img.thumb { display: block; height: 64px; border: 1px solid var(--line); border-radius: 3px; }
code, pre { font-family: ui-monospace, SFMono-Regular, Menlo, Consolas, "Liberation Mono", monospace; font-size: 12px; }
pre { background: var(--zebra); padding: 8px; overflow-x: auto; margin: 4px 0; }
details summary { cursor: pointer; color: var(--muted); font-size: 12px; }
table.kv th { background: none; font-weight: 600; border-bottom: 1px solid var(--line); }
a { color: #1f5fa8; }
footer { margin-top: 36px; color: var(--muted); font-size: 12px; }
""".replace("HEAD", SUMMARY_HEADER_COLOUR)


def _e(value) -> str:
    return html.escape(str(value), quote=True)


def _score_td(value: float | None) -> str:
    if value is None:
        return '<td class="num muted">-</td>'
    return f'<td class="num" style="background:{score_colour(value)}">{value:.3f}</td>'


def _summary_html(run: ResultsFolder) -> str:
    cols = columns(run)
    head = "".join(f'<th class="num" title="{_e(METRIC_NAMES.get(m, label(m)))}">{_e(label(m))}</th>' for m in cols)
    rows = []
    for g in groups(run):
        attrs = ' class="overall"' if g.overall else f' data-family="{_e(g.name)}"'
        counts = "".join(f'<td class="num">{c}</td>' for c in count_cells(g))
        cells = "".join(_score_td(g.means.get(m)) for m in cols)
        rows.append(f"<tr{attrs}><td>{_e(g.name)}</td>{counts}{cells}</tr>")
    count_head = "".join(f'<th class="num">{_e(h)}</th>' for h in count_headings(run))
    return (f'<table id="summary"><thead><tr><th>family</th>{count_head}{head}</tr></thead>'
            f"<tbody>{''.join(rows)}</tbody></table>")


# The charts are hand-written inline SVG, not matplotlib: the page stays one self-contained static file,
# no multi-MB plotting dependency is needed, and the chart text stays selectable.
def _bars_svg(run: ResultsFolder) -> str:
    overall = groups(run)[-1]
    names = [m for m in sub_metrics(run) if m in overall.means]
    if not names:
        return '<p class="muted">no sub-metrics recorded</p>'
    row, left, width = 22, 92, 300
    height = row * len(names) + 6
    parts = [f'<svg class="chart" width="{left + width + 60}" height="{height}" '
             f'role="img" aria-label="overall mean of each sub-metric">']
    for i, m in enumerate(names):
        y, v = i * row + 3, overall.means[m]
        parts.append(
            f'<text x="{left - 8}" y="{y + 14}" text-anchor="end">{_e(label(m))}</text>'
            f'<rect x="{left}" y="{y + 3}" width="{width}" height="14" rx="2" fill="#e6ebf1"/>'
            f'<rect x="{left}" y="{y + 3}" width="{width * min(max(v, 0.0), 1.0):.1f}" height="14" rx="2" fill="#4a78a8"/>'
            f'<text x="{left + width + 8}" y="{y + 14}">{v:.3f}</text>'
        )
    return "".join(parts) + "</svg>"


def _histogram_svg(run: ResultsFolder) -> str:
    counts = histogram(run)
    left, top, width, height, bottom = 36, 16, 400, 170, 34
    top_count = max(max(counts), 1)
    bar = width / BINS
    parts = [
        f'<svg class="chart" width="{left + width + 16}" height="{top + height + bottom}" '
        f'role="img" aria-label="histogram of per-scenario {_e(label(run.score_key))}">',
        f'<line x1="{left}" y1="{top + height}" x2="{left + width}" y2="{top + height}" stroke="#9aa5b1"/>',
    ]
    for i, c in enumerate(counts):
        h = height * c / top_count
        x = left + i * bar
        if c:
            parts.append(
                f'<rect x="{x + 2:.1f}" y="{top + height - h:.1f}" width="{bar - 4:.1f}" height="{h:.1f}" '
                f'fill="{score_colour((i + 0.5) / BINS)}" stroke="#7b8794" stroke-width="0.6"/>'
                f'<text x="{x + bar / 2:.1f}" y="{top + height - h - 4:.1f}" text-anchor="middle">{c}</text>'
            )
    for i in range(BINS + 1):
        x = left + i * bar
        parts.append(f'<text x="{x:.1f}" y="{top + height + 16}" text-anchor="middle">{i / BINS:.1f}</text>')
    parts.append(
        f'<text x="{left + width / 2:.1f}" y="{top + height + 31}" text-anchor="middle">'
        f"{_e(label(run.score_key))} per {'scenario' if run.kind == 'run' else 'scene'} (count per bin)</text>"
    )
    return "".join(parts) + "</svg>"


def _attachment_html(a: Attachment, thumbnail: bool, text: str) -> str:
    if a.href is None:
        return f'<span class="muted">{_e(a.note)}</span>'
    if thumbnail:
        return f'<a href="{_e(a.href)}"><img class="thumb" loading="lazy" src="{_e(a.href)}" alt="{_e(text)}"></a>'
    return f'<a href="{_e(a.href)}">{_e(text)}</a>'


def _worst_html(run: ResultsFolder) -> str:
    head = ["#", "id", "family", label(run.score_key), "what failed", "at [s]", "termination", "replay", "picture"]
    rows = []
    for i, w in enumerate(worst(run), 1):
        score = '<td class="num error">error</td>' if w.score is None else _score_td(w.score)
        rows.append(
            f'<tr><td class="num">{i}</td><td><code>{_e(w.id)}</code></td><td>{_e(w.family)}</td>{score}'
            f'<td>{_e(w.failed)}</td><td class="num">{"-" if w.at_s is None else f"{w.at_s:.1f}"}</td>'
            f"<td>{_e(w.termination or '-')}</td><td>{_attachment_html(w.replay, False, 'replay')}</td>"
            f"<td>{_attachment_html(w.picture, True, 'picture of ' + w.id)}</td></tr>"
        )
    ths = "".join(
        f'<th class="num">{_e(h)}</th>' if h in ("#", "at [s]", label(run.score_key)) else f"<th>{_e(h)}</th>" for h in head
    )
    return f'<table id="worst"><thead><tr>{ths}</tr></thead><tbody>{"".join(rows)}</tbody></table>'


def _failed_html(run: ResultsFolder) -> str:
    """Every failed record with links to its replay and its picture (a thumbnail, loaded lazily: this list can be long)."""
    rows = [
        f"<tr><td><code>{_e(w.id)}</code></td><td>{_e(w.family)}</td>{_score_td(w.score)}<td>{_e(w.failed)}</td>"
        f'<td class="num">{"-" if w.at_s is None else f"{w.at_s:.1f}"}</td><td>{_attachment_html(w.replay, False, "replay")}</td>'
        f"<td>{_attachment_html(w.picture, True, 'picture of ' + w.id)}</td></tr>"
        for w in failed_rows(run)
    ]
    if not rows:
        return ""
    head = (
        "".join(f"<th>{h}</th>" for h in ("id", "family"))
        + f'<th class="num">{_e(label(run.score_key))}</th>'
        + "".join(f"<th>{h}</th>" for h in ("what failed",))
        + '<th class="num">at [s]</th><th>replay</th><th>picture</th>'
    )
    return f'<table id="failed"><thead><tr>{head}</tr></thead><tbody>{"".join(rows)}</tbody></table>'


def _errors_html(run: ResultsFolder) -> str:
    errors = error_records(run)
    if not errors:
        return '<p class="muted">none</p>'
    rows = []
    for r in errors:
        text = str(r.get("error", ""))
        first = text.splitlines()[0] if text.strip() else "(no message)"
        rows.append(
            f"<tr><td><code>{_e(r[run.key])}</code></td><td>{_e(r['family'])}</td><td>{_e(first)}</td>"
            f"<td><details><summary>show</summary><pre>{_e(text)}</pre></details></td></tr>"
        )
    return (
        f'<table id="errors"><thead><tr><th>id</th><th>family</th><th>error</th><th>full message</th></tr></thead>'
        f"<tbody>{''.join(rows)}</tbody></table>"
    )


def _config_html(run: ResultsFolder) -> str:
    if run.config is None:
        return f'<p class="muted">{NOT_RECORDED} (no config.json in the run folder)</p>'
    rows = "".join(f"<tr><th>{_e(k)}</th><td>{_e(v)}</td></tr>" for k, v in config_rows(run))
    out = f'<table class="kv" id="config"><tbody>{rows}</tbody></table>'
    packages = run.config.get("packages")
    if isinstance(packages, dict) and packages:
        rows = "".join(f"<tr><td>{_e(k)}</td><td>{_e(v)}</td></tr>" for k, v in sorted(packages.items()))
        out += '<h3>Packages</h3><table id="packages"><thead><tr><th>package</th><th>version</th></tr></thead>'
        out += f"<tbody>{rows}</tbody></table>"
    else:
        out += f'<p class="muted">packages: {NOT_RECORDED}</p>'
    options = run.config.get("config")
    if isinstance(options, dict) and options:
        rows = "".join(f"<tr><td>{_e(k)}</td><td><code>{_e(v)}</code></td></tr>" for k, v in sorted(options.items()))
        out += '<h3>Options</h3><table id="options"><thead><tr><th>option</th><th>value</th></tr></thead>'
        out += f"<tbody>{rows}</tbody></table>"
    return out


def _card(name: str, text: str, value: float | None) -> str:
    style = "" if value is None else f' style="background:{score_colour(value)};padding:0 6px;border-radius:4px"'
    return f'<div class="card"><div class="value"{style}>{_e(text)}</div><div class="label">{_e(name)}</div></div>'


def render_html(run: ResultsFolder) -> str:
    """The report as one self-contained HTML page (no scripts, no external resources)."""
    page_title = title(run)
    kind = "closed loop" if run.kind == "run" else "open-loop eval"
    cards = "".join(_card(name, text, v) for name, text, v in headline(run))
    two_stage = two_stage_line(run)
    legend = "; ".join(f"{label(m)} {METRIC_NAMES[m]}" for m in columns(run) if m in METRIC_NAMES)
    unit = "scenario" if run.kind == "run" else "scene"
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>simbench report: {_e(page_title)}</title>
<style>{_CSS}</style>
</head>
<body>
<main>
<header>
<h1>simbench report: {_e(page_title)}</h1>
<p class="meta">{_e(kind)} · results of {_e(results_date(run))} · {len(run.scenes)} {unit}s · {_e(run.path.name)}</p>
</header>
<section class="cards">{cards}</section>
<h2>Summary per family</h2>
{_summary_html(run)}
<p class="legend">Means over successful {unit}s. {_e(counts_note())} {_e(legend)}.</p>
{f'<p id="two-stage">{_e(two_stage)}</p>' if two_stage else ""}
<div class="charts">
<section><h2>Sub-metrics (overall mean)</h2>{_bars_svg(run)}</section>
<section><h2>Distribution of scores</h2>{_histogram_svg(run)}</section>
</div>
<h2>Worst {unit}s</h2>
{_worst_html(run)}
<h2>Failures</h2>
<p id="failures">{_e(failures_text(run))}</p>
{_failed_html(run)}
<h2>Errors</h2>
{_errors_html(run)}
<h2>Configuration</h2>
{_config_html(run)}
<footer>Written by <code>simbench report</code> from config.json and results.jsonl; regenerate with
<code>simbench report {_e(run.path.name)}</code>.</footer>
</main>
</body>
</html>
"""


__all__ = ["SUMMARY_HEADER_COLOUR", "render_html", "score_colour"]
