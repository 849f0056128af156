"""Synthetic run folders for the report, compare and CLI tests: records with known means, written to disk."""

from __future__ import annotations

import json
from pathlib import Path

from PIL import Image

from simbench.util.jsonl import append_record

SUB = ("nc", "dac", "ddc", "tlc", "ep", "ttc", "c", "lk", "hc", "ec")
ODD_ID = "odd lane#1 ?%&-9001"  # characters that must be URL-quoted in a link
CONFIG = {"kind": "run", "policy": "idm", "policy_version": "7b", "suite": "smoke", "seed": 3,
          "presets": ["navsim-v2.2 (EPDMS)", "navsim-v1.1 (PDMS)"], "scenarios": 15, "record": "failures",
          "git_revision": "ab19d7cfeedbeef", "python": "3.11.7", "packages": {"numpy": "2.4.6", "rerun-sdk": "0.99.1"},
          "config": {"workers": "2", "timeout": "900.0"}}
SMALL_CONFIG = {"kind": "run", "policy": "idm", "suite": "smoke"}


def make_run(folder: Path, records: list[dict], config: dict | None = CONFIG) -> Path:
    """A run folder holding ``records`` in results.jsonl and ``config`` in config.json (none where None)."""
    folder.mkdir(parents=True, exist_ok=True)
    if config is not None:
        (folder / "config.json").write_text(json.dumps(config))
    for r in records:
        append_record(folder / "results.jsonl", r)
    return folder


def write_png(path: Path, colour=(40, 90, 160)) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.new("RGB", (64, 36), colour).save(path)


# --- one closed-loop run with every kind of row: failures, errors, odd ids ------------------------------------


def run_record(sid: str, family: str, epdms: float, **scores) -> dict:
    """An ok closed-loop record: every sub-score 1 unless given, EPDMS as given, PDMS a fixed function of it."""
    values = {m: 1.0 for m in SUB} | scores | {"epdms": epdms, "pdms": round(epdms * 0.9, 6)}
    return {"scenario_id": sid, "family": family, "seed": int(sid.rsplit("-", 1)[1]), "policy": "idm", "status": "ok",
            "scores": values, "first_violation_s": {}, "plan_pdms": 0.5 + epdms / 4, "plan_epdms": 0.4 + epdms / 4,
            "progress_m": 100.0, "reference_progress_m": 120.0, "termination": "duration", "duration_s": 15.0, "plans": 30,
            "sumo_collisions": 0, "wall_s": 0.5}


def error_record(sid: str, family: str, message: str) -> dict:
    return {
        "scenario_id": sid,
        "family": family,
        "seed": int(sid.rsplit("-", 1)[1]),
        "policy": "idm",
        "status": "error",
        "error": message,
    }


def closed_loop_records() -> list[dict]:
    """Three families, 13 ok records (so the worst list cuts three), two errors, three failures (NC/DAC/TLC below 1)."""
    recs = [
        run_record("braking_lead-9000", "braking_lead", 0.0, nc=0.0, ep=0.6) | {"first_violation_s": {"nc": 4.2, "ttc": 3.9}},
        run_record("braking_lead-9001", "braking_lead", 0.81, ttc=0.4),
        run_record("braking_lead-9002", "braking_lead", 0.93, ep=0.7),
        run_record("braking_lead-9003", "braking_lead", 0.97),
        error_record(
            "braking_lead-9004",
            "braking_lead",
            "RuntimeError: SUMO closed the connection\nTraceback (most recent call last):\n  x",
        ),
        run_record("free_lane-9000", "free_lane", 0.55, dac=0.0, lk=0.3) | {"first_violation_s": {"dac": 7.5}},
        run_record("free_lane-9001", "free_lane", 0.62, ep=0.2),
        run_record("free_lane-9002", "free_lane", 0.99),
        run_record("free_lane-9003", "free_lane", 0.98),
        run_record(ODD_ID, "odd lane#1 ?%&", 0.33, tlc=0.5) | {"first_violation_s": {"tlc": 2.0}},
        run_record("odd lane#1 ?%&-9002", "odd lane#1 ?%&", 0.41, hc=0.1),
        run_record("odd lane#1 ?%&-9003", "odd lane#1 ?%&", 0.77, ec=0.6),
        run_record("odd lane#1 ?%&-9004", "odd lane#1 ?%&", 0.88),
        run_record("odd lane#1 ?%&-9005", "odd lane#1 ?%&", 0.95),
        error_record("odd lane#1 ?%&-9006", "odd lane#1 ?%&", "ValueError: bad <route> & lane\nmore"),
    ]
    recs[0] |= {"replay": "replays/braking_lead-9000.rrd", "picture": "pictures/braking_lead-9000.png"}
    recs[5] |= {"replay": "replays/free_lane-9000.rrd", "picture": None}  # the replay is named but not on disk
    recs[9] |= {"replay": f"replays/{ODD_ID}.rrd", "picture": f"pictures/{ODD_ID}.png"}
    return recs


