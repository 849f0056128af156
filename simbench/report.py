"""A run folder's report: ``report.html`` (one static page: inline CSS and SVG, no scripts, nothing fetched) and ``report.md``.

Everything comes from what is on disk (``config.json``, ``results.jsonl`` and the replay and picture files
the records name), so the report can be regenerated at any time. Links are relative to the run folder
and URL-quoted, so the folder can be moved or zipped. Scores and sub-scores are in [0, 1], higher is
better; times are in seconds. A failure is :func:`simbench.results.is_failure`.
"""

from __future__ import annotations

import html
import json
import os
import tempfile
from collections import Counter
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from urllib.parse import quote

import numpy as np

from simbench.evaluation import summarise_eval
from simbench.results import METRIC_ORDER, MULTIPLIERS, failed_metrics, is_failure, read_records, sub_scores, summarise

KINDS = {"run": "scenario_id", "eval": "scene_id"}  # a run folder's kind -> the id key of its records
NOT_RECORDED = "not recorded"
WORST_COUNT = 10  # lowest-scoring successful records in the worst list (every error record is listed too)
BINS = 10  # histogram bins over [0, 1]
TOTALS = ("epdms", "pdms")  # a closed-loop record's combined scores, beside its sub-scores in ``scores``
SUMMARY_HEADER_COLOUR = "#1d3557"  # header background of the summary table (and nothing else on the page)
_COLUMN_ORDER = ("score",) + METRIC_ORDER
_SCALE = ((0.0, (244, 166, 166)), (0.5, (252, 211, 127)), (1.0, (150, 214, 155)))  # red, amber, green
_LABELS = {"epdms": "EPDMS", "pdms": "PDMS", "plan_pdms": "plan PDMS", "plan_epdms": "plan EPDMS", "score": "score"}
_NAMES = {"nc": "no at-fault collision", "dac": "drivable area compliance", "ddc": "driving direction compliance",
          "tlc": "traffic light compliance", "ep": "ego progress", "ttc": "time to collision", "c": "comfort",
          "lk": "lane keeping", "hc": "history comfort", "ec": "extended comfort"}


@dataclass(frozen=True, slots=True)
class RunFolder:
    """A run folder as read from disk; ``config`` is None where config.json is missing."""

    path: Path
    config: dict | None
    kind: str  # "run" (closed loop, ``simbench run``) or "eval" (``simbench eval``)
    records: tuple[dict, ...]  # every record, two-stage group records included
    summary: dict  # :func:`simbench.results.summarise` (kind run) or :func:`simbench.evaluation.summarise_eval` (kind eval)

    @property
    def key(self) -> str:
        """The id field of the records: ``scenario_id`` or ``scene_id``."""
        return KINDS[self.kind]

    @property
    def score_key(self) -> str:
        """The column of a group's score in :func:`groups`: ``epdms`` (closed loop) or ``score`` (eval)."""
        return "epdms" if self.kind == "run" else "score"

    @property
    def scenes(self) -> list[dict]:
        """The scenario (or scene) records: two-stage group records left out."""
        return [r for r in self.records if "group" not in r]

    @property
    def preset(self) -> str | None:
        """An eval run's preset (None where not recorded or for a closed-loop run)."""
        return (self.config or {}).get("preset") if self.kind == "eval" else None

    def setting(self, name: str) -> str:
        """A config.json value as text, or ``not recorded``."""
        value = (self.config or {}).get(name)
        if value is None or value == "":
            return NOT_RECORDED
        return ", ".join(map(str, value)) if isinstance(value, list) else str(value)

    def score(self, record: dict) -> float | None:
        """A record's score: ``scores["epdms"]`` (closed loop) or ``score`` (eval); None for an error record."""
        if record["status"] != "ok":
            return None
        value = record.get("scores", {}).get("epdms") if self.kind == "run" else record.get("score")
        return None if value is None else float(value)


@dataclass(frozen=True, slots=True)
class Group:
    """One family's (or, with ``overall``, every) records: counts and the means over the successful ones."""

    name: str
    ok: int
    total: int
    means: dict[str, float]  # metric -> mean in [0, 1], in column order (the score first)
    overall: bool = False


