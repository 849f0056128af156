"""``simbench eval``: NAVSIM's open-loop evaluation on cached scenes (PDMS v1.1, one-stage EPDMS v2.2).

Each scene: the policy plans once from its observation, the plan is simulated for 4 s and scored
with the scene's recorded traffic and PDM-Closed reference. Under ``navsim-v2.2`` EC compares the
plan with the plan of the same run's previous scene (0.5 s earlier), the human filter applies, and
a scene without a predecessor drops EC's weight (as NAVSIM's one-stage evaluation). The final
score is the mean over successful scenes; failed scenes are error records, counted and listed,
not averaged in (NAVSIM skips them).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from simbench.eval.two_stage import group_score, weights
from simbench.geometry import to_world
from simbench.media.scene_episode import write_scene_media
from simbench.media.writer import check_record_mode, media_or_error
from simbench.metrics import extended_comfort
from simbench.metrics.base import violation_times
from simbench.policy import load_policy, make_policy, option_settings, options_to_json, parse_policy_options, plan_batch
from simbench.presets import preset as get_preset
from simbench.report.summary import summarise_eval
from simbench.scene.cache import GIVEN_REFERENCES, CacheError, CacheOptions, SceneCache
from simbench.scene.index import SceneIndex
from simbench.scene.observation import observation_from_scene
from simbench.scoring import combine, score_trajectories
from simbench.sim.log_scenes import with_reference
from simbench.states import STEP
from simbench.util.atomic_files import write_json_atomic
from simbench.util.jsonl import append_record, drop_torn_tail, read_records
from simbench.util.provenance import provenance, read_recorded_settings, refuse_other_run, setting_differences
from simbench.util.workers import WorkerPool


def evaluate_scenario(cache_dir: str, scene_ids: list[str], policy_name: str, preset: str, two_stage: bool = False,
                      out_dir: str | None = None, record_mode: str = "none", already_done: tuple[str, ...] = (),
                      replan_references: bool = False, policy_options: dict | None = None) -> list[dict]:
    """Worker side: every scene of one scenario in time order (so EC can see the previous plan);
    with ``two_stage``, then the scenario's two-stage groups (records with a ``group`` key).
    Replays and failure pictures (``record_mode``, see :mod:`simbench.media.scene_episode`) go under ``out_dir``, except for
    ``already_done`` scenes (a resumed evaluation re-scores them only so that EC sees their plans).
    ``replan_references``: plan each scene's reference again under ``preset`` (see :func:`references_needed`).
    ``policy_options``: the policy's options as :func:`~simbench.policy.options_to_json` writes them (None: its defaults)."""
    cache = SceneCache(cache_dir)
    policy = make_policy(policy_name, options=policy_options)
    reference = make_policy(cache.options.reference_policy, preset=preset) if replan_references else None
    records, previous, previous_step = [], None, None
    plans = {}
    shift = round(cache.options.interval / STEP)
    planned = _plan_scenes(cache, scene_ids, policy, reference)
    for scene_id in scene_ids:
        entry = cache._by_id[scene_id]
        record = {"scene_id": scene_id, "scenario_id": entry.scenario_id, "family": entry.family, "split": entry.split}
        try:
            if isinstance(planned[scene_id], Exception):
                raise planned[scene_id]
            scene, plan = planned[scene_id]
            index = SceneIndex.build(scene)  # once, for the scores and the scene's replay
            consecutive = previous is not None and entry.step - previous_step == shift
            scores = score_trajectories(
                index, plan, preset, previous_states=previous[None] if consecutive else None, previous_shift=shift
            )
            record.update(
                status="ok",
                score=float(scores.score[0]),
                filtered={k: float(v[0]) for k, v in scores.filtered.items()},
                raw={k: float(v[0]) for k, v in scores.raw.items()},
                first_violation_s=violation_times({k: v[0] for k, v in scores.filtered_first_step().items()}),
            )
            previous, previous_step = scores.states[0], entry.step
            plans[scene_id] = (scene, plan, scores)
            if out_dir is not None and scene_id not in already_done:
                record.update(media_or_error(write_scene_media, index, plan, scores, policy_name, Path(out_dir), record_mode))
        except Exception as e:  # one scene's failure is its own error record
            record.update(status="error", error=f"{type(e).__name__}: {e}")
            previous = None
        records.append(record)
    if two_stage:
        records += _two_stage_groups(cache, scene_ids, plans, policy, preset, reference)
    return records


