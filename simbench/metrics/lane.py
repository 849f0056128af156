"""EP's raw progress and LK, both measured on the box centre against the reference centreline."""

from __future__ import annotations

import numpy as np

from simbench.metrics.base import MetricResult
from simbench.metrics.rollout import EgoRollout
from simbench.metrics.statewise import LANE_KEEPING_LIMIT, LANE_KEEPING_STEPS
from simbench.metrics.statewise import lane_keeping as _lane_keeping
from simbench.scene.index import SceneIndex

__all__ = ["LANE_KEEPING_LIMIT", "LANE_KEEPING_STEPS", "lane_keeping", "raw_progress"]


def raw_progress(rollout: EgoRollout, index: SceneIndex) -> np.ndarray:
    """Progress [m] along the centreline from the first to the last state (box centre), clipped at 0: (G,)."""
    if "centerline_projection" in rollout._lazy:  # LK projected every state already; a point's projection is its own
        arc = rollout.centerline_projection[0]
    elif "centerline_ends" in rollout._lazy:  # the rollout's build projected the first and last states
        arc = rollout._lazy["centerline_ends"]
    else:
        arc, _ = index.centerline.project(rollout.center[:, [0, -1], :2])
    return np.maximum(arc[:, -1] - arc[:, 0], 0.0)


def lane_keeping(rollout: EgoRollout, index: SceneIndex) -> MetricResult:
    """LK: 0 once the centre stays > 0.5 m off the centreline for 20 consecutive steps.

    Steps with the centre in an intersection are skipped without resetting the count, as NAVSIM does.
    """
    hit = rollout._lazy.get("lk")  # computed in the rollout's build
    if hit is not None:
        return hit
    _, distance = rollout.centerline_projection
    value, first = _lane_keeping(distance, rollout.center_in_intersection, LANE_KEEPING_LIMIT, LANE_KEEPING_STEPS)
    return MetricResult(value, first)
