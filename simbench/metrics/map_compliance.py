"""DAC, DDC and TLC: staying on the drivable area, with the route's direction, and out of red lights."""

from __future__ import annotations

import numpy as np

from simbench.metrics.base import NO_VIOLATION, MetricResult
from simbench.metrics.rollout import EgoRollout
from simbench.scene.index import SceneIndex

DDC_HORIZON = 10  # steps: the window is t-10 ... t (11 samples, 1 s)
DDC_COMPLIANT = 2.0  # [m] below: 1
DDC_VIOLATION = 6.0  # [m] below: 0.5, else 0


def drivable_area_compliance(rollout: EgoRollout) -> MetricResult:
    """DAC: 0 if at any state a box corner lies in no roadblock, intersection or car park (boundary = outside)."""
    return MetricResult.from_flags(rollout.non_drivable)


def driving_direction_compliance(rollout: EgoRollout, skip_intersections: bool) -> MetricResult:
    """DDC from the largest 1 s sum of box-centre travel while the centre is in no on-route lane.

    v2.2 also skips steps whose centre lies in an intersection (``skip_intersections``).
    """
    travel = np.zeros(rollout.center.shape[:2])
    travel[:, 1:] = np.linalg.norm(np.diff(rollout.center[..., :2], axis=1), axis=-1)
    counted = rollout.oncoming & ~(rollout.center_in_intersection if skip_intersections else False)
    travel = np.where(counted, travel, 0.0)
    cumulative = np.concatenate([np.zeros((len(travel), 1)), np.cumsum(travel, axis=1)], axis=1)
    t = np.arange(travel.shape[1])
    window = cumulative[:, t + 1] - cumulative[:, np.maximum(t - DDC_HORIZON, 0)]  # (G, T)
    worst = window.max(axis=1) if window.shape[1] else np.zeros(len(travel))
    value = np.where(worst < DDC_COMPLIANT, 1.0, np.where(worst < DDC_VIOLATION, 0.5, 0.0))
    first = np.where(value < 1.0, np.argmax(window >= DDC_COMPLIANT, axis=1), NO_VIOLATION)
    return MetricResult(value, first.astype(np.int64))


def traffic_light_compliance(rollout: EgoRollout, index: SceneIndex) -> MetricResult:
    """TLC: 0 if at any state the ego box touches a polygon that is red in that frame (no t = 0 exemption)."""
    t = np.arange(rollout.states.shape[1])
    return MetricResult.from_flags(index.red_light_hits(rollout.center[..., :2], rollout.center[..., 2], t))