def _plan_scenes(cache: SceneCache, scene_ids: list[str], policy, reference=None) -> dict:
    """Each scene's ``(scene, plan)``, or the exception that loading or planning it raised; with a ``reference``
    policy, each scene's reference plan is made anew by it.

    Every observation of a scenario is known up front, so they go to the policy in one
    :func:`~simbench.policy.plan_batch` call (a learned planner batches them on its device); if that
    call fails, each scene is planned alone so that a failure costs only its own scene.
    """
    out: dict = {}
    for scene_id in scene_ids:
        try:
            scene = cache.load(scene_id)
            scene = with_reference(scene, reference) if reference is not None else scene
            out[scene_id] = (scene, observation_from_scene(scene))
        except Exception as e:  # noqa: BLE001 - recorded as that scene's error
            out[scene_id] = e
    ready = [s for s in scene_ids if not isinstance(out[s], Exception)]
    try:
        plans = plan_batch(policy, [out[s][1] for s in ready])
        if len(plans) != len(ready):
            raise ValueError(f"plan_batch returned {len(plans)} plans for {len(ready)} observations")
    except Exception:  # noqa: BLE001 - planned one by one below, each failure its own
        plans = []
        for s in ready:
            try:
                plans.append(policy.plan(out[s][1]))
            except Exception as e:  # noqa: BLE001
                plans.append(e)
    for s, plan in zip(ready, plans):
        out[s] = plan if isinstance(plan, Exception) else (out[s][0], plan)
    return out


def _two_stage_groups(cache: SceneCache, scene_ids: list[str], plans: dict, policy, preset: str, reference=None) -> list[dict]:
    """One record per group: 1/2 [S1(orig) sum w S2(now) + S1(prev) sum w' S2(prev)] (simbench.eval.two_stage)."""
    p = get_preset(preset)
    shift = round(cache.options.interval / STEP)
    second = {}
    for e in cache.entries:
        if e.stage == 2 and e.group in scene_ids:
            second.setdefault(e.group, {}).setdefault(e.pair, {})[e.role] = e
    # Every second-stage scene of the scenario in one plan_batch call, in the order the groups are scored.
    order = [
        pairs[i][role].scene_id
        for _, pairs in sorted(second.items())
        for i in sorted(pairs)
        for role in ("now", "prev")
        if role in pairs[i]
    ]
    planned = _plan_scenes(cache, order, policy, reference)
    out = []
    for group, pairs in sorted(second.items()):
        entry = cache._by_id[group]
        record = {
            "group": group,
            "scene_id": f"{group}#two-stage",
            "scenario_id": entry.scenario_id,
            "family": entry.family,
            "split": entry.split,
        }
        prev_id = next((i for i in scene_ids if cache._by_id[i].step == entry.step - shift), None)
        try:
            if group not in plans or prev_id not in plans:
                raise RuntimeError(f"first-stage scene {group if group not in plans else prev_id} failed")
            stage1 = {}
            orig_scene, orig_plan, orig_scores = plans[group]
            prev_scene, prev_plan, prev_scores = plans[prev_id]
            ec = float(orig_scores.filtered.get("ec", np.ones(1))[0])
            for name, scores in (("orig", orig_scores), ("prev", prev_scores)):
                sub = {k: v.copy() for k, v in scores.filtered.items()}
                sub["ec"] = np.array([ec])
                stage1[name] = float(combine(sub, p)[0])
            s2 = {"now": [], "prev": []}
            starts = {"now": [], "prev": []}
            for i in sorted(pairs):
                states, results = {}, {}
                for role in ("now", "prev"):
                    got = planned[pairs[i][role].scene_id]
                    if isinstance(got, Exception):
                        raise got
                    scene, plan = got
                    results[role] = score_trajectories(scene, plan, preset)
                    states[role] = results[role].states
                    starts[role].append(scene.ego.pose[:2])
                pair_ec = extended_comfort(states["now"], states["prev"], shift).value
                for role in ("now", "prev"):
                    sub = {k: v.copy() for k, v in results[role].filtered.items()}
                    sub["ec"] = pair_ec
                    s2[role].append(float(combine(sub, p)[0]))
            end_now = to_world(orig_plan.poses[0, -1], orig_scene.ego.pose)[:2]
            end_prev = to_world(prev_plan.poses[0, -1], prev_scene.ego.pose)[:2]
            w_now, w_prev = weights(end_now, np.array(starts["now"])), weights(end_prev, np.array(starts["prev"]))
            record.update(
                status="ok",
                score=group_score(stage1["orig"], stage1["prev"], np.array(s2["now"]), w_now, np.array(s2["prev"]), w_prev),
                stage_one={"orig": stage1["orig"], "prev": stage1["prev"]},
                stage_two={"now": float(np.dot(w_now, s2["now"])), "prev": float(np.dot(w_prev, s2["prev"]))},
                filtered={},
                raw={},
            )
        except Exception as e:
            record.update(status="error", error=f"{type(e).__name__}: {e}")
        out.append(record)
    return out


