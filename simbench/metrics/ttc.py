"""TTC: time to collision within bound (NAVSIM's version of nuPlan's metric).

For each state t and offset d in {0, 3, 6, 9} steps (0 ... 0.9 s), the ego box is moved
``speed * d * step`` along its current heading (no rotation) and tested against the agents of frame
t + d. A hit is an infraction when the agent is ahead (< 30 deg from the heading at the rear axle),
or when the ego is in multiple lanes, off the drivable area or with its rear axle in an
intersection and the agent is not behind (> 150 deg). Other hits put the agent on the proposal's
ignore list for the rest of the (t, d) sweep; states with the ego below 5e-3 m/s are skipped.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numba import njit

from simbench.collision.broadphase import SEPARATION_MARGIN, _candidate_pairs
from simbench.metrics.base import NO_VIOLATION, MetricResult
from simbench.metrics.collision import AHEAD_ANGLE, BEHIND_ANGLE, _relative_angle, agent_mask
from simbench.metrics.contacts import all_touch, area_tests, speculative_probes, sweep_contacts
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
    times, offsets, frames = _slots(max(t_count - truncate, 0))
    agents = index.agent_slots(frames, agent_mask(index, drop_initial_overlaps))
    if g_count * len(times) * len(index.agent_half) == 0:
        return MetricResult(np.ones(g_count), np.full(g_count, NO_VIOLATION, dtype=np.int64))
    length, width = index.ego_size
    args = (rollout.center, rollout.speed, rollout.cos_heading, rollout.sin_heading, rollout.states, rollout.non_drivable,
            times, offsets, frames, STEP, length / 2.0, width / 2.0, agents, index.agent_half, index.scene.agents.center,
            index.agent_cos, index.agent_sin, SEPARATION_MARGIN, STOPPED_SPEED, AHEAD_ANGLE, BEHIND_ANGLE)
    value, first, probes = _speculative(g_count, rollout.corners, index.lanes.query_inputs(),
                                       index.intersections.query_inputs(), *args)
    if all_touch(index, probes):
        return MetricResult(value, first)
    g, t, n, frame, ego_xy, ego_cos, ego_sin, infraction, side = _contacts(*args)

    def side_area_tests(k: np.ndarray) -> np.ndarray:  # asked only for the side contacts FCL confirms
        return rollout.multiple_lanes_at(g[k], t[k]) | rollout.rear_axle_in_intersection_at(g[k], t[k])

    value, first = sweep_contacts(index, g_count, g, t, n, frame, ego_xy, ego_cos, ego_sin, infraction, np.zeros(len(g)), side,
                                  side_area_tests)
    return MetricResult(value, first)


@njit(cache=True, error_model="numpy")
def _speculative(num_proposals, corners, lanes, intersections, *args):
    """:func:`_contacts` and the sweep's speculative walk in one compiled call (:func:`speculative_probes`), the area
    tests of the side contacts asked in the same call once the walk needs them: the value, first step and FCL probes."""
    g, t, n, frame, ego_xy, ego_cos, ego_sin, infraction, side = _contacts(*args)
    zeros = np.zeros(len(g))
    value, first, probes, needs_area_tests = speculative_probes(num_proposals, g, n, t, frame, ego_xy, ego_cos, ego_sin,
                                                                infraction, zeros, side, np.zeros(0, np.bool_))
    if needs_area_tests:
        decided = area_tests(g, t, side, corners, args[4], lanes, intersections, True)  # args[4]: the states
        value, first, probes, _ = speculative_probes(num_proposals, g, n, t, frame, ego_xy, ego_cos, ego_sin, infraction,
                                                     zeros, side, decided)
    return value, first, probes


@njit(cache=True, error_model="numpy")
def _contacts(center, speed, c, s, states, non_drivable, times, offsets, frames, step, ego_hl, ego_hw, agents, agent_half,
              agent_center, agent_cos, agent_sin, margin, stopped_speed, ahead_angle, behind_angle):
    """The shifted ego boxes, their broad-phase candidates and :func:`_classify`'s classification in one compiled call
    (as separate calls, each one's wrapper cost more than its work for small groups). ``agents``: what
    :meth:`SceneIndex.agent_slots` gives for the slots' frames; ``agent_center`` ``(F, N, 2)``, ``agent_cos`` and
    ``agent_sin`` ``(F, N)``: the scene's agents per frame."""
    shifted, _, shifted_speed, cos, sin = _shifted_boxes(center, speed, c, s, times, offsets, step)
    slot_frame, valid, box = agents
    g, slot, n = _candidate_pairs(shifted, cos, sin, ego_hl, ego_hw, agent_center, agent_cos, agent_sin, agent_half, slot_frame,
                                  valid, box, margin)
    return _classify(g, slot, n, shifted_speed, times, frames, shifted, cos, sin, states, non_drivable, agent_center,
                     stopped_speed, ahead_angle, behind_angle)


@njit(cache=True, error_model="numpy")
def _classify(g, s, n, speed, times, frames, center, c_slot, s_slot, states, non_drivable, agent_center, stopped_speed,
              ahead_angle, behind_angle):
    """The candidates (g, slot s, n) with the ego moving (a stopped ego's hits are skipped, not excused), as
    (g, state t, n, agent frame, the ego box's centre, cos and sin); per kept candidate, an infraction by every
    rule but the area tests, and whether it is to the side (neither ahead nor behind: the area tests decide)."""
    count = 0
    keep = np.empty(len(g), np.int64)
    out_t, out_frame = np.empty(len(g), np.int64), np.empty(len(g), np.int64)
    infraction = np.empty(len(g), np.bool_)
    side = np.empty(len(g), np.bool_)
    for k in range(len(g)):
        gk, sk, nk = g[k], s[k], n[k]
        if not speed[gk, sk] >= stopped_speed:
            continue
        t, f = times[sk], frames[sk]
        angle = _relative_angle(states[gk, t, 0], states[gk, t, 1], c_slot[gk, sk], s_slot[gk, sk], agent_center[f, nk, 0],
                                agent_center[f, nk, 1])
        ahead, behind = angle < ahead_angle, angle > behind_angle
        keep[count], out_t[count], out_frame[count] = k, t, f
        infraction[count] = ahead or (non_drivable[gk, t] and not behind)
        side[count] = not ahead and not behind
        count += 1
    keep = keep[:count]
    ego_xy = np.empty((count, 2))
    ego_cos, ego_sin = np.empty(count), np.empty(count)
    for i in range(count):
        gk, sk = g[keep[i]], s[keep[i]]
        ego_xy[i, 0], ego_xy[i, 1] = center[gk, sk, 0], center[gk, sk, 1]
        ego_cos[i], ego_sin[i] = c_slot[gk, sk], s_slot[gk, sk]
    return (g[keep], out_t[:count], n[keep], out_frame[:count], ego_xy, ego_cos, ego_sin, infraction[:count],
            side[:count])


@lru_cache(maxsize=8)
def _slots(evaluated: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per slot (NAVSIM's visiting order: state, then offset): the state, the offset and the agent frame it reads."""
    times = np.repeat(np.arange(evaluated), len(OFFSETS))
    offsets = np.tile(OFFSETS, evaluated)
    out = (times, offsets, times + offsets)
    for a in out:
        a.setflags(write=False)
    return out


@njit(cache=True, error_model="numpy")
def _shifted_boxes(center, speed, c, s, times, offsets, step):
    """Per slot, the box centre moved ``speed * offset * step`` along the heading ``(G, S, 2)``, its heading
    ``(G, S)``, the speed ``(G, S)`` and the heading's cos and sin ``(G, S)``: the numpy formulation's
    operations in its order (bit-identical)."""
    g_count, s_count = center.shape[0], len(times)
    out_center = np.empty((g_count, s_count, 2))
    out_heading = np.empty((g_count, s_count))
    out_speed = np.empty((g_count, s_count))
    out_cos = np.empty((g_count, s_count))
    out_sin = np.empty((g_count, s_count))
    for g in range(g_count):
        for k in range(s_count):
            t = times[k]
            v = speed[g, t]
            distance = v * offsets[k] * step
            out_center[g, k, 0] = center[g, t, 0] + distance * c[g, t]
            out_center[g, k, 1] = center[g, t, 1] + distance * s[g, t]
            out_heading[g, k] = center[g, t, 2]
            out_speed[g, k] = v
            out_cos[g, k], out_sin[g, k] = c[g, t], s[g, t]
    return out_center, out_heading, out_speed, out_cos, out_sin
