"""A run folder as read from disk (``config.json``, ``results.jsonl``) and what the reports derive from its records.

Scores and sub-scores are in [0, 1], higher is better; times are in seconds. A failure is
:func:`simbench.records.is_failure`. Attachment links are relative to the run folder and URL-quoted,
so the folder can be moved or zipped.
"""

from __future__ import annotations

import json
import os
from collections import Counter
from dataclasses import dataclass, replace
from datetime import datetime, timezone
from pathlib import Path
from urllib.parse import quote

import numpy as np

from simbench.metrics.base import METRIC_NAMES
from simbench.records import (
    METRIC_ORDER,
    MULTIPLIERS,
    failed_metrics,
    is_failure,
    record_score,
    sub_scores,
)
from simbench.report.summary import summarise, summarise_eval, two_stage_sentence
from simbench.util.jsonl import read_records

KINDS = {"run": "scenario_id", "eval": "scene_id"}  # a run folder's kind -> the id key of its records
NOT_RECORDED = "not recorded"
WORST_COUNT = 10  # lowest-scoring successful records in the worst list (every error record is listed too)
BINS = 10  # histogram bins over [0, 1]
TOTALS = ("epdms", "pdms")  # a closed-loop record's combined scores, beside its sub-scores in ``scores``
_COLUMN_ORDER = ("score",) + METRIC_ORDER
_LABELS = {"epdms": "EPDMS", "pdms": "PDMS", "plan_pdms": "plan PDMS", "plan_epdms": "plan EPDMS", "score": "score"}


@dataclass(frozen=True, slots=True)
class ResultsFolder:
    """A run folder as read from disk; ``config`` is None where config.json is missing."""

    path: Path
    config: dict | None
    kind: str  # "run" (closed loop, ``simbench run``) or "eval" (``simbench eval``)
    records: tuple[dict, ...]  # every record, two-stage group records included
    summary: dict  # simbench.report.summary: ``summarise`` (kind run) or ``summarise_eval`` (kind eval)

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
        return record_score(record)


@dataclass(frozen=True, slots=True)
class Group:
    """One family's (or, with ``overall``, every) records: counts and the means over the successful ones.

    ``total`` = ``ok`` + ``errors``; ``failed`` are the successful records with a multiplier below 1.
    """

    name: str
    ok: int
    total: int
    failed: int
    errors: int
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


# --- reading and checking -----------------------------------------------------------------------------------


def load_results_folder(run_dir: Path) -> ResultsFolder:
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
    return ResultsFolder(run_dir, config, kind, tuple(records), summary)


def restricted(run: ResultsFolder, ids) -> ResultsFolder:
    """``run`` holding only the records whose id (``run.key``) is in ``ids``, its summary recomputed from them."""
    records = tuple(r for r in run.records if r[run.key] in ids)
    summary = summarise(list(records)) if run.kind == "run" else summarise_eval(list(records), run.summary["preset"])
    return replace(run, records=records, summary=summary)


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
        raise ValueError(
            f"{results}: record {rid!r}: missing field(s) {missing} (status {record.get('status')!r}, kind {kind!r})"
        )


# --- metrics: order and headings ----------------------------------------------------------------------------


def ordered(metrics) -> list[str]:
    """Metric names in report column order: the eval ``score``, then :data:`METRIC_ORDER`, then any others by name."""
    rank = {m: i for i, m in enumerate(_COLUMN_ORDER)}
    return sorted(set(metrics), key=lambda m: (rank.get(m, len(rank)), m))


def label(metric: str) -> str:
    """A metric's column heading: ``EPDMS``, ``NC``, ``plan PDMS``, ..."""
    return _LABELS.get(metric, metric.upper())


# --- derived from the records -------------------------------------------------------------------------------


