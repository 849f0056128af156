"""DAC, DDC and TLC: staying on the drivable area, with the route's direction, and out of red lights."""

from __future__ import annotations

import numpy as np

from simbench.metrics.base import MetricResult
from simbench.metrics.rollout import EgoRollout
from simbench.metrics.statewise import DDC_COMPLIANT, DDC_HORIZON, DDC_VIOLATION, driving_direction
from simbench.scene.index import SceneIndex

_NONE_SKIPPED = np.zeros((0, 0), np.bool_)  # v1.1's DDC skips no state: no intersection test to pay for


def drivable_area_compliance(rollout: EgoRollout) -> MetricResult:
    """DAC: 0 if at any state a box corner lies in no roadblock, intersection or car park (boundary = outside)."""
    hit = rollout._lazy.get("dac")  # computed in the rollout's build
    return MetricResult.from_flags(rollout.non_drivable) if hit is None else hit


def driving_direction_compliance(rollout: EgoRollout, skip_intersections: bool) -> MetricResult:
    """DDC from the largest 1 s sum of box-centre travel while the centre is in no on-route lane.

    v2.2 also skips steps whose centre lies in an intersection (``skip_intersections``).
    """
    hit = rollout._lazy.get(("ddc", bool(skip_intersections)))  # computed in the rollout's build
    if hit is not None:
        return hit
    skipped = rollout.center_in_intersection if skip_intersections else _NONE_SKIPPED  # read only when skipping
    value, first = driving_direction(rollout.center, rollout.oncoming, skipped, bool(skip_intersections), DDC_HORIZON,
                                      DDC_COMPLIANT, DDC_VIOLATION)
    return MetricResult(value, first)


def traffic_light_compliance(rollout: EgoRollout, index: SceneIndex) -> MetricResult:
    """TLC: 0 if at any state the ego box touches a polygon that is red in that frame (no t = 0 exemption)."""
    first = index.first_red_light_slots(rollout.center, rollout._lazy.get("red_light_survivors"))
    return MetricResult(np.where(first < 0, 1.0, 0.0), first)
