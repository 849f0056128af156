"""Scoring an executed episode with the scoring core's metric functions (definitions in docs/metrics.md).

Run-level sub-metrics, on the executed ego states against what the traffic actually did:
NC, DAC, DDC (intersections skipped), TLC over the whole run; TTC over the run; C and HC (nuPlan's
comfort windows over the run, centre accelerations); LK over the run; EC as the mean over
consecutive plans; EP as route progress relative to the reference policy's run of the same scenario.
They combine into PDMS and EPDMS with the presets' own :func:`simbench.scoring.combine` (navsim-v1.1,
navsim-v2.2). Each plan is also scored NAVSIM-style against the next 4 s of the log.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

import numpy as np

from simbench.metrics import (
    MetricResult,
    comfort,
    drivable_area_compliance,
    driving_direction_compliance,
    extended_comfort,
    lane_keeping,
    no_at_fault_collision,
    time_to_collision,
    traffic_light_compliance,
)
from simbench.metrics.base import violation_times
from simbench.metrics.comfort import V2_2_WINDOWS
from simbench.metrics.rollout import EgoRollout
from simbench.policy import make_policy
from simbench.presets import preset as get_preset
from simbench.scene.index import SceneIndex
from simbench.scene.observation import observation_from_scene
from simbench.scene.record import EgoHistory, EgoState, Scene, SceneMeta
from simbench.scoring import combine, score_scenes
from simbench.sim.episode import EpisodeLog
from simbench.sim.log_scenes import scene_from_log
from simbench.states import PACIFICA
from simbench.trajectory import Trajectory

PLAN_PRESETS = ("navsim-v1.1", "navsim-v2.2")  # every plan is scored under both: plan_pdms, plan_epdms
REFERENCE_POLICY = "pdm_closed"  # each plan's EP reference, as NAVSIM's metric cache
PROGRESS_THRESHOLD = 5.0  # [m] below it (for the reference) EP = 1, as NAVSIM's threshold


def episode_scene(log: EpisodeLog) -> Scene:
    """The whole episode as one Scene: agents and lights over every frame, the ego at the first state."""
    return Scene(SceneMeta(log.scenario_id, log.family, log.seed), EgoState.from_state(log.ego_states[0]), EgoHistory.empty(),
                 log.agents, log.map, log.red_lights)


@dataclass(frozen=True, slots=True)
class EpisodeMetrics:
    """The run-level metric results of an episode, with the index and rollout they were computed on."""

    index: SceneIndex
    rollout: EgoRollout
    results: dict[str, MetricResult]  # "nc", "dac", "ddc", "tlc", "ttc", "lk", and "c" on runs longer than 1.5 s
    agent_mask: np.ndarray | None = None  # (N,) the agents NC and TTC consider (v2.2 drops those overlapping the ego at t0)


def episode_metrics(log: EpisodeLog) -> EpisodeMetrics:
    """NC, DAC, DDC, TLC, TTC, LK and comfort over the executed ego states (one proposal, state t = frame t)."""
    index = SceneIndex.build(episode_scene(log))
    rollout = EgoRollout.build(log.ego_states[None], index)
    results = {
        "nc": no_at_fault_collision(rollout, index),
        "dac": drivable_area_compliance(rollout),
        "ddc": driving_direction_compliance(rollout, skip_intersections=True),
        "tlc": traffic_light_compliance(rollout, index),
        "ttc": time_to_collision(rollout, index),
        "lk": lane_keeping(rollout, index),
    }
    if len(log.ego_states) > 15:
        results["c"] = comfort(log.ego_states[None], PACIFICA.rear_axle_to_center, V2_2_WINDOWS)
    return EpisodeMetrics(index, rollout, results)


def score_episode(log: EpisodeLog, reference_progress: float | None, metrics: EpisodeMetrics | None = None,
                  plan_references: bool = True) -> dict:
    """Run-level sub-scores, totals, first violation times [s], and the per-plan scores (mean and series).

    ``metrics``: :func:`episode_metrics` of ``log`` when the caller already has them. ``plan_references``: see
    :func:`score_episode_plans`; the record's ``plan_reference`` says which was used.
    """
    metrics = metrics or episode_metrics(log)
    results = metrics.results
    scores = {name: float(r.value[0]) for name, r in results.items()}
    scores.setdefault("c", 1.0)
    scores["hc"] = scores["c"]
    first = violation_times({name: r.first_step[0] for name, r in results.items()})
    progress = log.route_progress()
    if reference_progress is None or reference_progress < PROGRESS_THRESHOLD:
        scores["ep"] = 1.0
    else:
        scores["ep"] = float(np.clip(progress / reference_progress, 0.0, 1.0))
    ec = _plan_consistency(log)
    if ec is not None:
        scores["ec"] = ec
    for name in PLAN_PRESETS:  # the run's totals, with the presets' own formula (EC's weight drops when it is absent)
        p = get_preset(name)
        scores[p.score_name] = float(combine(scores, p))
    plan_scores = score_episode_plans(log, same_map=metrics.index, references=plan_references)
    means = {k: float(np.mean(v)) if len(v) else None for k, v in plan_scores.items()}
    return {
        "scores": scores, "first_violation_s": first, "progress_m": progress, "reference_progress_m": reference_progress,
        **{f"plan_{get_preset(name).score_name}": means.get(name) for name in PLAN_PRESETS},
        "plan_scores": {k: [float(x) for x in v] for k, v in plan_scores.items()},
        "plan_reference": REFERENCE_POLICY if plan_references else "none (EP against the plan's own progress)",
    }


def _plan_consistency(log: EpisodeLog) -> float | None:
    """EC over the run: the fraction of consecutive plan pairs that pass NAVSIM's two-frame check."""
    plans = log.plans
    if len(plans) < 2:
        return None
    pairs = [(b.states, a.states) for a, b in zip(plans[:-1], plans[1:]) if b.step - a.step == log.replan_steps]
    if not pairs:
        return None
    current = np.stack([p[0] for p in pairs])
    previous = np.stack([p[1] for p in pairs])
    return float(extended_comfort(current, previous, shift=log.replan_steps).value.mean())