# --- two closed-loop runs with known deltas, and one-scene evals -------------------------------------------


def scored(sid: str, epdms: float, nc: float = 1.0, ep: float = 1.0, ec: float | None = None) -> dict:
    """An ok closed-loop record of family ``sid`` less its seed, with PDMS = EPDMS."""
    scores = {"nc": nc, "dac": 1.0, "ddc": 1.0, "tlc": 1.0, "ep": ep, "epdms": epdms, "pdms": epdms} | (
        {"ec": ec} if ec is not None else {}
    )
    return {
        "scenario_id": sid,
        "family": sid.rsplit("-", 1)[0],
        "seed": int(sid.rsplit("-", 1)[1]),
        "policy": "idm",
        "status": "ok",
        "scores": scores,
    }


def errored(sid: str) -> dict:
    """An error closed-loop record of family ``sid`` less its seed."""
    return {
        "scenario_id": sid,
        "family": sid.rsplit("-", 1)[0],
        "seed": int(sid.rsplit("-", 1)[1]),
        "policy": "idm",
        "status": "error",
        "error": "RuntimeError: boom",
    }


def compared_runs(root: Path) -> tuple[Path, Path]:
    """Run folders ``root/a`` and ``root/b``: f1 in both, f2 only in A, f3 only in B; EC only in B; f1-1 starts failing
    (NC 0), f1-2 stops (error -> ok). B − A: f1 EPDMS 1.4/3 − 0.7, f1 EP 2.3/3 − 0.7, overall EPDMS 2.36/4 − 1.8/3."""
    a = make_run(
        root / "a",
        [scored("f1-1", 0.9, ep=0.8), errored("f1-2"), scored("f1-3", 0.5, ep=0.6), scored("f2-1", 0.4, ep=0.4)],
        SMALL_CONFIG,
    )
    b = make_run(
        root / "b",
        [
            scored("f1-1", 0.0, nc=0.0, ep=0.7, ec=0.9),
            scored("f1-2", 0.8, ep=1.0, ec=0.5),
            scored("f1-3", 0.6, ep=0.6, ec=0.7),
            scored("f3-1", 0.96, ec=1.0),
        ],
        SMALL_CONFIG,
    )
    return a, b


def eval_run(folder: Path, preset: str | None, score: float) -> Path:
    """An eval run folder with one ok scene of family f1 scoring ``score`` (EP the same), under ``preset``
    (none recorded where None)."""
    record = {
        "scene_id": "f1-1000-t0020",
        "scenario_id": "f1-1000",
        "family": "f1",
        "split": "test",
        "status": "ok",
        "score": score,
        "filtered": {"nc": 1.0, "ep": score},
        "raw": {"nc": 1.0, "ep": score},
    }
    return make_run(
        folder, [record], {"kind": "eval", "policy": "idm", "cache": "cache/test"} | ({"preset": preset} if preset else {})
    )
