"""NC: no at-fault collision (nuPlan's classification as NAVSIM applies it).

Each ego-agent overlap at a state is classified, in this order: ego stopped (<= 0.05 m/s, not at
fault); agent stopped or static (at fault); agent behind, > 150 deg from the ego heading at the rear
axle (not at fault); the ego's front edge touches the agent (at fault); otherwise lateral, at fault
only while the ego is in multiple lanes or off the drivable area. A not-at-fault contact puts the
agent on the proposal's ignore list for all later states. NC = 0 for an at-fault hit on a vehicle,
pedestrian or bicycle, 0.5 for a static object, the minimum over hits, 1 without.
"""

from __future__ import annotations

import numpy as np

from simbench.geometry import segment_hits_box
from simbench.metrics.base import NO_VIOLATION, MetricResult
from simbench.metrics.contacts import sweep_contacts
from simbench.metrics.rollout import EgoRollout
from simbench.scene.index import SceneIndex
from simbench.scene.record import AgentType

STOPPED_SPEED = 5e-2  # [m/s]
BEHIND_ANGLE = np.deg2rad(150.0)
AHEAD_ANGLE = np.deg2rad(30.0)


def relative_angle(rear_axle: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Angle [rad, 0..pi] between the heading of rear-axle poses ``(K, 3)`` and the vector to ``target`` ``(K, 2)``."""
    d = target - rear_axle[:, :2]
    norm = np.linalg.norm(d, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = (d[:, 0] * np.cos(rear_axle[:, 2]) + d[:, 1] * np.sin(rear_axle[:, 2])) / norm
    return np.arccos(np.clip(cos, -1.0, 1.0))  # NaN (never ahead or behind) for a coincident centre


def agent_mask(index: SceneIndex, drop_initial_overlaps: bool) -> np.ndarray | None:
    """Agents the observation keeps: all, or (v2.2 log replay) those not overlapping the ego at t0."""
    return ~index.initial_overlap if drop_initial_overlaps else None


def classify_contacts(
    rollout: EgoRollout, index: SceneIndex, g: np.ndarray, t: np.ndarray, n: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """For candidate contacts (proposal g, state t, agent n), each ``(K,)``: whether the ego is at
    fault by the rules above, and NC's value for such a hit (0, or 0.5 for a static object)."""
    agents = index.scene.agents
    static = agents.kind[n] == AgentType.STATIC
    ego_stopped = rollout.speed[g, t] <= STOPPED_SPEED
    track_stopped = static | (index.agent_first_speed[n] <= STOPPED_SPEED)
    behind = relative_angle(rollout.states[g, t, :3], agents.center[t, n]) > BEHIND_ANGLE
    corners = rollout.corners[g, t]
    front = segment_hits_box(
        corners[:, 0], corners[:, 3], agents.center[t, n], agents.heading[t, n], agents.length[n], agents.width[n]
    )
    lateral = ~ego_stopped & ~track_stopped & ~behind & ~front  # only these need the lane test
    lateral_at_fault = rollout.non_drivable[g, t].copy()
    lateral_at_fault[lateral] |= rollout.multiple_lanes_at(g[lateral], t[lateral])
    at_fault = ~ego_stopped & (track_stopped | (~behind & (front | lateral_at_fault)))
    return at_fault, np.where(static, 0.5, 0.0)


def no_at_fault_collision(rollout: EgoRollout, index: SceneIndex, drop_initial_overlaps: bool = False) -> MetricResult:
    """NC per proposal, over all states of ``rollout`` (state t reads agent frame t)."""
    g_count, t_count = rollout.states.shape[:2]
    center, heading = rollout.center[..., :2], rollout.center[..., 2]
    g, t, n = index.candidates(center, heading, np.arange(t_count), agent_mask(index, drop_initial_overlaps))
    if len(g) == 0:
        return MetricResult(np.ones(g_count), np.full(g_count, NO_VIOLATION, dtype=np.int64))
    agents = index.scene.agents
    at_fault, penalty = classify_contacts(rollout, index, g, t, n)
    value, first = sweep_contacts(
        index.boxes,
        g_count,
        g,
        t,
        n,
        center[g, t],
        heading[g, t],
        index.ego_size,
        agents.center[t, n],
        agents.heading[t, n],
        index.agent_objects,
        at_fault,
        penalty,
    )
    return MetricResult(value, first)
