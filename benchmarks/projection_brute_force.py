"""The projection simbench used before its PolylineIndex: brute force over every (point, segment) pair.

Kept for comparison (``bench_scoring.py`` times the scorer with it as the baseline); it is the
reference ``tests/test_projection.py`` checks the index against, bit for bit.
"""

from __future__ import annotations

import numpy as np


def polyline_project_brute_force(points: np.ndarray, polyline: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Arc length [m] along ``polyline`` ``(S+1, 2)`` of the nearest point to each of ``points`` ``(..., 2)``, and the
    distance [m]; ties go to the first segment."""
    points = np.asarray(points, dtype=np.float64)
    polyline = np.asarray(polyline, dtype=np.float64)
    if len(polyline) < 2:
        dist = np.linalg.norm(points - polyline[0], axis=-1)
        return np.zeros(points.shape[:-1]), dist
    start, seg = polyline[:-1], np.diff(polyline, axis=0)  # (S, 2)
    seg_len2 = np.einsum("sk,sk->s", seg, seg)
    seg_len = np.sqrt(seg_len2)
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    rel = points[..., None, :] - start  # (..., S, 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(seg_len2 > 0, np.einsum("...sk,sk->...s", rel, seg) / seg_len2, 0.0)
    u = np.clip(u, 0.0, 1.0)
    nearest = start + u[..., None] * seg
    dist2 = np.sum((points[..., None, :] - nearest) ** 2, axis=-1)
    best = np.argmin(dist2, axis=-1)
    u_best = np.take_along_axis(u, best[..., None], axis=-1)[..., 0]
    arc = cum[best] + u_best * seg_len[best]
    dist = np.sqrt(np.take_along_axis(dist2, best[..., None], axis=-1)[..., 0])
    return arc, dist