def references_needed(options: CacheOptions, preset: str, cache_dir: Path) -> bool:
    """Whether the cache's reference plans must be planned again for ``preset``: NAVSIM's metric cache picks PDM-Closed's
    proposal with the version's own scorer, so a navsim-v2.2 eval of a cache built under navsim-v1.1 re-plans them.
    A cache whose references an older reference planner made is refused (a CacheError): rebuild it. References that
    came with the scenes (:func:`~simbench.scene.cache.write_scene_cache`) are used as they are."""
    if options.reference_policy == GIVEN_REFERENCES:
        return False
    current = load_policy(options.reference_policy).version
    if options.reference_version != current:
        made = f"version {options.reference_version}" if options.reference_version else "an unrecorded version"
        raise CacheError(f"{cache_dir}: its references were planned by {options.reference_policy} {made}; this simbench's is "
                         f"version {current}: rebuild the cache with 'simbench cache build'")
    return options.reference_policy == "pdm_closed" and options.reference_preset != preset


def reference_note(options: CacheOptions, preset: str, replan: bool) -> str:
    """What EP is normalised by, for config.json and the report."""
    if options.reference_policy == GIVEN_REFERENCES:
        return "the scenes' own reference plans"
    if replan:
        return f"{options.reference_policy} re-planned under {preset} (the cache's were planned under {options.reference_preset})"
    return f"{options.reference_policy} from the cache (planned under {options.reference_preset})"