def groups(run: ResultsFolder) -> list[Group]:
    """One :class:`Group` per family (by name), then the overall one; the means are ``summarise``'s / ``summarise_eval``'s."""
    s = run.summary
    out = []
    for name, g in list(s["families"].items()) + [("overall", s["overall"])]:
        if run.kind == "run":
            means, total = {m: g["means"][m] for m in ordered(g["means"])}, g["scenarios"]
        else:
            means = ({"score": g["score"]} if g["score"] is not None else {}) | {
                m: g["filtered"][m] for m in ordered(g["filtered"])
            }
            total = g["scenes"]
        out.append(Group(name, g["ok"], total, g["failed"], g["errors"], means, overall=name == "overall" and g is s["overall"]))
    return out


def columns(run: ResultsFolder) -> list[str]:
    """The metrics of the summary table: every metric with a mean in some group, score first."""
    return ordered({m for g in groups(run) for m in g.means})


def sub_metrics(run: ResultsFolder) -> list[str]:
    """The columns other than the score and PDMS (the sub-metrics, and a closed-loop run's plan scores)."""
    return [m for m in columns(run) if m not in (run.score_key, "pdms")]


def histogram(run: ResultsFolder) -> list[int]:
    """Successful records per score bin: :data:`BINS` equal bins over [0, 1], the last one closed."""
    scores = [s for s in map(run.score, run.scenes) if s is not None]
    return [int(c) for c in np.histogram(np.clip(scores, 0.0, 1.0), bins=BINS, range=(0.0, 1.0))[0]]


def error_records(run: ResultsFolder) -> list[dict]:
    """The error records (scenes only, two-stage groups left out), by id."""
    return sorted((r for r in run.scenes if r["status"] != "ok"), key=lambda r: str(r[run.key]))


def worst(run: ResultsFolder) -> list[WorstRow]:
    """Every error record (by id), then the :data:`WORST_COUNT` lowest-scoring successful records, lowest first."""
    ok = sorted((r for r in run.scenes if run.score(r) is not None), key=lambda r: (run.score(r), str(r[run.key])))
    return [_worst_row(run, r) for r in error_records(run) + ok[:WORST_COUNT]]


def failed_rows(run: ResultsFolder) -> list[WorstRow]:
    """Every successful record with a multiplier below 1, lowest score first: the full list the worst table cuts short."""
    failed = sorted(
        (r for r in run.scenes if r["status"] == "ok" and is_failure(r)), key=lambda r: (run.score(r), str(r[run.key]))
    )
    return [_worst_row(run, r) for r in failed]


def _worst_row(run: ResultsFolder, record: dict) -> WorstRow:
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
    return WorstRow(
        str(record[run.key]),
        str(record["family"]),
        run.score(record),
        failed,
        min(times) if times else None,
        record.get("termination"),
        _attachment(run, record, "replay"),
        _attachment(run, record, "picture"),
    )


def _attachment(run: ResultsFolder, record: dict, field: str) -> Attachment:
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


def failure_counts(run: ResultsFolder) -> dict:
    """``failures`` (:func:`is_failure`), ``errors``, ``records``, and ``by_metric``: failures per multiplier below 1."""
    scenes = run.scenes
    by_metric = Counter(m for r in scenes if r["status"] == "ok" for m in failed_metrics(r))
    return {
        "records": len(scenes),
        "failures": sum(map(is_failure, scenes)),
        "errors": sum(r["status"] != "ok" for r in scenes),
        "by_metric": {m: by_metric[m] for m in MULTIPLIERS if by_metric[m]},
    }


# --- text shared by both renderers --------------------------------------------------------------------------


def results_date(run: ResultsFolder) -> str:
    """When results.jsonl was last written (UTC, to the minute)."""
    mtime = (run.path / "results.jsonl").stat().st_mtime
    return datetime.fromtimestamp(mtime, timezone.utc).strftime("%Y-%m-%d %H:%M UTC")


def _policy(run: ResultsFolder) -> str:
    if run.config and run.config.get("policy"):
        return str(run.config["policy"])
    policies = sorted({str(r["policy"]) for r in run.records if r.get("policy")})
    return ", ".join(policies) or NOT_RECORDED


def title(run: ResultsFolder) -> str:
    """``POLICY on SUITE`` (closed loop) or ``POLICY on CACHE (PRESET)`` (eval)."""
    if run.kind == "run":
        return f"{_policy(run)} on {run.setting('suite')}"
    return f"{_policy(run)} on {run.setting('cache')} ({run.setting('preset')})"


