"""NC: no at-fault collision (nuPlan's classification as NAVSIM applies it).

Each ego-agent overlap at a state is classified, in this order: ego stopped (<= 0.05 m/s, not at
fault); agent stopped or static (at fault); agent behind, > 150 deg from the ego heading at the rear
axle (not at fault); the ego's front edge touches the agent (at fault); otherwise lateral, at fault
only while the ego is in multiple lanes or off the drivable area. A not-at-fault contact puts the
agent on the proposal's ignore list for all later states. NC = 0 for an at-fault hit on a vehicle,
pedestrian or bicycle, 0.5 for a static object, the minimum over hits, 1 without.

The classification of all candidates is one compiled kernel (as numpy calls it was most of a small
group's NC time); only lateral contacts that FCL confirms go on to the lane test.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from simbench.collision.broadphase import SEPARATION_MARGIN, _candidate_pairs, identity_frames
from simbench.metrics.base import NO_VIOLATION, MetricResult
from simbench.metrics.contacts import all_touch, area_tests, speculative_probes, sweep_contacts
from simbench.metrics.rollout import EgoRollout
from simbench.scene.index import SceneIndex

STOPPED_SPEED = 5e-2  # [m/s]
BEHIND_ANGLE = np.deg2rad(150.0)
AHEAD_ANGLE = np.deg2rad(30.0)


@njit(cache=True, inline="always", error_model="numpy")  # a coincident centre divides by 0: NaN
def _relative_angle(x, y, c, s, tx, ty):
    """Angle [rad, 0..pi] between the heading (cos ``c``, sin ``s``) of a rear-axle pose at (x, y) and the vector to
    (tx, ty); NaN (never ahead or behind) for a coincident centre."""
    dx, dy = tx - x, ty - y
    cos = (dx * c + dy * s) / math.sqrt(dx * dx + dy * dy)  # NaN for a coincident centre
    return math.acos(min(max(cos, -1.0), 1.0)) if cos == cos else cos


@njit(cache=True, inline="always")
def _segment_hits_box(ax, ay, bx, by, cx, cy, c, s, half_length, half_width):
    """:func:`simbench.geometry.segment_hits_box` for one segment and one box (cos, sin of its heading),
    the same Liang-Barsky operations in the same order."""
    dax, day, dbx, dby = ax - cx, ay - cy, bx - cx, by - cy
    p0 = (c * dax + s * day, -s * dax + c * day)
    p1 = (c * dbx + s * dby, -s * dbx + c * dby)
    half = (half_length, half_width)
    t_lo, t_hi = 0.0, 1.0
    for k in range(2):
        dk, pk, hk = p1[k] - p0[k], p0[k], half[k]
        if dk != 0.0:
            t1, t2 = (-hk - pk) / dk, (hk - pk) / dk
        elif abs(pk) <= hk:
            t1, t2 = -math.inf, math.inf
        else:
            return False
        t_lo = max(t_lo, min(t1, t2))
        t_hi = min(t_hi, max(t1, t2))
    return t_lo <= t_hi


@njit(cache=True, error_model="numpy")
def _classify(g, t, n, speed, states, center, c_ego, s_ego, corners, non_drivable, static, first_speed, agent_center, c_agent,
              s_agent, length, width, stopped_speed, behind_angle):
    """Per candidate: at fault by every rule but the lane test, whether it is lateral (the lane test decides),
    NC's value for an at-fault hit, and the ego box (centre ``(K, 2)``, cos and sin of its heading)."""
    count = len(g)
    at_fault = np.zeros(count, np.bool_)
    lateral = np.zeros(count, np.bool_)
    penalty = np.zeros(count)
    ego_xy = np.empty((count, 2))
    ego_cos, ego_sin = np.empty(count), np.empty(count)
    for k in range(count):
        gk, tk, nk = g[k], t[k], n[k]
        penalty[k] = 0.5 if static[nk] else 0.0
        ego_xy[k, 0], ego_xy[k, 1] = center[gk, tk, 0], center[gk, tk, 1]
        ego_cos[k], ego_sin[k] = c_ego[gk, tk], s_ego[gk, tk]
        if speed[gk, tk] <= stopped_speed:
            continue  # ego stopped: never at fault
        if static[nk] or first_speed[nk] <= stopped_speed:
            at_fault[k] = True
            continue
        angle = _relative_angle(states[gk, tk, 0], states[gk, tk, 1], c_ego[gk, tk], s_ego[gk, tk],
                                agent_center[tk, nk, 0], agent_center[tk, nk, 1])
        if angle > behind_angle:
            continue
        front = _segment_hits_box(corners[gk, tk, 0, 0], corners[gk, tk, 0, 1], corners[gk, tk, 3, 0], corners[gk, tk, 3, 1],
                                  agent_center[tk, nk, 0], agent_center[tk, nk, 1], c_agent[tk, nk], s_agent[tk, nk],
                                  length[nk] / 2.0, width[nk] / 2.0)
        at_fault[k] = front or non_drivable[gk, tk]
        lateral[k] = not front
    return at_fault, lateral, penalty, ego_xy, ego_cos, ego_sin