def evaluate(
    policy_name: str,
    cache_dir: Path,
    preset: str,
    out: Path,
    workers: int = 1,
    resume: bool = False,
    on_result=None,
    record: str = "failures",
    on_resume=None,
    policy_options: Sequence[str] = (),
):
    """Evaluate (or resume evaluating) ``policy_name`` on every scene of the cache; records are written as they finish.

    ``policy_options``: ``KEY=VALUE`` texts for the policy's ``Options`` (``--policy-option``), recorded in config.json
    with every option's value and checked on ``resume``.

    ``record``: rerun replays of the failed scenes (``failures``), of all, or of none; failed scenes
    always get their picture. ``on_result(scenario_id, rows)`` is called as each scenario finishes;
    ``on_resume(records, scenarios_done)`` once, first, with what a resumed evaluation already has.
    Under ``navsim-v2.2`` a cache with second-stage scenes is also evaluated two-stage (``summary["two_stage"]``).
    """
    get_preset(preset)
    check_record_mode(record)
    cls = load_policy(policy_name)
    options = options_to_json(parse_policy_options(cls, policy_options))
    cache = SceneCache(cache_dir)
    results = out / "results.jsonl"
    if results.exists() and not resume:
        raise FileExistsError(f"{results} exists; pass --resume to continue that evaluation, or choose another --out")
    two_stage = preset == "navsim-v2.2" and any(e.stage == 2 for e in cache.entries)
    replan = references_needed(cache.options, preset, cache_dir)
    config = {
        "kind": "eval",
        "policy": policy_name,
        "policy_version": getattr(cls, "version", ""),
        "policy_options": options,
        "preset": preset,
        "cache": str(cache_dir),
        "scenes": len(cache.entries),
        "two_stage": two_stage,
        "workers": workers,
        "record": record,
        "references": reference_note(cache.options, preset, replan),
        **provenance(),
    }
    if resume:
        _check_resume(out, config)
    out.mkdir(parents=True, exist_ok=True)
    drop_torn_tail(results)
    finished = read_records(results, "scene_id")
    done = {r["scene_id"] for r in finished}
    write_json_atomic(out / "config.json", config)
    by_scenario: dict[str, list] = {}
    for e in sorted(cache.entries, key=lambda e: (e.scenario_id, e.step)):
        if e.stage == 1:
            by_scenario.setdefault(e.scenario_id, []).append(e.scene_id)
    tasks = [
        (s, (str(cache_dir), ids, policy_name, preset, two_stage, str(out), record, tuple(i for i in ids if i in done), replan,
             options))
        for s, ids in by_scenario.items()
        if not set(ids) <= done
    ]
    if on_resume:
        on_resume(finished, len(by_scenario) - len(tasks))
    for scenario_id, status, value in WorkerPool(evaluate_scenario, workers).run(tasks):
        rows = (
            value
            if status == "ok"
            else [
                {
                    "scene_id": i,
                    "scenario_id": scenario_id,
                    "family": cache._by_id[i].family,
                    "split": cache._by_id[i].split,
                    "status": "error",
                    "error": value,
                }
                for i in by_scenario[scenario_id]
            ]
        )
        new = [row for row in rows if row["scene_id"] not in done]  # a partly done scenario is re-scored whole
        for row in new:
            append_record(results, row)
        if on_result:
            on_result(scenario_id, new)
    records = read_records(results, "scene_id")
    summary = summarise_eval(records, preset)
    write_json_atomic(out / "summary.json", summary)
    return records, summary


def _result_settings(config: dict) -> dict:
    """The settings of an eval's config.json record that shape its results, by the name a refused resume shows."""
    settings = {
        "kind": config.get("kind"),
        "policy": config.get("policy"),
        "policy version": config.get("policy_version"),
        "preset": config.get("preset"),
        # The cache by where it is (however the path is written) and by its size (a cache built further since).
        "cache": str(Path(config["cache"]).resolve()) if isinstance(config.get("cache"), str) else None,
        "scenes": config.get("scenes"),
        "two-stage": config.get("two_stage"),
        "record mode": config.get("record"),
        "references": config.get("references"),  # not in the config.json of older evaluations
    }
    return {k: v for k, v in settings.items() if v is not None} | option_settings(config.get("policy_options"))


def _check_resume(out: Path, config: dict) -> None:
    """Refuse (ValueError naming each difference, a policy option among them) to resume into a folder that holds another
    evaluation. Workers may differ."""
    recorded = _result_settings(read_recorded_settings(out / "config.json"))
    refuse_other_run(out, setting_differences(recorded, _result_settings(config)))


__all__ = ["evaluate", "evaluate_scenario", "reference_note", "references_needed"]