def config_rows(run: ResultsFolder) -> list[tuple[str, str]]:
    """(name, value) for the configuration section: the known settings first, then any other top-level values."""
    if run.kind == "run":
        known = [
            ("kind", "kind"),
            ("policy", "policy"),
            ("policy version", "policy_version"),
            ("presets", "presets"),
            ("suite", "suite"),
            ("seed", "seed"),
            ("scenarios", "scenarios"),
            ("record mode", "record"),
        ]
    else:
        known = [
            ("kind", "kind"),
            ("policy", "policy"),
            ("policy version", "policy_version"),
            ("preset", "preset"),
            ("cache", "cache"),
            ("seed", "seed"),
            ("record mode", "record"),
        ]
    known += [("git revision", "git_revision"), ("python", "python")]
    rows = [(name, run.kind if key == "kind" else run.setting(key)) for name, key in known]
    shown = {key for _, key in known} | {"packages", "config"}
    rows += [(key, run.setting(key)) for key in sorted(run.config or {}) if key not in shown]
    return rows


def two_stage_line(run: ResultsFolder) -> str | None:
    """The two-stage EPDMS sentence of an eval with two-stage groups, else None."""
    ts = run.summary.get("two_stage")
    return two_stage_sentence(ts) if ts else None


def _multiplier_names() -> str:
    names = [label(m) for m in MULTIPLIERS]
    return ", ".join(names[:-1]) + " or " + names[-1] if len(names) > 1 else "".join(names)


def count_headings(run: ResultsFolder) -> tuple[str, str, str]:
    """The headings of a group's counts: ``scenarios`` (``scenes`` for an eval), ``failed``, ``errors``."""
    return ("scenarios" if run.kind == "run" else "scenes", "failed", "errors")


def count_cells(group: Group) -> tuple[str, str, str]:
    """A group's counts under :func:`count_headings`: all its records, the failed ones (scored, a multiplier below 1)
    and the errors (raised, not scored); failed and errors are disjoint."""
    return (str(group.total), str(group.failed), str(group.errors))


def counts_note() -> str:
    """What the count columns mean, for under a summary table."""
    return (f"failed: scored, with {_multiplier_names()} below 1; "
            "errors: raised, not scored (counted, not averaged in).")


def headline(run: ResultsFolder) -> list[tuple[str, str, float | None]]:
    """(label, text, colour value) of the key numbers."""
    overall = groups(run)[-1]
    out = []
    for m in (run.score_key, "pdms"):
        if m in overall.means:
            out.append((f"{label(m)} (mean)", f"{overall.means[m]:.3f}", overall.means[m]))
    out += [(name, text, None) for name, text in zip(count_headings(run), count_cells(overall))]
    return out


def failures_text(run: ResultsFolder) -> str:
    """The failures sentence: how many failed, the errors and the failures per multiplier."""
    c = failure_counts(run)
    parts = [f"{m.upper()} {n}" for m, n in c["by_metric"].items()]
    failed = c["failures"] - c["errors"]
    detail = f"{failed} failed" + (" (multipliers below 1: " + ", ".join(parts) + ")" if parts else "")
    detail += f" and {c['errors']} error{'' if c['errors'] == 1 else 's'}"
    return (f"{c['failures']} of {c['records']} are failures: {detail}. "
            f"A failure is an error or {_multiplier_names()} below 1.")


__all__ = [
    "BINS",
    "KINDS",
    "METRIC_NAMES",
    "NOT_RECORDED",
    "TOTALS",
    "WORST_COUNT",
    "Attachment",
    "Group",
    "ResultsFolder",
    "WorstRow",
    "columns",
    "config_rows",
    "count_cells",
    "count_headings",
    "counts_note",
    "error_records",
    "failed_rows",
    "failure_counts",
    "failures_text",
    "groups",
    "headline",
    "histogram",
    "label",
    "load_results_folder",
    "ordered",
    "restricted",
    "results_date",
    "sub_metrics",
    "title",
    "two_stage_line",
    "worst",
]