@dataclass(frozen=True, slots=True)
class Attachment:
    """A replay or picture of a record: ``href`` (relative, URL-quoted) where the file is in the run folder, else a note."""

    href: str | None
    note: str


@dataclass(frozen=True, slots=True)
class WorstRow:
    """One line of the worst list."""

    id: str
    family: str
    score: float | None  # None for an error record
    failed: str  # the failed multipliers, the lowest weighted sub-metric, or "error"
    at_s: float | None  # [s] first violation of the named metric(s), where recorded
    termination: str | None
    replay: Attachment
    picture: Attachment


def load_run(run_dir: Path) -> RunFolder:
    """Read a run folder (``config.json`` optional, ``results.jsonl`` required and non-empty)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"{run_dir}: no such run folder")
    results = run_dir / "results.jsonl"
    if not results.is_file():
        raise FileNotFoundError(f"{results}: no such file (a run folder holds results.jsonl)")
    config = _read_config(run_dir / "config.json")
    kind = _kind(config, run_dir / "config.json", results)
    key = KINDS[kind]
    try:
        records = read_records(results, key)
    except KeyError:
        raise ValueError(f"{results}: a record has no {key!r} field (expected in every record of a kind {kind!r} run)") from None
    if not records:
        raise ValueError(f"{results}: no records")
    for record in records:
        _check_record(record, kind, results)
    summary = summarise(records) if kind == "run" else summarise_eval(records, (config or {}).get("preset", NOT_RECORDED))
    return RunFolder(run_dir, config, kind, tuple(records), summary)


def _read_config(path: Path) -> dict | None:
    if not path.exists():
        return None
    try:
        config = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(config, dict):
        raise ValueError(f"{path}: expected a JSON object, got {type(config).__name__}")
    return config


def _kind(config: dict | None, config_path: Path, results: Path) -> str:
    """config.json's ``kind``; without one, ``eval`` where the records have ``scene_id``, else ``run``."""
    if config is not None and "kind" in config:
        if config["kind"] not in KINDS:
            raise ValueError(f"{config_path}: kind: expected one of {sorted(KINDS)}, got {config['kind']!r}")
        return config["kind"]
    for line in results.read_text().splitlines():
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(record, dict):
            return "eval" if "scene_id" in record else "run"
    return "run"


def _check_record(record: dict, kind: str, results: Path) -> None:
    rid = record[KINDS[kind]]
    need = ["family", "status"]
    if record.get("status") == "ok":
        need += ["scores"] if kind == "run" else ["score"] + ([] if "group" in record else ["filtered", "raw"])
    else:
        need += ["error"]
    missing = [f for f in need if f not in record]
    if missing:
        raise ValueError(f"{results}: record {rid!r}: missing field(s) {missing} (status {record.get('status')!r}, kind {kind!r})")


def ordered(metrics) -> list[str]:
    """Metric names in report column order: the eval ``score``, then :data:`METRIC_ORDER`, then any others by name."""
    rank = {m: i for i, m in enumerate(_COLUMN_ORDER)}
    return sorted(set(metrics), key=lambda m: (rank.get(m, len(rank)), m))


def label(metric: str) -> str:
    """A metric's column heading: ``EPDMS``, ``NC``, ``plan PDMS``, ..."""
    return _LABELS.get(metric, metric.upper())


def groups(run: RunFolder) -> list[Group]:
    """One :class:`Group` per family (by name), then the overall one; the means are ``summarise``'s / ``summarise_eval``'s."""
    s = run.summary
    out = []
    for name, g in list(s["families"].items()) + [("overall", s["overall"])]:
        if run.kind == "run":
            means, total = {m: g["means"][m] for m in ordered(g["means"])}, g["scenarios"]
        else:
            means = ({"score": g["score"]} if g["score"] is not None else {}) | {m: g["filtered"][m] for m in ordered(g["filtered"])}
            total = g["scenes"]
        out.append(Group(name, g["ok"], total, means, overall=name == "overall" and g is s["overall"]))
    return out


