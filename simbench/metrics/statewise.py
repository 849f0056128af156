"""The per-state metrics' kernels over arrays: DAC, DDC and LK, each a pass over one rollout's per-state flags.

Kept apart from the metric functions (:mod:`~simbench.metrics.map_compliance`, :mod:`~simbench.metrics.lane`) so
that :meth:`~simbench.metrics.rollout.EgoRollout.build` can run them inside its own compiled call, on the flags it
has just computed (as separate calls, each one's wrapper costs more than its work for small groups).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from simbench.metrics.base import NO_VIOLATION, _first_flags  # noqa: F401  (DAC's kernel, for EgoRollout.build)

DDC_HORIZON = 10  # steps: the window is t-10 ... t (11 samples, 1 s)
DDC_COMPLIANT = 2.0  # [m] below: 1
DDC_VIOLATION = 6.0  # [m] below: 0.5, else 0
LANE_KEEPING_LIMIT = 0.5  # [m]
LANE_KEEPING_STEPS = 20  # consecutive steps (2 s at 0.1 s)


@njit(cache=True, error_model="numpy")
def driving_direction(center, oncoming, in_intersection, skip_intersections, horizon, compliant, violation):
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


@njit(cache=True, error_model="numpy")
def lane_keeping(distance, skipped, limit, steps):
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
