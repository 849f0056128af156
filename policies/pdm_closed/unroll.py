"""The IDM unroll of all 15 proposals with the leader search, in one compiled loop (see :mod:`.proposals` for the rules).

Every proposal advances in step; at a search step each is matched against the obstacles its path's corridor
holds, nearest first by the distance between the ego's box and the obstacle's polygon. The arithmetic is that of
the numpy formulation, operation by operation (``np.interp``, ``wrap_angle``, ``rear_axle_to_center``,
``box_corners``, ``Polygons.distance_to_rings``, ``idm_step``), so the poses are bit-identical to it
(tests/test_pdm_closed_unroll.py compares them against benchmarks/legacy_pdm_closed.py).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from policies.pdm_closed.obstacles import ring_distance

PROGRESS, SPEED, REAR = 0, 1, 2


@njit(cache=True, inline="always")
def _interp(x, xp, fp, n):
    """``np.interp(x, xp[:n], fp[:n])`` for x inside ``[xp[0], xp[n - 1]]`` (numpy's C loop, its branches included)."""
    lo, hi = 0, n
    while lo < hi:  # the index j with xp[j] <= x < xp[j + 1] (numpy's binary_search_with_guess)
        mid = lo + ((hi - lo) >> 1)
        if x >= xp[mid]:
            lo = mid + 1
        else:
            hi = mid
    j = lo - 1
    if j <= -1:
        return fp[0]
    if j >= n - 1:
        return fp[n - 1]
    if xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    out = slope * (x - xp[j]) + fp[j]
    if math.isnan(out):
        out = slope * (x - xp[j + 1]) + fp[j + 1]
        if math.isnan(out) and fp[j] == fp[j + 1]:
            out = fp[j]
    return out


@njit(cache=True, inline="always")
def _path_pose(out, x, progress, poses, n, min_distance):
    """``PDMPath.interpolate``: the pose at arc length ``x`` (clipped to the path), heading wrapped to [-pi, pi)."""
    d = min(max(x, min_distance), progress[n - 1])
    for k in range(3):
        out[k] = _interp(d, progress, poses[:, k], n)
    w = (out[2] + np.pi) % (2.0 * np.pi) - np.pi
    out[2] = w - 2.0 * np.pi if w >= np.pi else w


@njit(cache=True, inline="always")
def _ego_box(box, x, y, heading, rear_to_center, half_length, half_width):
    """``ego_box``: the corners FL, RL, RR, FR of the box at a rear-axle pose (``rear_axle_to_center``, ``box_corners``)."""
    c, s = math.cos(heading), math.sin(heading)
    cx, cy = x + rear_to_center * c, y + rear_to_center * s
    along = (half_length, -half_length, -half_length, half_length)
    across = (half_width, half_width, -half_width, -half_width)
    for k in range(4):
        box[k, 0] = cx + c * along[k] - s * across[k]
        box[k, 1] = cy + s * along[k] + c * across[k]


@njit(cache=True)
def unroll(progress, path_poses, counts, x0, v0, targets, search, vertices, candidates, obstacle_progress, light, speed,
           heading, shared_row, path_end_leader, rear_to_center, ego_length, ego_width, min_distance, idm):
    """Rear-axle poses ``(P * J, K + 1, 3)``, path-major, of the ``J`` IDM profiles ``targets`` along each of ``P`` paths.

    Paths: ``progress`` ``(P, C)`` and ``path_poses`` ``(P, C, 3)``, padded past ``counts[p]`` vertices; ``x0`` ``(P,)``
    the ego's arc length on each. ``search`` ``(K + 1,)``: the search frame index of each step, -1 where none.
    Obstacles: ``vertices`` ``(F, N, M, 2)`` (padded rings), ``candidates`` ``(P, F, N)`` (in the path's corridor,
    not ignored), ``obstacle_progress`` ``(P, F, N)`` (their centroids' arc lengths), ``light``, ``speed`` [m/s],
    ``heading`` [rad] ``(N,)``. ``idm``: (min gap, headway, max acceleration, deceleration, exponent, 2 sqrt(a b), dt).
    """
    p_count, j_count, k_count = progress.shape[0], targets.shape[0], search.shape[0] - 1
    min_gap, headway, accel, decel, exponent, denominator, dt = idm
    rows = p_count * j_count
    poses = np.zeros((rows, k_count + 1, 3))
    x, v = np.empty(rows), np.empty(rows)
    leader = np.zeros((rows, 3))  # the row of step 0: never filled
    box = np.empty((4, 2))
    for p in range(p_count):
        for j in range(j_count):
            r = p * j_count + j
            x[r], v[r] = x0[p], v0
            _path_pose(poses[r, 0], x[r], progress[p], path_poses[p], counts[p], min_distance)
    for t in range(1, k_count + 1):
        f = search[t]
        if f >= 0:
            for p in range(p_count):
                row = np.zeros(3)
                length = progress[p, counts[p] - 1]
                for j in range(j_count):
                    r = p * j_count + j
                    if not shared_row:
                        row = np.zeros(3)
                    prev = poses[r, t - 1]
                    _ego_box(box, prev[0], prev[1], prev[2], rear_to_center, ego_length / 2.0, ego_width / 2.0)
                    nearest, best = -1, np.inf
                    for o in range(candidates.shape[2]):
                        if candidates[p, f, o] and obstacle_progress[p, f, o] > x[r]:
                            d = ring_distance(vertices[f, o], box)
                            if nearest < 0 or d < best:
                                nearest, best = o, d
                    if nearest >= 0:
                        row[PROGRESS] = x[r] + best
                        if not light[nearest]:
                            row[SPEED] = speed[nearest] * math.cos(heading[nearest] - prev[2])
                    elif path_end_leader:
                        row[PROGRESS], row[REAR] = length, ego_length / 2
                    else:
                        row[PROGRESS], row[SPEED], row[REAR] = np.inf, 0.0, 0.0
                    leader[r, 0], leader[r, 1], leader[r, 2] = row[0], row[1], row[2]
        for p in range(p_count):
            for j in range(j_count):
                r = p * j_count + j
                xr, vr = x[r], v[r]
                s_star = min_gap + vr * headway + vr * (vr - leader[r, SPEED]) / denominator
                gap = max(leader[r, PROGRESS] - xr - leader[r, REAR], min_gap)
                ratio = s_star / gap
                a = accel * (1.0 - (vr / targets[j]) ** exponent - ratio * ratio)
                a = min(max(a, -decel), accel)
                x[r], v[r] = xr + dt * vr, vr + dt * a
                _path_pose(poses[r, t], x[r], progress[p], path_poses[p], counts[p], min_distance)
    return poses
