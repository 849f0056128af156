"""Vectorised broad phase: which (ego box, agent box) pairs can touch.

Three conservative filters, each a necessary condition for overlap, so no overlapping pair is ever
dropped: (1) per slot, agents whose bounding circle misses the box around every proposal's circle;
(2) bounding circles per pair; (3) the separating-axis test on the ego box's own two axes. What
survives goes to FCL's exact narrow phase.
"""

from __future__ import annotations

import numpy as np


def candidate_pairs(
    ego_center: np.ndarray,
    ego_heading: np.ndarray,
    ego_half: tuple[float, float],
    agent_center: np.ndarray,
    agent_heading: np.ndarray,
    agent_half: np.ndarray,
    agent_valid: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Candidate ``(g, s, n)`` triples.

    ``ego_center`` (G, S, 2) and ``ego_heading`` (G, S) are ego boxes per proposal g and slot s (a
    time step, or a time step and a projection offset); ``agent_center`` (S, N, 2),
    ``agent_heading`` (S, N) and ``agent_valid`` (S, N) are the agents in the frame each slot reads;
    ``agent_half`` (N, 2) holds half lengths and widths; ``ego_half`` the ego's.
    """
    g_count, s_count = ego_heading.shape
    ego_radius = float(np.hypot(*ego_half))
    agent_radius = np.hypot(agent_half[:, 0], agent_half[:, 1])  # (N,)
    reach = ego_radius + agent_radius
    # (1) slot-level box around all proposals' centres.
    lo = ego_center.min(axis=0)  # (S, 2)
    hi = ego_center.max(axis=0)
    gap = np.maximum(lo[:, None, :] - agent_center, 0.0) + np.maximum(agent_center - hi[:, None, :], 0.0)
    near = agent_valid & (np.einsum("snk,snk->sn", gap, gap) <= reach**2)
    s_idx, n_idx = np.nonzero(near)
    if len(s_idx) == 0:
        empty = np.zeros(0, np.int64)
        return empty, empty, empty
    # (2) circles, for every proposal against each surviving (slot, agent).
    d = ego_center[:, s_idx, :] - agent_center[s_idx, n_idx][None]  # (G, K, 2)
    close = np.einsum("gkc,gkc->gk", d, d) <= reach[n_idx] ** 2
    g_hit, k_hit = np.nonzero(close)
    s_hit, n_hit = s_idx[k_hit], n_idx[k_hit]
    # (3) separation along the ego's own axes (two of the four separating axes of two rectangles).
    dx = agent_center[s_hit, n_hit] - ego_center[g_hit, s_hit]
    h = ego_heading[g_hit, s_hit]
    c, s = np.cos(h), np.sin(h)
    rel = agent_heading[s_hit, n_hit] - h
    cr, sr = np.abs(np.cos(rel)), np.abs(np.sin(rel))
    a_half, b_half = agent_half[n_hit, 0], agent_half[n_hit, 1]
    along = np.abs(dx[:, 0] * c + dx[:, 1] * s) <= ego_half[0] + a_half * cr + b_half * sr
    across = np.abs(-dx[:, 0] * s + dx[:, 1] * c) <= ego_half[1] + a_half * sr + b_half * cr
    keep = along & across
    return g_hit[keep], s_hit[keep], n_hit[keep]
