"""Run results on disk: one JSON line per scenario, appended atomically as each finishes, and a summary.

A line is written with a single ``write`` on an ``O_APPEND`` descriptor and fsynced, so an
interrupted run leaves whole lines (a torn last line is ignored on resume). The summary and the
config are written to a temporary file and renamed.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from simbench.atomic_files import write_text_atomic

METRIC_ORDER = ("epdms", "pdms", "nc", "dac", "ddc", "tlc", "ep", "ttc", "c", "lk", "hc", "ec", "plan_pdms", "plan_epdms")
MULTIPLIERS = ("nc", "dac", "ddc", "tlc")  # the sub-metrics that multiply the score: below 1 is a failure


def sub_scores(record: dict) -> dict[str, float]:
    """A record's sub-scores: a closed-loop run's ``scores``, or an eval scene's human-filtered ``filtered``."""
    return record.get("scores") or record.get("filtered") or {}


def record_score(record: dict) -> float | None:
    """A record's score: a closed-loop run's EPDMS (``scores["epdms"]``) or an eval scene's ``score``; None for an error."""
    if record["status"] != "ok":
        return None
    value = record["scores"].get("epdms") if "scores" in record else record.get("score")
    return None if value is None else float(value)


def failed_metrics(record: dict) -> list[str]:
    """The multiplier sub-metrics of a successful record that fell below 1, in :data:`MULTIPLIERS` order."""
    scores = sub_scores(record)
    return [m for m in MULTIPLIERS if m in scores and scores[m] < 1.0]


def is_failure(record: dict) -> bool:
    """A failed scenario: it raised (status ``error``) or a multiplier sub-metric fell below 1."""
    return record["status"] != "ok" or bool(failed_metrics(record))


def append_record(path: Path, record: dict) -> None:
    line = (json.dumps(record, sort_keys=True) + "\n").encode()
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, line)
        os.fsync(fd)
    finally:
        os.close(fd)


def drop_torn_tail(path: Path) -> None:
    """Cut a partly written last line (an interrupted append) so that new records start on a line of their own."""
    if not path.exists():
        return
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        with open(path, "r+b") as f:
            f.truncate(data.rfind(b"\n") + 1)


def read_records(path: Path, key: str = "scenario_id") -> list[dict]:
    """Complete records in ``path`` (a torn last line from an interruption is skipped); for a repeated ``key``, the later line wins."""
    if not path.exists():
        return []
    records = {}
    for line in path.read_text().splitlines():
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            continue
        records[record[key]] = record
    return list(records.values())


def write_json_atomic(path: Path, data) -> None:
    write_text_atomic(path, json.dumps(data, indent=1, sort_keys=True))


def _metric_values(record: dict) -> dict[str, float]:
    values = dict(record.get("scores", {}))
    for key in ("plan_pdms", "plan_epdms"):
        if record.get(key) is not None:
            values[key] = record[key]
    return values


def summarise(records: list[dict]) -> dict:
    """Per-family and overall means of every sub-metric over successful scenarios, with counts.

    Failed scenarios (status ``error``) are counted and listed, not averaged in (as NAVSIM skips
    failed scenes), so ``errors`` must be read beside the means.
    """
    groups: dict[str, list[dict]] = {}
    for r in records:
        groups.setdefault(r["family"], []).append(r)
    out = {"families": {}, "overall": _group(records)}
    for family in sorted(groups):
        out["families"][family] = _group(groups[family])
    return out


def _group(records: list[dict]) -> dict:
    ok = [r for r in records if r["status"] == "ok"]
    means = {}
    for metric in METRIC_ORDER:
        values = [_metric_values(r)[metric] for r in ok if metric in _metric_values(r)]
        if values:
            means[metric] = float(np.mean(values))
    return {"scenarios": len(records), "ok": len(ok), "errors": len(records) - len(ok),
            "failed_ids": sorted(r["scenario_id"] for r in records if r["status"] != "ok"), "means": means}