def scene_at(log: EpisodeLog, step: int) -> Scene:
    """The scene at ``step``, with the agents' recorded next 5 s at 10 Hz (NAVSIM's open-loop view of the log)."""
    return scene_from_log(log, step, native_10hz=True)


@functools.cache
def _reference_planner():
    return make_policy(REFERENCE_POLICY)


def plan_references(scene: Scene, presets: tuple[str, ...] = PLAN_PRESETS) -> dict[str, Trajectory]:
    """PDM-Closed's plan from ``scene``'s own observation (what the policy saw), picked by each preset's scorer as
    NAVSIM's metric cache builds each version's references; its 15 proposals are made once for all presets."""
    return plan_references_batch([scene], presets)[0]


def plan_references_batch(scenes: list[Scene], presets: tuple[str, ...] = PLAN_PRESETS) -> list[dict[str, Trajectory]]:
    """:func:`plan_references` of each scene (in replan order, so that PDM-Closed's map index carries over), with
    every scene's proposals scored in one call per preset."""
    return _reference_planner().plan_under_batch([observation_from_scene(s) for s in scenes], presets)


def score_episode_plans(log: EpisodeLog, same_map: SceneIndex | None = None, references: bool = True) -> dict[str, np.ndarray]:
    """NAVSIM score of every plan, in plan order (each against the traffic's actual next 4 s), per preset.

    ``references``: EP of each plan against PDM-Closed planned from the same observation under the same preset,
    as NAVSIM's metric cache does (two PDM-Closed plans per plan); False: against the plan's own progress (EP = 1),
    much faster. ``same_map``: an index of a scene of ``log`` (the episode's own) whose map polygon indexes every
    plan's scene reuses: the map is the same for the whole episode. All plans of the episode are scored in one
    :func:`~simbench.scoring.score_scenes` call per preset (under a preset weighting EC, the first, which has no plan
    before it, in its own), each plan's score bit-identical to scoring it alone.
    """
    if not log.plans:
        return {}
    scenes = [scene_at(log, plan.step) for plan in log.plans]
    indexes = []
    for scene in scenes:
        indexes.append(SceneIndex.build(scene, same_map=same_map))
        same_map = same_map or indexes[-1]
    refs = plan_references_batch(scenes) if references else None
    trajectories = [Trajectory(plan.poses, plan.interval) for plan in log.plans]
    previous = np.array([plan.states for plan in log.plans[:-1]])[:, None] if len(log.plans) > 1 else None
    totals = {}
    for preset in PLAN_PRESETS:
        scored = indexes if refs is None else [
            dataclasses.replace(index, scene=dataclasses.replace(scene, reference=r[preset]))
            for index, scene, r in zip(indexes, scenes, refs)
        ]
        if previous is None or "ec" not in dict(get_preset(preset).weights):
            totals[preset] = score_scenes(scored, trajectories, preset).score[:, 0]
            continue
        first = score_scenes(scored[:1], trajectories[:1], preset).score[:, 0]  # no plan before it: no EC
        rest = score_scenes(scored[1:], trajectories[1:], preset, previous_states=previous, previous_shift=log.replan_steps)
        totals[preset] = np.concatenate([first, rest.score[:, 0]])
    return totals
