"""``simbench eval``: NAVSIM's open-loop evaluation on cached scenes (PDMS v1.1, one-stage EPDMS v2.2).

Each scene: the policy plans once from its observation, the plan is simulated for 4 s and scored
with the scene's recorded traffic and PDM-Closed reference. Under ``navsim-v2.2`` EC compares the
plan with the plan of the same run's previous scene (0.5 s earlier), the human filter applies, and
a scene without a predecessor drops EC's weight (as NAVSIM's one-stage evaluation). The final
score is the mean over successful scenes; failed scenes are error records, counted and listed,
not averaged in (NAVSIM skips them).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from simbench.results import append_record, drop_torn_tail, read_records, write_json_atomic
from simbench.scene_cache import SceneCache


def evaluate_scenario(cache_dir: str, scene_ids: list[str], policy_name: str, preset: str) -> list[dict]:
    """Worker side: every scene of one scenario in time order (so EC can see the previous plan)."""
    from simbench.observation import observation_from_scene
    from simbench.policy import make_policy
    from simbench.scoring import score_trajectories

    cache = SceneCache(cache_dir)
    policy = make_policy(policy_name)
    records, previous, previous_step = [], None, None
    for scene_id in scene_ids:
        entry = cache._by_id[scene_id]
        record = {"scene_id": scene_id, "scenario_id": entry.scenario_id, "family": entry.family, "split": entry.split}
        try:
            scene = cache.load(scene_id)
            plan = policy.plan(observation_from_scene(scene))
            consecutive = previous is not None and entry.step - previous_step == round(cache.options.interval / 0.1)
            scores = score_trajectories(scene, plan, preset, previous_states=previous[None] if consecutive else None)
            record.update(status="ok", score=float(scores.score[0]),
                          filtered={k: float(v[0]) for k, v in scores.filtered.items()},
                          raw={k: float(v[0]) for k, v in scores.raw.items()})
            previous, previous_step = scores.states[0], entry.step
        except Exception as e:  # one scene's failure is its own error record
            record.update(status="error", error=f"{type(e).__name__}: {e}")
            previous = None
        records.append(record)
    return records


def summarise_eval(records: list[dict], preset: str) -> dict:
    def group(rows):
        ok = [r for r in rows if r["status"] == "ok"]
        out = {"scenes": len(rows), "ok": len(ok), "errors": len(rows) - len(ok), "score": float(np.mean([r["score"] for r in ok])) if ok else None}
        names = sorted({k for r in ok for k in r["filtered"]})
        out["filtered"] = {k: float(np.mean([r["filtered"][k] for r in ok if k in r["filtered"]])) for k in names}
        out["raw"] = {k: float(np.mean([r["raw"][k] for r in ok if k in r["raw"]])) for k in names}
        return out

    families = sorted({r["family"] for r in records})
    return {"preset": preset, "overall": group(records), "families": {f: group([r for r in records if r["family"] == f]) for f in families},
            "failed_ids": sorted(r["scene_id"] for r in records if r["status"] != "ok")}


def evaluate(policy_name: str, cache_dir: Path, preset: str, out: Path, workers: int = 1, resume: bool = False, on_result=None):
    """Evaluate (or resume evaluating) ``policy_name`` on every scene of the cache; records are written as they finish."""
    from simbench.policy import load_policy_class
    from simbench.presets import preset as get_preset
    from simbench.workers import WorkerPool

    get_preset(preset)
    load_policy_class(policy_name)
    cache = SceneCache(cache_dir)
    out.mkdir(parents=True, exist_ok=True)
    results = out / "results.jsonl"
    if results.exists() and not resume:
        raise FileExistsError(f"{results} exists; pass --resume to continue that evaluation, or choose another --out")
    drop_torn_tail(results)
    done = {r["scene_id"] for r in read_records(results, "scene_id")}
    by_scenario: dict[str, list] = {}
    for e in sorted(cache.entries, key=lambda e: (e.scenario_id, e.step)):
        by_scenario.setdefault(e.scenario_id, []).append(e.scene_id)
    tasks = [(s, (str(cache_dir), ids, policy_name, preset)) for s, ids in by_scenario.items() if not set(ids) <= done]
    for scenario_id, status, value in WorkerPool(evaluate_scenario, workers).run(tasks):
        rows = value if status == "ok" else [
            {"scene_id": i, "scenario_id": scenario_id, "family": cache._by_id[i].family, "split": cache._by_id[i].split,
             "status": "error", "error": value} for i in by_scenario[scenario_id]]
        for row in rows:
            if row["scene_id"] not in done:
                append_record(results, row)
        if on_result:
            on_result(scenario_id, rows)
    records = read_records(results, "scene_id")
    summary = summarise_eval(records, preset)
    write_json_atomic(out / "summary.json", summary)
    return records, summary


__all__ = ["evaluate", "evaluate_scenario", "read_records", "summarise_eval"]