def columns(run: RunFolder) -> list[str]:
    """The metrics of the summary table: every metric with a mean in some group, score first."""
    return ordered({m for g in groups(run) for m in g.means})


def sub_metrics(run: RunFolder) -> list[str]:
    """The columns other than the score and PDMS (the sub-metrics, and a closed-loop run's plan scores)."""
    return [m for m in columns(run) if m not in (run.score_key, "pdms")]


def histogram(run: RunFolder) -> list[int]:
    """Successful records per score bin: :data:`BINS` equal bins over [0, 1], the last one closed."""
    scores = [s for s in map(run.score, run.scenes) if s is not None]
    return [int(c) for c in np.histogram(np.clip(scores, 0.0, 1.0), bins=BINS, range=(0.0, 1.0))[0]]


def worst(run: RunFolder) -> list[WorstRow]:
    """Every error record (by id), then the :data:`WORST_COUNT` lowest-scoring successful records, lowest first."""
    errors = sorted((r for r in run.scenes if r["status"] != "ok"), key=lambda r: str(r[run.key]))
    ok = sorted((r for r in run.scenes if run.score(r) is not None), key=lambda r: (run.score(r), str(r[run.key])))
    return [_worst_row(run, r) for r in errors + ok[:WORST_COUNT]]


def _worst_row(run: RunFolder, record: dict) -> WorstRow:
    named: list[str] = []
    if record["status"] != "ok":
        failed = "error"
    elif failed_metrics(record):
        named = failed_metrics(record)
        failed = ", ".join(label(m) for m in named) + " below 1"
    else:
        weighted = {m: v for m, v in sub_scores(record).items() if m not in MULTIPLIERS and m not in TOTALS}
        if weighted:
            lowest = min(ordered(weighted), key=lambda m: weighted[m])
            named, failed = [lowest], f"lowest {label(lowest)} {weighted[lowest]:.3f}"
        else:
            failed = "-"
    times = [t for t in ((record.get("first_violation_s") or {}).get(m) for m in named) if t is not None]
    return WorstRow(str(record[run.key]), str(record["family"]), run.score(record), failed, min(times) if times else None,
                    record.get("termination"), _attachment(run, record, "replay"), _attachment(run, record, "picture"))


def _attachment(run: RunFolder, record: dict, field: str) -> Attachment:
    value = record.get(field)
    if value:
        rel = _inside(run.path, str(value))
        if rel is not None:
            return Attachment(quote(rel), "")
        return Attachment(None, f"{field} file missing")
    mode = (run.config or {}).get("record")
    return Attachment(None, f"no {field}" if mode == "all" else f"no {field} (run with --record all)")


def _inside(root: Path, value: str) -> str | None:
    """``value`` as a path relative to ``root`` (posix) where it names a file inside ``root``, else None."""
    path = Path(value)
    if path.is_absolute():
        try:
            path = path.relative_to(root.absolute())
        except ValueError:
            return None
    rel = os.path.normpath(path)
    if rel == ".." or rel.startswith(".." + os.sep) or os.path.isabs(rel) or not (root / rel).is_file():
        return None
    return Path(rel).as_posix()


def failure_counts(run: RunFolder) -> dict:
    """``failures`` (:func:`is_failure`), ``errors``, ``records``, and ``by_metric``: failures per multiplier below 1."""
    scenes = run.scenes
    by_metric = Counter(m for r in scenes if r["status"] == "ok" for m in failed_metrics(r))
    return {"records": len(scenes), "failures": sum(map(is_failure, scenes)), "errors": sum(r["status"] != "ok" for r in scenes),
            "by_metric": {m: by_metric[m] for m in MULTIPLIERS if by_metric[m]}}


def score_colour(value: float) -> str:
    """Background of a cell holding ``value`` in [0, 1]: red at 0, amber at 0.5, green at 1, linear between (``#rrggbb``)."""
    v = min(max(float(value), 0.0), 1.0)
    (a, ca), (b, cb) = (_SCALE[0], _SCALE[1]) if v <= 0.5 else (_SCALE[1], _SCALE[2])
    t = (v - a) / (b - a)
    return "#" + "".join(f"{round(x + (y - x) * t):02x}" for x, y in zip(ca, cb))


