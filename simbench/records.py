"""A result record: one closed-loop scenario's or one eval scene's line in ``results.jsonl``.

What a record scored, and whether it failed. The files themselves are :mod:`simbench.util.jsonl`;
the means over many records are :mod:`simbench.report.summary`.
"""

from __future__ import annotations

from simbench.presets import PRESETS

METRIC_ORDER = ("epdms", "pdms", "nc", "dac", "ddc", "tlc", "ep", "ttc", "c", "lk", "hc", "ec", "plan_pdms", "plan_epdms")
# The sub-metrics that multiply some preset's score (below 1 is a failure), from the presets themselves.
MULTIPLIERS = tuple(m for m in METRIC_ORDER if any(m in p.multipliers for p in PRESETS.values()))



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
