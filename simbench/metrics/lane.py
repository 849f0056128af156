"""EP's raw progress and LK, both measured on the box centre against the reference centreline."""

from __future__ import annotations

import numpy as np
from numba import njit

from simbench.metrics.base import NO_VIOLATION, MetricResult
from simbench.metrics.rollout import EgoRollout
from simbench.scene.index import SceneIndex

LANE_KEEPING_LIMIT = 0.5  # [m]
LANE_KEEPING_STEPS = 20  # consecutive steps (2 s at 0.1 s)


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
    _, distance = rollout.centerline_projection
    value, first = _lane_keeping(distance, rollout.center_in_intersection, LANE_KEEPING_LIMIT, LANE_KEEPING_STEPS)
    return MetricResult(value, first)


@njit(cache=True, error_model="numpy")
def _lane_keeping(distance, skipped, limit, steps):
    """Per row: the run of off-centre steps since the last on-centre one (skipped steps neither count nor reset);
    the value is 0 from the first step where the run reaches ``steps``, with that step as the first violation."""
    g_count, t_count = distance.shape
    value = np.ones(g_count)
    first = np.full(g_count, NO_VIOLATION, np.int64)
    for g in range(g_count):
        run = 0
        for t in range(t_count):
            if skipped[g, t]:
                pass
            elif distance[g, t] > limit:
                run += 1
            elif distance[g, t] <= limit:
                run = 0
            if run >= steps:
                value[g] = 0.0
                first[g] = t
                break
    return value, first