def results_date(run: RunFolder) -> str:
    """When results.jsonl was last written (UTC, to the minute)."""
    mtime = (run.path / "results.jsonl").stat().st_mtime
    return datetime.fromtimestamp(mtime, timezone.utc).strftime("%Y-%m-%d %H:%M UTC")


def _policy(run: RunFolder) -> str:
    if run.config and run.config.get("policy"):
        return str(run.config["policy"])
    policies = sorted({str(r["policy"]) for r in run.records if r.get("policy")})
    return ", ".join(policies) or NOT_RECORDED


def _title(run: RunFolder) -> str:
    if run.kind == "run":
        return f"{_policy(run)} on {run.setting('suite')}"
    return f"{_policy(run)} on {run.setting('cache')} ({run.setting('preset')})"


def _config_rows(run: RunFolder) -> list[tuple[str, str]]:
    """(name, value) for the configuration section: the known settings first, then any other top-level values."""
    if run.kind == "run":
        known = [("kind", "kind"), ("policy", "policy"), ("policy version", "policy_version"), ("presets", "presets"),
                 ("suite", "suite"), ("seed", "seed"), ("scenarios", "scenarios"), ("record mode", "record")]
    else:
        known = [("kind", "kind"), ("policy", "policy"), ("policy version", "policy_version"), ("preset", "preset"),
                 ("cache", "cache"), ("seed", "seed"), ("record mode", "record")]
    known += [("git revision", "git_revision"), ("python", "python")]
    rows = [(name, run.kind if key == "kind" else run.setting(key)) for name, key in known]
    shown = {key for _, key in known} | {"packages", "config"}
    rows += [(key, run.setting(key)) for key in sorted(run.config or {}) if key not in shown]
    return rows


def _two_stage_line(run: RunFolder) -> str | None:
    ts = run.summary.get("two_stage")
    if not ts:
        return None
    if ts["epdms"] is None:
        return f"two-stage EPDMS: no successful group ({ts['errors']} of {ts['groups']} failed)"
    return (f"two-stage EPDMS {ts['epdms']:.3f} over {ts['ok']}/{ts['groups']} groups "
            f"(stage one {ts['stage_one']:.3f}, stage two {ts['stage_two']:.3f})")


def _headline(run: RunFolder) -> list[tuple[str, str, float | None]]:
    """(label, text, colour value) of the key numbers."""
    overall = groups(run)[-1]
    counts = failure_counts(run)
    out = []
    for m in (run.score_key, "pdms"):
        if m in overall.means:
            out.append((f"{label(m)} (mean)", f"{overall.means[m]:.3f}", overall.means[m]))
    out.append(("ok / all", f"{overall.ok}/{overall.total}", None))
    out.append(("failures", str(counts["failures"]), None))
    out.append(("errors", str(counts["errors"]), None))
    return out


def write_report(run_dir: Path) -> tuple[Path, Path]:
    """Write ``report.html`` and ``report.md`` into ``run_dir`` (each atomically) and return their paths."""
    run = load_run(Path(run_dir))
    html_path, md_path = run.path / "report.html", run.path / "report.md"
    _write_atomic(html_path, render_html(run))
    _write_atomic(md_path, render_markdown(run))
    return html_path, md_path


