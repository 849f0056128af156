"""Compiled broad phase: which (ego box, agent box) pairs can touch.

Conservative filters, each a necessary condition for overlap, so no overlapping pair is ever
dropped: (0) agents whose box around all their slots' centres is out of reach of the box around all
the ego's; (1) per slot, agents whose bounding circle misses the box around every proposal's circle;
(2) bounding circles per pair; (3) the separating-axis test on the four axes of the two rectangles,
where a pair is dropped only when an axis separates the boxes by more than ``SEPARATION_MARGIN``
(far above rounding, so every pair FCL could call touching survives). What survives goes to FCL's
exact narrow phase. Compiled with numba: as numpy calls this was the scorer's largest per-call
overhead for small groups.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numba import njit

SEPARATION_MARGIN = 1e-5  # [m] a separating gap below this is left for FCL to decide


def candidate_pairs(
    ego_center: np.ndarray,
    ego_heading: np.ndarray,
    ego_half: tuple[float, float],
    agent_center: np.ndarray,
    agent_heading: np.ndarray,
    agent_half: np.ndarray,
    agent_valid: np.ndarray,
    agent_box: np.ndarray | None = None,
    ego_trig: tuple[np.ndarray, np.ndarray] | None = None,
    agent_trig: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Candidate ``(g, s, n)`` triples, each ``(K,)`` int64, sorted by g, then s, then n.

    ``ego_center`` (G, S, 2) and ``ego_heading`` (G, S) are ego boxes per proposal g and slot s (a
    time step, or a time step and a projection offset); ``agent_center`` (S, N, 2),
    ``agent_heading`` (S, N) and ``agent_valid`` (S, N) are the agents in the frame each slot reads;
    ``agent_half`` (N, 2) holds half lengths and widths; ``ego_half`` the ego's. ``agent_box`` (N, 4): each
    agent's (min x, min y, max x, max y) over its valid slots (:func:`agent_boxes`), computed here if not given.
    ``ego_trig`` (cos, sin) of ``ego_heading`` and ``agent_trig`` of ``agent_heading``, where the caller has them.
    """
    g_count, s_count = np.shape(ego_heading)
    n_count = len(agent_half)
    if g_count * s_count * n_count == 0:
        empty = np.zeros(0, np.int64)
        return empty, empty, empty.copy()
    agent_center = _as(agent_center, np.float64, (s_count, n_count, 2))
    agent_valid = _as(agent_valid, np.bool_, (s_count, n_count))
    if ego_trig is None:
        ego_trig = np.cos(ego_heading), np.sin(ego_heading)
    if agent_trig is None:
        agent_trig = np.cos(agent_heading), np.sin(agent_heading)
    return _candidate_pairs(
        _as(ego_center, np.float64, (g_count, s_count, 2)),
        _as(ego_trig[0], np.float64, (g_count, s_count)),
        _as(ego_trig[1], np.float64, (g_count, s_count)),
        float(ego_half[0]),
        float(ego_half[1]),
        agent_center,
        _as(agent_trig[0], np.float64, (s_count, n_count)),
        _as(agent_trig[1], np.float64, (s_count, n_count)),
        _as(agent_half, np.float64, (n_count, 2)),
        identity_frames(s_count),
        agent_valid,
        agent_boxes(agent_center, agent_valid) if agent_box is None else agent_box,
        SEPARATION_MARGIN,
    )


@functools.lru_cache(maxsize=16)
def identity_frames(count: int) -> np.ndarray:
    """``0 .. count - 1`` (read-only, shared by every call): slot s reads row s (frame s)."""
    frames = np.arange(count)
    frames.setflags(write=False)
    return frames


def _as(a, dtype, shape: tuple[int, ...]) -> np.ndarray:
    """``a`` as a C-contiguous array of ``dtype`` and ``shape``, itself where it already is one: the scorer's
    arrays mostly are, and converting them anyway was most of this wrapper's cost for small groups."""
    if type(a) is np.ndarray and a.dtype == dtype and a.shape == shape and a.flags.c_contiguous:
        return a
    return np.ascontiguousarray(a, dtype=dtype).reshape(shape)


@njit(cache=True, error_model="numpy")
def agent_boxes(agent_center, agent_valid):
    """Per agent, (min x, min y, max x, max y) of its centres ``(S, N, 2)`` over the slots where it is valid
    ``(S, N)``: ``(N, 4)``, (inf, inf, -inf, -inf) for an agent valid in none."""
    n_count = agent_valid.shape[1]
    box = np.empty((n_count, 4))
    box[:, :2], box[:, 2:] = np.inf, -np.inf
    for s in range(agent_valid.shape[0]):
        for n in range(n_count):
            if agent_valid[s, n]:
                x, y = agent_center[s, n, 0], agent_center[s, n, 1]
                box[n, 0], box[n, 1] = min(box[n, 0], x), min(box[n, 1], y)
                box[n, 2], box[n, 3] = max(box[n, 2], x), max(box[n, 3], y)
    return box