@njit(cache=True, error_model="numpy")
def _contacts(center, c_ego, s_ego, ego_hl, ego_hw, agents, agent_half, margin, speed, states, corners, non_drivable, static,
              first_speed, agent_center, c_agent, s_agent, length, width, stopped_speed, behind_angle):
    """The broad-phase candidates of the ego boxes (state t reads agent frame t; ``agents``: what
    :meth:`SceneIndex.agent_slots` gives for those frames) and :func:`_classify`'s classification, in one compiled call
    (as separate calls, each one's wrapper cost more than its work for small groups): ``(g, t, n)``, then
    :func:`_classify`'s outputs."""
    slot_frame, valid, box = agents
    g, t, n = _candidate_pairs(center, c_ego, s_ego, ego_hl, ego_hw, agent_center, c_agent, s_agent, agent_half, slot_frame,
                               valid, box, margin)
    at_fault, lateral, penalty, ego_xy, ego_cos, ego_sin = _classify(
        g, t, n, speed, states, center, c_ego, s_ego, corners, non_drivable, static, first_speed, agent_center, c_agent,
        s_agent, length, width, stopped_speed, behind_angle)
    return g, t, n, at_fault, lateral, penalty, ego_xy, ego_cos, ego_sin


def agent_mask(index: SceneIndex, drop_initial_overlaps: bool) -> np.ndarray | None:
    """Agents the observation keeps: all, or (v2.2 log replay) those not overlapping the ego at t0."""
    return index.agents_kept_at_t0 if drop_initial_overlaps else None


def classify_contacts(
    rollout: EgoRollout, index: SceneIndex, g: np.ndarray, t: np.ndarray, n: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """For candidate contacts (proposal g, state t, agent n), each ``(K,)``: whether the ego is at
    fault by the rules above, and NC's value for such a hit (0, or 0.5 for a static object)."""
    at_fault, lateral, penalty, _ = _classified(rollout, index, g, t, n)
    if lateral.any():
        at_fault[lateral] |= rollout.multiple_lanes_at(g[lateral], t[lateral])
    return at_fault, penalty


def _classified(rollout: EgoRollout, index: SceneIndex, g: np.ndarray, t: np.ndarray, n: np.ndarray) -> tuple:
    """At fault by every rule but the lane test, whether the lane test decides (lateral contacts), the penalty,
    and the candidates' ego boxes (centres, cos, sin) for the sweep."""
    agents = index.scene.agents
    at_fault, lateral, penalty, *boxes = _classify(
        g, t, n, rollout.speed, rollout.states, rollout.center, rollout.cos_heading, rollout.sin_heading, rollout.corners,
        rollout.non_drivable, index.agent_static, index.agent_first_speed, agents.center, index.agent_cos, index.agent_sin,
        agents.length, agents.width, STOPPED_SPEED, BEHIND_ANGLE,
    )
    return at_fault, lateral, penalty, boxes


def no_at_fault_collision(rollout: EgoRollout, index: SceneIndex, drop_initial_overlaps: bool = False) -> MetricResult:
    """NC per proposal, over all states of ``rollout`` (state t reads agent frame t). The lane test runs only
    for the lateral contacts FCL confirms and the sweep reaches."""
    g_count, t_count = rollout.states.shape[:2]
    frames = identity_frames(t_count)  # state t reads agent frame t
    agents = index.agent_slots(frames, agent_mask(index, drop_initial_overlaps))
    if g_count * t_count * len(index.agent_half) == 0:
        return MetricResult(np.ones(g_count), np.full(g_count, NO_VIOLATION, dtype=np.int64))
    length, width = index.ego_size
    scene_agents = index.scene.agents
    args = (rollout.center, rollout.cos_heading, rollout.sin_heading, length / 2.0, width / 2.0, agents, index.agent_half,
            SEPARATION_MARGIN, rollout.speed, rollout.states, rollout.corners, rollout.non_drivable, index.agent_static,
            index.agent_first_speed, scene_agents.center, index.agent_cos, index.agent_sin, scene_agents.length,
            scene_agents.width, STOPPED_SPEED, BEHIND_ANGLE)
    lanes = index.lanes.query_inputs()
    value, first, probes = _speculative(g_count, lanes, *args)
    if all_touch(index, probes):
        return MetricResult(value, first)
    g, t, n, at_fault, lateral, penalty, ego_xy, ego_cos, ego_sin = _contacts(*args)
    value, first = sweep_contacts(index, g_count, g, t, n, t, ego_xy, ego_cos, ego_sin, at_fault, penalty, lateral,
                                  lambda k: rollout.multiple_lanes_at(g[k], t[k]))
    return MetricResult(value, first)


@njit(cache=True, error_model="numpy")
def _speculative(num_proposals, lanes, *args):
    """:func:`_contacts` and the sweep's speculative walk in one compiled call (:func:`speculative_probes`), the lane
    test of the lateral contacts asked in the same call once the walk needs it: the value, first step and FCL probes."""
    g, t, n, at_fault, lateral, penalty, ego_xy, ego_cos, ego_sin = _contacts(*args)
    value, first, probes, needs_lane_test = speculative_probes(num_proposals, g, n, t, t, ego_xy, ego_cos, ego_sin, at_fault,
                                                               penalty, lateral, np.zeros(0, np.bool_))
    if needs_lane_test:
        decided = area_tests(g, t, lateral, args[10], args[9], lanes, lanes, False)  # the corners and the states
        value, first, probes, _ = speculative_probes(num_proposals, g, n, t, t, ego_xy, ego_cos, ego_sin, at_fault, penalty,
                                                     lateral, decided)
    return value, first, probes
