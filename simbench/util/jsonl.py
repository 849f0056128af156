"""JSON Lines files appended atomically: one record per line, as each result finishes.

A line is written with a single ``write`` on an ``O_APPEND`` descriptor and fsynced, so an
interrupted run leaves whole lines (a torn last line is cut on resume and skipped on reading).
"""

from __future__ import annotations

import json
import os
from pathlib import Path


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
    """Complete records in ``path`` (a torn last line from an interruption is skipped); for a repeated ``key``,
    the later line wins."""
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


__all__ = ["append_record", "drop_torn_tail", "read_records"]