def _write_atomic(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


# --- HTML -------------------------------------------------------------------------------------------------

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


def _summary_html(run: RunFolder) -> str:
    cols = columns(run)
    head = "".join(f'<th class="num" title="{_e(_NAMES.get(m, label(m)))}">{_e(label(m))}</th>' for m in cols)
    rows = []
    for g in groups(run):
        attrs = ' class="overall"' if g.overall else f' data-family="{_e(g.name)}"'
        cells = "".join(_score_td(g.means.get(m)) for m in cols)
        rows.append(f"<tr{attrs}><td>{_e(g.name)}</td><td class=\"num\">{g.ok}/{g.total}</td>{cells}</tr>")
    return (f'<table id="summary"><thead><tr><th>family</th><th class="num">ok/all</th>{head}</tr></thead>'
            f"<tbody>{''.join(rows)}</tbody></table>")


def _bars_svg(run: RunFolder) -> str:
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
        parts.append(f'<text x="{left - 8}" y="{y + 14}" text-anchor="end">{_e(label(m))}</text>'
                     f'<rect x="{left}" y="{y + 3}" width="{width}" height="14" rx="2" fill="#e6ebf1"/>'
                     f'<rect x="{left}" y="{y + 3}" width="{width * min(max(v, 0.0), 1.0):.1f}" height="14" rx="2" fill="#4a78a8"/>'
                     f'<text x="{left + width + 8}" y="{y + 14}">{v:.3f}</text>')
    return "".join(parts) + "</svg>"


def _histogram_svg(run: RunFolder) -> str:
    counts = histogram(run)
    left, top, width, height, bottom = 36, 16, 400, 170, 34
    top_count = max(max(counts), 1)
    bar = width / BINS
    parts = [f'<svg class="chart" width="{left + width + 16}" height="{top + height + bottom}" '
             f'role="img" aria-label="histogram of per-scenario {_e(label(run.score_key))}">',
             f'<line x1="{left}" y1="{top + height}" x2="{left + width}" y2="{top + height}" stroke="#9aa5b1"/>']
    for i, c in enumerate(counts):
        h = height * c / top_count
        x = left + i * bar
        if c:
            parts.append(f'<rect x="{x + 2:.1f}" y="{top + height - h:.1f}" width="{bar - 4:.1f}" height="{h:.1f}" '
                         f'fill="{score_colour((i + 0.5) / BINS)}" stroke="#7b8794" stroke-width="0.6"/>'
                         f'<text x="{x + bar / 2:.1f}" y="{top + height - h - 4:.1f}" text-anchor="middle">{c}</text>')
    for i in range(BINS + 1):
        x = left + i * bar
        parts.append(f'<text x="{x:.1f}" y="{top + height + 16}" text-anchor="middle">{i / BINS:.1f}</text>')
    parts.append(f'<text x="{left + width / 2:.1f}" y="{top + height + 31}" text-anchor="middle">'
                 f'{_e(label(run.score_key))} per {"scenario" if run.kind == "run" else "scene"} (count per bin)</text>')
    return "".join(parts) + "</svg>"


def _attachment_html(a: Attachment, thumbnail: bool, text: str) -> str:
    if a.href is None:
        return f'<span class="muted">{_e(a.note)}</span>'
    if thumbnail:
        return f'<a href="{_e(a.href)}"><img class="thumb" src="{_e(a.href)}" alt="{_e(text)}"></a>'
    return f'<a href="{_e(a.href)}">{_e(text)}</a>'


def _worst_html(run: RunFolder) -> str:
    head = ["#", "id", "family", label(run.score_key), "what failed", "at [s]", "termination", "replay", "picture"]
    rows = []
    for i, w in enumerate(worst(run), 1):
        score = '<td class="num error">error</td>' if w.score is None else _score_td(w.score)
        rows.append(f'<tr><td class="num">{i}</td><td><code>{_e(w.id)}</code></td><td>{_e(w.family)}</td>{score}'
                    f'<td>{_e(w.failed)}</td><td class="num">{"-" if w.at_s is None else f"{w.at_s:.1f}"}</td>'
                    f'<td>{_e(w.termination or "-")}</td><td>{_attachment_html(w.replay, False, "replay")}</td>'
                    f'<td>{_attachment_html(w.picture, True, "picture of " + w.id)}</td></tr>')
    ths = "".join(f'<th class="num">{_e(h)}</th>' if h in ("#", "at [s]", label(run.score_key)) else f"<th>{_e(h)}</th>" for h in head)
    return f'<table id="worst"><thead><tr>{ths}</tr></thead><tbody>{"".join(rows)}</tbody></table>'


def _failures_text(run: RunFolder) -> str:
    c = failure_counts(run)
    parts = [f"{m.upper()} {n}" for m, n in c["by_metric"].items()]
    detail = f" ({c['errors']} error{'' if c['errors'] == 1 else 's'}" + (", multipliers below 1: " + ", ".join(parts) if parts else "") + ")"
    return f"{c['failures']} of {c['records']} failed{detail}: a failure is an error or NC, DAC, DDC or TLC below 1."


def _errors_html(run: RunFolder) -> str:
    errors = sorted((r for r in run.scenes if r["status"] != "ok"), key=lambda r: str(r[run.key]))
    if not errors:
        return '<p class="muted">none</p>'
    rows = []
    for r in errors:
        text = str(r.get("error", ""))
        first = text.splitlines()[0] if text.strip() else "(no message)"
        rows.append(f"<tr><td><code>{_e(r[run.key])}</code></td><td>{_e(r['family'])}</td><td>{_e(first)}</td>"
                    f"<td><details><summary>show</summary><pre>{_e(text)}</pre></details></td></tr>")
    return (f'<table id="errors"><thead><tr><th>id</th><th>family</th><th>error</th><th>full message</th></tr></thead>'
            f'<tbody>{"".join(rows)}</tbody></table>')


def _config_html(run: RunFolder) -> str:
    if run.config is None:
        return f'<p class="muted">{NOT_RECORDED} (no config.json in the run folder)</p>'
    rows = "".join(f"<tr><th>{_e(k)}</th><td>{_e(v)}</td></tr>" for k, v in _config_rows(run))
    out = f'<table class="kv" id="config"><tbody>{rows}</tbody></table>'
    packages = run.config.get("packages")
    if isinstance(packages, dict) and packages:
        rows = "".join(f"<tr><td>{_e(k)}</td><td>{_e(v)}</td></tr>" for k, v in sorted(packages.items()))
        out += f'<h3>Packages</h3><table id="packages"><thead><tr><th>package</th><th>version</th></tr></thead><tbody>{rows}</tbody></table>'
    else:
        out += f'<p class="muted">packages: {NOT_RECORDED}</p>'
    options = run.config.get("config")
    if isinstance(options, dict) and options:
        rows = "".join(f"<tr><td>{_e(k)}</td><td><code>{_e(v)}</code></td></tr>" for k, v in sorted(options.items()))
        out += f'<h3>Options</h3><table id="options"><thead><tr><th>option</th><th>value</th></tr></thead><tbody>{rows}</tbody></table>'
    return out


def _card(name: str, text: str, value: float | None) -> str:
    style = "" if value is None else f' style="background:{score_colour(value)};padding:0 6px;border-radius:4px"'
    return f'<div class="card"><div class="value"{style}>{_e(text)}</div><div class="label">{_e(name)}</div></div>'


def render_html(run: RunFolder) -> str:
    """The report as one self-contained HTML page (no scripts, no external resources)."""
    title = _title(run)
    kind = "closed loop" if run.kind == "run" else "open-loop eval"
    cards = "".join(_card(name, text, v) for name, text, v in _headline(run))
    two_stage = _two_stage_line(run)
    legend = "; ".join(f"{label(m)} {_NAMES[m]}" for m in columns(run) if m in _NAMES)
    unit = "scenario" if run.kind == "run" else "scene"
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>simbench report: {_e(title)}</title>
<style>{_CSS}</style>
</head>
<body>
<main>
<header>
<h1>simbench report: {_e(title)}</h1>
<p class="meta">{_e(kind)} · results of {_e(results_date(run))} · {len(run.scenes)} {unit}s · {_e(run.path.name)}</p>
</header>
<section class="cards">{cards}</section>
<h2>Summary per family</h2>
{_summary_html(run)}
<p class="legend">Means over successful {unit}s (errors are counted, not averaged in). {_e(legend)}.</p>
{f'<p id="two-stage">{_e(two_stage)}</p>' if two_stage else ""}
<div class="charts">
<section><h2>Sub-metrics (overall mean)</h2>{_bars_svg(run)}</section>
<section><h2>Distribution of scores</h2>{_histogram_svg(run)}</section>
</div>
<h2>Worst {unit}s</h2>
{_worst_html(run)}
<h2>Failures</h2>
<p id="failures">{_e(_failures_text(run))}</p>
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


# --- Markdown ---------------------------------------------------------------------------------------------


def _md(value) -> str:
    """Text for a markdown table cell: pipes escaped, on one line."""
    return " ".join(str(value).split()).replace("|", "\\|")


def _md_table(head: list[str], rows: list[list[str]], right: set[int]) -> str:
    rule = ["--:" if i in right else "---" for i in range(len(head))]
    lines = [head, rule] + rows
    return "\n".join("| " + " | ".join(cells) + " |" for cells in lines)


def _text_bar(value: float, width: int = 20) -> str:
    filled = round(min(max(value, 0.0), 1.0) * width)
    return "█" * filled + "░" * (width - filled)


def _md_attachment(a: Attachment, text: str) -> str:
    return f"[{text}]({a.href})" if a.href else _md(a.note)


def render_markdown(run: RunFolder) -> str:
    """The report as markdown: the same sections as the HTML page, with text bars and a text histogram."""
    title = _title(run)
    kind = "closed loop" if run.kind == "run" else "open-loop eval"
    unit = "scenario" if run.kind == "run" else "scene"
    out = [f"# simbench report: {title}", "",
           f"{kind} · results of {results_date(run)} · {len(run.scenes)} {unit}s · {run.path.name}", "",
           " · ".join(f"**{name}: {text}**" if i == 0 else f"{name}: {text}" for i, (name, text, _) in enumerate(_headline(run))), ""]

    cols = columns(run)
    rows = [[f"**{g.name}**" if g.overall else _md(g.name), f"{g.ok}/{g.total}"]
            + [f"{g.means[m]:.3f}" if m in g.means else "-" for m in cols] for g in groups(run)]
    out += ["## Summary per family", "", _md_table(["family", "ok/all"] + [label(m) for m in cols], rows, set(range(1, len(cols) + 2))), "",
            f"Means over successful {unit}s (errors are counted, not averaged in)."]
    two_stage = _two_stage_line(run)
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
    rows = [[str(i), _md(w.id), _md(w.family), "error" if w.score is None else f"{w.score:.3f}", _md(w.failed),
             "-" if w.at_s is None else f"{w.at_s:.1f}", _md(w.termination or "-"), _md_attachment(w.replay, "replay"),
             _md_attachment(w.picture, "picture")] for i, w in enumerate(worst(run), 1)]
    out += [_md_table(["#", "id", "family", label(run.score_key), "what failed", "at [s]", "termination", "replay", "picture"], rows,
                      {0, 3, 5}), ""]
    out += ["## Failures", "", _failures_text(run), "", "## Errors", ""]
    errors = sorted((r for r in run.scenes if r["status"] != "ok"), key=lambda r: str(r[run.key]))
    for r in errors:
        text = str(r.get("error", ""))
        out.append(f"- {_md(r[run.key])} ({_md(r['family'])}): {_md(text.splitlines()[0] if text.strip() else '(no message)')}")
    if not errors:
        out.append("none")
    out += ["", "## Configuration", ""]
    if run.config is None:
        out.append(f"{NOT_RECORDED} (no config.json in the run folder)")
    else:
        out += [_md_table(["setting", "value"], [[_md(k), _md(v)] for k, v in _config_rows(run)], set()), ""]
        packages = run.config.get("packages")
        if isinstance(packages, dict) and packages:
            out += ["Packages:", "", _md_table(["package", "version"], [[_md(k), _md(v)] for k, v in sorted(packages.items())], set())]
        else:
            out.append(f"packages: {NOT_RECORDED}")
        options = run.config.get("config")
        if isinstance(options, dict) and options:
            out += ["", "Options:", "", _md_table(["option", "value"], [[_md(k), _md(v)] for k, v in sorted(options.items())], set())]
    return "\n".join(out) + "\n"


__all__ = ["Attachment", "Group", "RunFolder", "WorstRow", "columns", "failure_counts", "groups", "histogram", "label", "load_run",
           "ordered", "render_html", "render_markdown", "score_colour", "sub_metrics", "worst", "write_report"]
