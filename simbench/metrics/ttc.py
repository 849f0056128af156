"""TTC: time to collision within bound (NAVSIM's version of nuPlan's metric).

For each state t and offset d in {0, 3, 6, 9} steps (0 ... 0.9 s), the ego box is moved
``speed * d * step`` along its current heading (no rotation) and tested against the agents of frame
t + d. A hit is an infraction when the agent is ahead (< 30 deg from the heading at the rear axle),
or when the ego is in multiple lanes, off the drivable area or with its rear axle in an
intersection and the agent is not behind (> 150 deg). Other hits put the agent on the proposal's
ignore list for the rest of the (t, d) sweep; states with the ego below 5e-3 m/s are skipped.
"""

from __future__ import annotations

import numpy as np

from simbench.metrics.base import MetricResult
from simbench.metrics.collision import (
    AHEAD_ANGLE,
    BEHIND_ANGLE,
    agent_mask,
    relative_angle,
)
from simbench.metrics.contacts import sweep_contacts
from simbench.metrics.rollout import EgoRollout
from simbench.scene.index import SceneIndex
from simbench.states import STEP

OFFSETS = np.arange(0, 10, 3)  # steps: 0, 0.3, 0.6, 0.9 s
STOPPED_SPEED = 5e-3  # [m/s]


def time_to_collision(
    rollout: EgoRollout, index: SceneIndex, truncate: int = 0, drop_initial_overlaps: bool = False
) -> MetricResult:
    """TTC per proposal over states ``0 .. T-1-truncate`` (v1.1: 0; v2.2: 9, its observation ending at 4 s)."""
    g_count, t_count = rollout.states.shape[:2]
    evaluated = max(t_count - truncate, 0)
    times = np.repeat(np.arange(evaluated), len(OFFSETS))  # slot -> state; slots are NAVSIM's visiting order
    offsets = np.tile(OFFSETS, evaluated)
    speed = rollout.speed[:, times]  # (G, S)
    heading = rollout.center[:, times, 2]
    shift = (speed * offsets * STEP)[..., None] * np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    center = rollout.center[:, times, :2] + shift
    g, s, n = index.candidates(center, heading, times + offsets, agent_mask(index, drop_initial_overlaps))
    moving = speed[g, s] >= STOPPED_SPEED  # a stopped ego's hits are skipped, not excused
    g, s, n = g[moving], s[moving], n[moving]
    t = times[s]
    agents = index.scene.agents
    frame = t + offsets[s]
    angle = relative_angle(rollout.states[g, t, :3], agents.center[frame, n])
    ahead, behind = angle < AHEAD_ANGLE, angle > BEHIND_ANGLE
    side = ~ahead & ~behind  # only these need the area tests
    risky_area = rollout.non_drivable[g, t].copy()
    risky_area[side] |= rollout.multiple_lanes_at(g[side], t[side]) | rollout.rear_axle_in_intersection_at(g[side], t[side])
    infraction = ahead | (risky_area & ~behind)
    value, first = sweep_contacts(
        index.boxes, g_count, g, t, n, center[g, s], heading[g, s], index.ego_size,
        agents.center[frame, n], agents.heading[frame, n], index.agent_objects, infraction, np.zeros(len(g)),
    )
    return MetricResult(value, first)