@njit(cache=True, error_model="numpy")
def _candidate_pairs(ego_center, ego_cos, ego_sin, ego_hl, ego_hw, agent_center, agent_cos, agent_sin, agent_half, slot_frame,
                     agent_valid, agent_box, margin):
    """The kernel of :func:`candidate_pairs`. Slot s reads the agents' row ``slot_frame[s]`` of ``agent_center``
    ``(F, N, 2)``, ``agent_cos`` and ``agent_sin`` ``(F, N)`` (a scene's own per-frame arrays, so that NC's and TTC's
    slots read the same few kilobytes, not a copy per slot), and ``agent_valid`` ``(S, N)`` per slot."""
    g_count, s_count = ego_cos.shape
    n_count = agent_half.shape[0]
    ego_radius = math.sqrt(ego_hl * ego_hl + ego_hw * ego_hw)
    reach = np.empty(n_count)
    for n in range(n_count):
        reach[n] = ego_radius + math.sqrt(agent_half[n, 0] ** 2 + agent_half[n, 1] ** 2) + margin
    reach2 = reach * reach
    # (0) the agents that come within reach of the box around every ego centre.
    lo_x = hi_x = ego_center[0, 0, 0]
    lo_y = hi_y = ego_center[0, 0, 1]
    for g in range(g_count):
        for s in range(s_count):
            lo_x, hi_x = min(lo_x, ego_center[g, s, 0]), max(hi_x, ego_center[g, s, 0])
            lo_y, hi_y = min(lo_y, ego_center[g, s, 1]), max(hi_y, ego_center[g, s, 1])
    active = np.empty(n_count, np.int64)
    num_active = 0
    for n in range(n_count):
        gx = max(lo_x - agent_box[n, 2], 0.0) + max(agent_box[n, 0] - hi_x, 0.0)
        gy = max(lo_y - agent_box[n, 3], 0.0) + max(agent_box[n, 1] - hi_y, 0.0)
        if gx * gx + gy * gy <= reach[n] * reach[n]:
            active[num_active] = n
            num_active += 1
    # (1) per slot, the agents near the box around all proposals' centres, as CSR lists.
    near_start = np.zeros(s_count + 1, np.int64)
    near = np.empty(s_count * num_active, np.int64)
    count = 0
    for s in range(s_count):
        lo_x = hi_x = ego_center[0, s, 0]
        lo_y = hi_y = ego_center[0, s, 1]
        for g in range(1, g_count):
            lo_x, hi_x = min(lo_x, ego_center[g, s, 0]), max(hi_x, ego_center[g, s, 0])
            lo_y, hi_y = min(lo_y, ego_center[g, s, 1]), max(hi_y, ego_center[g, s, 1])
        f = slot_frame[s]
        for i in range(num_active):
            n = active[i]
            ax, ay = agent_center[f, n, 0], agent_center[f, n, 1]
            gx = max(lo_x - ax, 0.0) + max(ax - hi_x, 0.0)
            gy = max(lo_y - ay, 0.0) + max(ay - hi_y, 0.0)
            # Written always, kept by the count: without the branch (taken about one time in ten, unpredictably)
            # this loop, most of a small group's broad phase, takes about 0.6 of the time.
            near[count] = n
            count += (gx * gx + gy * gy <= reach2[n]) & agent_valid[s, n]
        near_start[s + 1] = count
    out_g, out_s, out_n = [], [], []
    for g in range(g_count):
        for s in range(s_count):
            if near_start[s] == near_start[s + 1]:
                continue
            ex, ey = ego_center[g, s, 0], ego_center[g, s, 1]
            f = slot_frame[s]
            c, sn = ego_cos[g, s], ego_sin[g, s]
            for k in range(near_start[s], near_start[s + 1]):
                n = near[k]
                dx, dy = agent_center[f, n, 0] - ex, agent_center[f, n, 1] - ey
                # (2) bounding circles.
                if dx * dx + dy * dy > reach2[n]:
                    continue
                # (3) separating axes: the ego's two, then the agent's two.
                ca, sa = agent_cos[f, n], agent_sin[f, n]
                a_hl, a_hw = agent_half[n, 0], agent_half[n, 1]
                cr, sr = abs(c * ca + sn * sa), abs(sn * ca - c * sa)  # |cos|, |sin| of the relative heading
                if abs(dx * c + dy * sn) > ego_hl + a_hl * cr + a_hw * sr + margin:
                    continue
                if abs(-dx * sn + dy * c) > ego_hw + a_hl * sr + a_hw * cr + margin:
                    continue
                if abs(dx * ca + dy * sa) > a_hl + ego_hl * cr + ego_hw * sr + margin:
                    continue
                if abs(-dx * sa + dy * ca) > a_hw + ego_hl * sr + ego_hw * cr + margin:
                    continue
                out_g.append(g)
                out_s.append(s)
                out_n.append(n)
    return np.array(out_g, np.int64), np.array(out_s, np.int64), np.array(out_n, np.int64)
