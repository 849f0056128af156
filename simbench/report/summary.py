"""The summary of a results folder: per-family and overall means of a closed-loop run or an open-loop eval."""

from __future__ import annotations

import numpy as np

from simbench.records import METRIC_ORDER, failed_metrics


def summarise(records: list[dict]) -> dict:
    """Per-family and overall means of every sub-metric over successful scenarios, with counts.

    Scenarios that raised (status ``error``) are counted (``errors``) and listed (``failed_ids``), not
    averaged in (as NAVSIM skips failed scenes), so ``errors`` must be read beside the means. ``failed``
    counts the successful scenarios with a multiplier below 1 (:func:`simbench.records.failed_metrics`).
    Records are taken in id order, so the means do not depend on the order in which workers finished
    (a float sum does).
    """
    records = sorted(records, key=lambda r: r["scenario_id"])
    groups: dict[str, list[dict]] = {}
    for r in records:
        groups.setdefault(r["family"], []).append(r)
    out = {"families": {}, "overall": _group(records)}
    for family in sorted(groups):
        out["families"][family] = _group(groups[family])
    return out


def _metric_values(record: dict) -> dict[str, float]:
    values = dict(record.get("scores", {}))
    for key in ("plan_pdms", "plan_epdms"):
        if record.get(key) is not None:
            values[key] = record[key]
    return values


def _failed(ok: list[dict]) -> int:
    """How many successful records have a multiplier below 1 (the failures that are not errors)."""
    return sum(bool(failed_metrics(r)) for r in ok)


def _group(records: list[dict]) -> dict:
    ok = [r for r in records if r["status"] == "ok"]
    means = {}
    for metric in METRIC_ORDER:
        values = [_metric_values(r)[metric] for r in ok if metric in _metric_values(r)]
        if values:
            means[metric] = float(np.mean(values))
    return {"scenarios": len(records), "ok": len(ok), "failed": _failed(ok), "errors": len(records) - len(ok),
            "failed_ids": sorted(r["scenario_id"] for r in records if r["status"] != "ok"), "means": means}


def summarise_eval(records: list[dict], preset: str) -> dict:
    """Means over scenes (one-stage) and, where the cache has second-stage scenes, over two-stage groups,
    taken in scene id order (independent of the order in which workers finished)."""
    records = sorted(records, key=lambda r: r["scene_id"])
    groups = [r for r in records if "group" in r]
    records = [r for r in records if "group" not in r]

    def group(rows):
        ok = [r for r in rows if r["status"] == "ok"]
        out = {
            "scenes": len(rows),
            "ok": len(ok),
            "failed": _failed(ok),
            "errors": len(rows) - len(ok),
            "score": float(np.mean([r["score"] for r in ok])) if ok else None,
        }
        names = sorted({k for r in ok for k in r["filtered"]})
        out["filtered"] = {k: float(np.mean([r["filtered"][k] for r in ok if k in r["filtered"]])) for k in names}
        out["raw"] = {k: float(np.mean([r["raw"][k] for r in ok if k in r["raw"]])) for k in names}
        return out

    families = sorted({r["family"] for r in records})
    out = {
        "preset": preset,
        "overall": group(records),
        "families": {f: group([r for r in records if r["family"] == f]) for f in families},
        "failed_ids": sorted(r["scene_id"] for r in records + groups if r["status"] != "ok"),
    }
    if groups:
        ok = [g for g in groups if g["status"] == "ok"]
        out["two_stage"] = {
            "groups": len(groups),
            "ok": len(ok),
            "errors": len(groups) - len(ok),
            "epdms": float(np.mean([g["score"] for g in ok])) if ok else None,
            "stage_one": float(np.mean([(g["stage_one"]["orig"] + g["stage_one"]["prev"]) / 2 for g in ok])) if ok else None,
            "stage_two": float(np.mean([(g["stage_two"]["now"] + g["stage_two"]["prev"]) / 2 for g in ok])) if ok else None,
            "families": {
                f: float(np.mean([g["score"] for g in ok if g["family"] == f])) for f in sorted({g["family"] for g in ok})
            },
        }
    return out


def two_stage_sentence(two_stage: dict) -> str:
    """``summary["two_stage"]`` as one sentence, for the terminal and the report."""
    if two_stage["epdms"] is None:
        return f"two-stage EPDMS: no successful group ({two_stage['errors']} of {two_stage['groups']} failed)"
    return (
        f"two-stage EPDMS {two_stage['epdms']:.3f} over {two_stage['ok']}/{two_stage['groups']} groups "
        f"(stage one {two_stage['stage_one']:.3f}, stage two {two_stage['stage_two']:.3f})"
    )
