"""Replays and failure pictures of open-loop (``simbench eval``) scenes: the policy's plan, simulated for 4 s
in the scene's recorded traffic, shown the way a closed-loop episode is.

A scored scene is recast as a short :class:`~simbench.sim.episode.EpisodeLog` (the simulated ego states
at 0.1 s, the scene's agents and lights, the one plan) and its preset's results as
:class:`~simbench.sim.episode_scoring.EpisodeMetrics`, so both kinds of run share one replay writer,
one event log and one picture; the human and PDM-Closed futures are drawn beside the plan.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from simbench.geometry import to_world
from simbench.media.writer import wants_media, write_media
from simbench.metrics import MetricResult
from simbench.metrics.base import violation_times
from simbench.metrics.collision import agent_mask
from simbench.metrics.rollout import EgoRollout
from simbench.presets import preset as get_preset
from simbench.scene.index import SceneIndex
from simbench.scene.record import Scene
from simbench.scoring import Scores
from simbench.sim.episode import EpisodeLog, PlanRecord
from simbench.sim.episode_scoring import EpisodeMetrics
from simbench.trajectory import Trajectory

RUN_LEVEL = ("nc", "dac", "ddc", "tlc", "ttc", "lk", "c", "hc")


def scene_as_episode(scene: Scene, plan: Trajectory, scores: Scores, policy: str) -> EpisodeLog:
    """The scored plan of ``scene`` as a 4 s episode (ego states from the scorer's simulation)."""
    states = scores.states[0]
    return EpisodeLog(
        scenario_id=scene.meta.scene_id, family=scene.meta.scenario.rsplit("-", 1)[0] if scene.meta.scenario else "",
        seed=scene.meta.seed, policy=policy, ego_states=states, agents=scene.agents, red_lights=scene.red_lights, map=scene.map,
        plans=(PlanRecord(0, plan.poses[0], plan.interval, states),), collisions=(), termination="open loop, 4 s",
        replan_steps=len(states), commands=np.full(len(states), int(scene.command), dtype=np.int8),
    )


def scores_as_episode_metrics(index: SceneIndex, scores: Scores) -> EpisodeMetrics:
    """The preset's sub-scores after the human filter, with their first violation steps (none where the filter
    reset a metric to 1), as episode metrics; contacts see the agents the preset's NC sees."""
    rollout = EgoRollout.build(scores.states[:1], index)
    first = scores.filtered_first_step()
    results = {name: MetricResult(np.asarray(scores.filtered[name][:1], dtype=np.float64), np.asarray(first[name][:1]))
               for name in RUN_LEVEL if name in scores.filtered and name in first}
    return EpisodeMetrics(index, rollout, results, agent_mask(index, get_preset(scores.preset).drop_initial_overlaps))


def reference_paths(scene: Scene) -> dict[str, np.ndarray]:
    """World-frame rear-axle paths ``(K, 2)`` of the scene's human and PDM-Closed futures, where it has them."""
    out = {}
    for name, trajectory in (("human", scene.human), ("pdm_closed", scene.reference)):
        if trajectory is not None:
            out[name] = to_world(np.vstack([np.zeros(3), trajectory.poses[0]]), scene.ego.pose)[:, :2]
    return out


def write_scene_media(index: SceneIndex, plan: Trajectory, scores: Scores, policy: str, out_dir: Path, record: str) -> dict:
    """Replay and failure picture of one scored scene (``index.scene``), as ``record`` asks (see :func:`write_media`)."""
    filtered = {k: float(v[0]) for k, v in scores.filtered.items()}
    result = {"scores": {**filtered, get_preset(scores.preset).score_name: float(scores.score[0])},
              "first_violation_s": violation_times({k: v[0] for k, v in scores.filtered_first_step().items()}),
              "progress_m": float(scores.progress[0])}
    scene = index.scene
    if not wants_media(result, record):
        return {"replay": None, "picture": None}  # nothing to draw: skip building the rollout
    return write_media(
        scene_as_episode(scene, plan, scores, policy),
        result,
        scores_as_episode_metrics(index, scores),
        out_dir,
        record,
        reference_paths(scene),
    )


__all__ = ["reference_paths", "scene_as_episode", "scores_as_episode_metrics", "write_scene_media"]
