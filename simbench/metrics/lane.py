"""EP's raw progress and LK, both measured on the box centre against the reference centreline."""

from __future__ import annotations

import numpy as np

from simbench.geometry import polyline_project
from simbench.metrics.base import MetricResult
from simbench.metrics.rollout import EgoRollout
from simbench.scene.index import SceneIndex

LANE_KEEPING_LIMIT = 0.5  # [m]
LANE_KEEPING_STEPS = 20  # consecutive steps (2 s at 0.1 s)


def raw_progress(rollout: EgoRollout, index: SceneIndex) -> np.ndarray:
    """Progress [m] along the centreline from the first to the last state (box centre), clipped at 0: (G,)."""
    ends = rollout.center[:, [0, -1], :2]
    arc, _ = polyline_project(ends, index.scene.map.centerline)
    return np.maximum(arc[:, 1] - arc[:, 0], 0.0)


def lane_keeping(rollout: EgoRollout, index: SceneIndex) -> MetricResult:
    """LK: 0 once the centre stays > 0.5 m off the centreline for 20 consecutive steps.

    Steps with the centre in an intersection are skipped without resetting the count, as NAVSIM does.
    """
    _, distance = polyline_project(rollout.center[..., :2], index.scene.map.centerline)
    skipped = rollout.center_in_intersection
    off = (distance > LANE_KEEPING_LIMIT) & ~skipped
    reset = (distance <= LANE_KEEPING_LIMIT) & ~skipped
    count = np.cumsum(off, axis=1)
    t = np.arange(off.shape[1])
    last_reset = np.maximum.accumulate(np.where(reset, t, -1), axis=1)
    count_at_reset = np.where(last_reset >= 0, np.take_along_axis(count, np.maximum(last_reset, 0), axis=1), 0)
    run = count - count_at_reset
    return MetricResult.from_flags(run >= LANE_KEEPING_STEPS)
