"""DAC, DDC and TLC: staying on the drivable area, with the route's direction, and out of red lights."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from simbench.metrics.base import NO_VIOLATION, MetricResult
from simbench.metrics.rollout import EgoRollout
from simbench.scene.index import SceneIndex

DDC_HORIZON = 10  # steps: the window is t-10 ... t (11 samples, 1 s)
DDC_COMPLIANT = 2.0  # [m] below: 1
DDC_VIOLATION = 6.0  # [m] below: 0.5, else 0
_NONE_SKIPPED = np.zeros((0, 0), np.bool_)  # v1.1's DDC skips no state: no intersection test to pay for


def drivable_area_compliance(rollout: EgoRollout) -> MetricResult:
    """DAC: 0 if at any state a box corner lies in no roadblock, intersection or car park (boundary = outside)."""
    return MetricResult.from_flags(rollout.non_drivable)


def driving_direction_compliance(rollout: EgoRollout, skip_intersections: bool) -> MetricResult:
    """DDC from the largest 1 s sum of box-centre travel while the centre is in no on-route lane.

    v2.2 also skips steps whose centre lies in an intersection (``skip_intersections``).
    """
    skipped = rollout.center_in_intersection if skip_intersections else _NONE_SKIPPED  # read only when skipping
    value, first = _driving_direction(rollout.center, rollout.oncoming, skipped, bool(skip_intersections), DDC_HORIZON,
                                      DDC_COMPLIANT, DDC_VIOLATION)
    return MetricResult(value, first)


@njit(cache=True, error_model="numpy")
def _driving_direction(center, oncoming, in_intersection, skip_intersections, horizon, compliant, violation):
    """Per row: the largest sum of counted step lengths over a window of ``horizon + 1`` states (prefix sums
    over the row, as numpy's cumsum adds them), its value, and the first window reaching ``compliant``."""
    g_count, t_count = center.shape[0], center.shape[1]
    value = np.ones(g_count)
    first = np.full(g_count, NO_VIOLATION, np.int64)
    cumulative = np.zeros(t_count + 1)
    for g in range(g_count):
        for t in range(t_count):
            travel = 0.0
            if t > 0 and oncoming[g, t] and not (skip_intersections and in_intersection[g, t]):
                dx, dy = center[g, t, 0] - center[g, t - 1, 0], center[g, t, 1] - center[g, t - 1, 1]
                travel = math.sqrt(dx * dx + dy * dy)
            cumulative[t + 1] = cumulative[t] + travel
        worst = 0.0
        first_at = -1
        for t in range(t_count):
            window = cumulative[t + 1] - cumulative[max(t - horizon, 0)]
            if t == 0 or window > worst:
                worst = window
            if first_at < 0 and window >= compliant:
                first_at = t
        if t_count == 0:
            worst = 0.0
        if worst < compliant:
            continue
        value[g] = 0.5 if worst < violation else 0.0
        first[g] = first_at
    return value, first


def traffic_light_compliance(rollout: EgoRollout, index: SceneIndex) -> MetricResult:
    """TLC: 0 if at any state the ego box touches a polygon that is red in that frame (no t = 0 exemption)."""
    first = index.first_red_light_slots(rollout.center)
    return MetricResult(np.where(first < 0, 1.0, 0.0), first)
