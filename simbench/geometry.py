"""Planar geometry on arrays: angles, frame transforms, oriented boxes and polylines.

Poses are ``(..., 3)`` float64 arrays of (x, y, heading) in metres and radians, heading
counter-clockwise from +x. Every function broadcasts over leading axes.
"""

from __future__ import annotations

import numpy as np


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi) (radians)."""
    wrapped = (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi
    # (a + pi) % 2pi can round up to exactly 2pi for a just below -pi.
    return np.where(wrapped >= np.pi, wrapped - 2.0 * np.pi, wrapped)


def unwrap_angles(angles: np.ndarray, axis: int = -1) -> np.ndarray:
    """Phase-unwrap headings along ``axis`` so that successive steps differ by at most pi."""
    angles = np.asarray(angles, dtype=np.float64)
    if angles.shape[axis] < 2:
        return angles.copy()
    steps = np.round(np.diff(angles, axis=axis) / (2.0 * np.pi))
    adjust = np.concatenate([np.zeros_like(np.take(steps, [0], axis=axis)), np.cumsum(steps, axis=axis)], axis=axis)
    return angles - 2.0 * np.pi * adjust


def to_world(local: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Poses ``(..., 3)`` in the frame of ``origin`` (a pose ``(..., 3)``) expressed in the world frame.

    >>> to_world(np.array([1.0, 0.0, 0.0]), np.array([2.0, 3.0, np.pi / 2])).round(12)
    array([2.        , 4.        , 1.57079633])
    """
    local = np.asarray(local, dtype=np.float64)
    origin = np.asarray(origin, dtype=np.float64)
    c, s = np.cos(origin[..., 2]), np.sin(origin[..., 2])
    out = np.empty(np.broadcast_shapes(local.shape, origin.shape), dtype=np.float64)
    out[..., 0] = origin[..., 0] + c * local[..., 0] - s * local[..., 1]
    out[..., 1] = origin[..., 1] + s * local[..., 0] + c * local[..., 1]
    out[..., 2] = wrap_angle(origin[..., 2] + local[..., 2])
    return out


def to_local(world: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Inverse of :func:`to_world`: world poses ``(..., 3)`` expressed in the frame of ``origin``."""
    world = np.asarray(world, dtype=np.float64)
    origin = np.asarray(origin, dtype=np.float64)
    c, s = np.cos(origin[..., 2]), np.sin(origin[..., 2])
    dx = world[..., 0] - origin[..., 0]
    dy = world[..., 1] - origin[..., 1]
    out = np.empty(np.broadcast_shapes(world.shape, origin.shape), dtype=np.float64)
    out[..., 0] = c * dx + s * dy
    out[..., 1] = -s * dx + c * dy
    out[..., 2] = wrap_angle(world[..., 2] - origin[..., 2])
    return out


def box_corners(center: np.ndarray, heading: np.ndarray, length: np.ndarray, width: np.ndarray) -> np.ndarray:
    """Corners ``(..., 4, 2)`` of oriented boxes, ordered front-left, rear-left, rear-right, front-right.

    ``center`` is ``(..., 2)``; ``heading``, ``length`` and ``width`` broadcast to ``(...)``. The
    order is NAVSIM's, so corners 0 and 3 form the front edge.
    """
    center = np.asarray(center, dtype=np.float64)
    c, s = np.cos(heading), np.sin(heading)
    hl, hw = np.asarray(length) / 2.0, np.asarray(width) / 2.0
    along = np.stack([hl, -hl, -hl, hl], axis=-1)  # (..., 4)
    across = np.stack([hw, hw, -hw, -hw], axis=-1)
    c, s = np.asarray(c)[..., None], np.asarray(s)[..., None]
    x = center[..., 0, None] + c * along - s * across
    y = center[..., 1, None] + s * along + c * across
    return np.stack([x, y], axis=-1)


def segment_hits_box(
    a: np.ndarray, b: np.ndarray, center: np.ndarray, heading: np.ndarray, length: np.ndarray, width: np.ndarray
) -> np.ndarray:
    """Whether segments ``a -> b`` (``(..., 2)``) touch or cross oriented boxes (closed sets), as a bool array.

    Liang-Barsky clipping of the segment against the box in the box's own frame.
    """
    c, s = np.cos(heading), np.sin(heading)
    d_a = np.asarray(a, dtype=np.float64) - center
    d_b = np.asarray(b, dtype=np.float64) - center
    p0 = np.stack([c * d_a[..., 0] + s * d_a[..., 1], -s * d_a[..., 0] + c * d_a[..., 1]], axis=-1)
    p1 = np.stack([c * d_b[..., 0] + s * d_b[..., 1], -s * d_b[..., 0] + c * d_b[..., 1]], axis=-1)
    half = np.stack(np.broadcast_arrays(np.asarray(length) / 2.0, np.asarray(width) / 2.0), axis=-1)
    d = p1 - p0
    t_lo = np.zeros(np.broadcast_shapes(p0.shape[:-1], half.shape[:-1]))
    t_hi = np.ones_like(t_lo)
    hit = np.ones_like(t_lo, dtype=bool)
    for k in range(2):
        dk, pk, hk = d[..., k], p0[..., k], half[..., k]
        moving = dk != 0.0
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = np.where(moving, (-hk - pk) / dk, -np.inf)
            t2 = np.where(moving, (hk - pk) / dk, np.inf)
        t_lo = np.maximum(t_lo, np.minimum(t1, t2))
        t_hi = np.minimum(t_hi, np.maximum(t1, t2))
        hit &= moving | (np.abs(pk) <= hk)
    return hit & (t_lo <= t_hi)


def polyline_project(points: np.ndarray, polyline: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Arc length along ``polyline`` ``(S+1, 2)`` of the nearest point to each of ``points`` ``(..., 2)``, and the distance.

    Returns ``(arc_length, distance)``, each of shape ``(...)``, in metres. Ties go to the first
    segment, as shapely's ``project`` does. A single-vertex polyline projects everything to 0.
    """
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


def polyline_poses(line: np.ndarray, arc: np.ndarray) -> np.ndarray:
    """Poses ``(..., 3)`` at arc lengths ``arc`` [m] along polyline ``line`` ``(P, 2)`` (clipped to its length);
    the heading is that of the segment the pose lies on, unwrapped along the line."""
    seg = np.diff(line, axis=0)
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(seg, axis=1))])
    heading = unwrap_angles(np.arctan2(seg[:, 1], seg[:, 0]))
    a = np.clip(arc, 0.0, cum[-1])
    k = np.clip(np.searchsorted(cum, a, side="right") - 1, 0, len(seg) - 1)
    return np.stack([np.interp(a, cum, line[:, 0]), np.interp(a, cum, line[:, 1]), heading[k]], axis=-1)
