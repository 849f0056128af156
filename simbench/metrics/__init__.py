"""Sub-metrics as functions of an :class:`~simbench.metrics.rollout.EgoRollout` and a :class:`~simbench.scene.index.SceneIndex`.

``METRICS`` is the registry of per-proposal metrics, each ``fn(rollout, index, preset) -> MetricResult``.
EP (normalised against the reference) and EC (two consecutive plans) need more than one rollout
and are combined in :mod:`simbench.scoring`.
"""

from __future__ import annotations

from typing import Callable

from simbench.metrics.base import NO_VIOLATION, MetricResult
from simbench.metrics.collision import no_at_fault_collision
from simbench.metrics.comfort import comfort, comfort_of_scenes, extended_comfort, history_comfort, history_comfort_of_scenes
from simbench.metrics.lane import lane_keeping, raw_progress
from simbench.metrics.map_compliance import (
    drivable_area_compliance,
    driving_direction_compliance,
    traffic_light_compliance,
)
from simbench.metrics.rollout import EgoRollout
from simbench.metrics.ttc import time_to_collision
from simbench.scene.index import SceneIndex

MetricFn = Callable[[EgoRollout, SceneIndex, "object"], MetricResult]


def _rear_to_center(index: SceneIndex) -> float:
    return index.scene.ego.vehicle.rear_axle_to_center


METRICS: dict[str, MetricFn] = {
    "nc": lambda r, i, p: no_at_fault_collision(r, i, p.drop_initial_overlaps),
    "dac": lambda r, i, p: drivable_area_compliance(r),
    "ddc": lambda r, i, p: driving_direction_compliance(r, p.ddc_skip_intersections),
    "tlc": lambda r, i, p: traffic_light_compliance(r, i),
    "ttc": lambda r, i, p: time_to_collision(r, i, p.ttc_truncate, p.drop_initial_overlaps),
    "c": lambda r, i, p: comfort(r.states, _rear_to_center(i)),
    "hc": lambda r, i, p: history_comfort(r.states, i.scene.history, _rear_to_center(i)),
    "lk": lambda r, i, p: lane_keeping(r, i),
}
#: The metrics that read only the simulated states and the scene's ego (not its map or agents), for the plans of B
#: scenes in one call: ``fn(states (B, G, T, 11), indexes, preset) -> MetricResult`` of ``(B, G)`` arrays, each row
#: what METRICS gives for that scene (for small groups, one call per scene costs several times more).
SCENE_BATCH_METRICS: dict[str, Callable] = {
    "c": lambda s, ix, p: comfort_of_scenes(s, [_rear_to_center(i) for i in ix]),
    "hc": lambda s, ix, p: history_comfort_of_scenes(s, [i.scene.history for i in ix], [_rear_to_center(i) for i in ix]),
}
#: Metrics computed from more than one rollout (see simbench.scoring).
PAIRWISE_METRICS = ("ep", "ec")


def metric(name: str) -> MetricFn:
    """The registered metric ``name``; unknown names list the known ones."""
    try:
        return METRICS[name]
    except KeyError:
        raise ValueError(f"unknown metric {name!r}; known: {', '.join(sorted(METRICS) + list(PAIRWISE_METRICS))}") from None


__all__ = [
    "METRICS",
    "NO_VIOLATION",
    "PAIRWISE_METRICS",
    "SCENE_BATCH_METRICS",
    "MetricResult",
    "comfort",
    "drivable_area_compliance",
    "driving_direction_compliance",
    "extended_comfort",
    "history_comfort",
    "lane_keeping",
    "metric",
    "no_at_fault_collision",
    "raw_progress",
    "time_to_collision",
    "traffic_light_compliance",
]
