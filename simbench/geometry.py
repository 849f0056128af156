"""Planar geometry on arrays: angles, frame transforms, oriented boxes and polylines.

Poses are ``(..., 3)`` float64 arrays of (x, y, heading) in metres and radians, heading
counter-clockwise from +x. Every function broadcasts over leading axes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit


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
    To project onto one polyline many times, build its :class:`PolylineIndex` once. A small query (at most
    ``BRUTE_FORCE_PAIRS`` point-segment pairs) is answered by brute force: building an index costs more than
    that, and both give the same answer bit for bit (the same arithmetic per pair, ties to the first segment).

    >>> arc, dist = polyline_project(np.array([[1.0, 1.0], [3.0, -0.5]]), np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]]))
    >>> arc.tolist(), dist.tolist()
    ([1.0, 2.0], [1.0, 1.118033988749895])
    """
    points = np.asarray(points, dtype=np.float64)
    line = np.ascontiguousarray(polyline, dtype=np.float64)
    if points.shape[-1:] != (2,) or line.ndim != 2 or line.shape[1] != 2 or len(line) < 2:
        return PolylineIndex.build(polyline).project(points)  # its checks, errors and the single-vertex case
    if (points.size // 2) * (len(line) - 1) > BRUTE_FORCE_PAIRS:
        return PolylineIndex.build(line).project(points)
    seg = np.diff(line, axis=0)
    cum = np.concatenate([[0.0], np.cumsum(np.sqrt(np.sum(seg**2, axis=-1)))])
    arc, dist = _project_all(np.ascontiguousarray(points.reshape(-1, 2)), line, cum)
    return arc.reshape(points.shape[:-1]), dist.reshape(points.shape[:-1])


BRUTE_FORCE_PAIRS = 20_000  # below this many point-segment pairs, polyline_project needs no index


def polyline_project_rows(point: np.ndarray, values: np.ndarray, offsets: np.ndarray, rows: np.ndarray
                          ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`polyline_project` of one ``point`` ``(2,)`` onto each of several polylines, rows ``rows`` ``(K,)`` of a
    CSR layout (``values`` ``(V, 2)``, ``offsets`` ``(R + 1,)``; each row at least two vertices): ``(K,)`` arc
    lengths and distances, bit for bit what one call per row gives, in one compiled call (the same arithmetic: the
    arc lengths summed as numpy's cumsum sums them)."""
    return _project_rows(float(point[0]), float(point[1]), np.ascontiguousarray(values, dtype=np.float64),
                         np.ascontiguousarray(offsets, dtype=np.int64), np.ascontiguousarray(rows, dtype=np.int64))


@njit(cache=True, error_model="numpy")
def _project_rows(px, py, values, offsets, rows):
    arc, dist = np.empty(len(rows)), np.empty(len(rows))
    for k in range(len(rows)):
        line = values[offsets[rows[k]]:offsets[rows[k] + 1]]
        cum = np.empty(len(line))
        cum[0] = 0.0
        for i in range(len(line) - 1):
            dx, dy = line[i + 1, 0] - line[i, 0], line[i + 1, 1] - line[i, 1]
            cum[i + 1] = cum[i] + np.sqrt(dx * dx + dy * dy)
        best, best_d2, best_u = _scan_all(px, py, line)
        arc[k], dist[k] = _arc_and_distance(line, cum, best, best_d2, best_u)
    return arc, dist


@njit(cache=True, error_model="numpy")
def _project_all(points, line, cum):
    """:func:`_project` examining every segment: the first of the nearest (numpy's argmin over the pairs)."""
    arc = np.empty(len(points))
    dist = np.empty(len(points))
    for p in range(len(points)):
        best, best_d2, best_u = _scan_all(points[p, 0], points[p, 1], line)
        arc[p], dist[p] = _arc_and_distance(line, cum, best, best_d2, best_u)
    return arc, dist


@njit(cache=True, inline="always")
def _scan_all(px, py, line):
    """(segment, squared distance, parameter) of the nearest segment to p over all of them: numpy's argmin (the
    first NaN, else the first minimum)."""
    best, best_d2, best_u = -1, np.inf, 0.0
    for i in range(len(line) - 1):
        d2, u = _pair(px, py, line, i)
        if np.isnan(d2):
            return i, d2, u
        if best < 0 or d2 < best_d2:
            best, best_d2, best_u = i, d2, u
    return best, best_d2, best_u


@njit(cache=True, inline="always")
def _arc_and_distance(line, cum, best, best_d2, best_u):
    dx, dy = line[best + 1, 0] - line[best, 0], line[best + 1, 1] - line[best, 1]
    return cum[best] + best_u * np.sqrt(dx * dx + dy * dy), np.sqrt(best_d2)


@dataclass(frozen=True, slots=True)
class PolylineIndex:
    """A polyline ``(S+1, 2)`` with its segments bucketed in a uniform grid of ``cell``-metre squares (CSR
    layout), so that projecting a point examines only the segments near it.

    :meth:`project` gives exactly what the brute force over every (point, segment) pair gives: the same
    per-pair arithmetic, and it stops growing the searched square of cells only once every segment
    outside it is provably farther than the best one found (with a margin far above rounding), so every
    segment that could tie is examined and ties still go to the first.
    """

    polyline: np.ndarray
    cum: np.ndarray  # (S+1,) arc length at each vertex [m]
    origin: np.ndarray  # (2,) lower-left corner of the grid [m]
    cell: float
    shape: tuple[int, int]
    cell_start: np.ndarray  # (nx * ny + 1,) CSR offsets into cell_segments
    cell_segments: np.ndarray

    @staticmethod
    def build(polyline: np.ndarray, cell: float | None = None) -> "PolylineIndex":
        """Index ``polyline`` ``(P, 2)``; ``cell`` defaults to four median segment lengths, at least 1/512 of the extent."""
        line = np.ascontiguousarray(polyline, dtype=np.float64)
        if line.ndim != 2 or line.shape[1] != 2 or len(line) == 0:
            raise ValueError(f"polyline: expected points of shape (P>=1, 2), got {line.shape}")
        seg_len = np.sqrt(np.sum(np.diff(line, axis=0) ** 2, axis=-1))
        cum = np.concatenate([[0.0], np.cumsum(seg_len)])
        lo, hi = line.min(axis=0), line.max(axis=0)
        extent = float(np.max(hi - lo))
        if cell is None:
            cell = max(4.0 * float(np.median(seg_len)) if len(seg_len) else 1.0, extent / 512.0, 1e-6)
        shape = tuple(int(v) for v in np.floor((hi - lo) / cell).astype(np.int64) + 1)
        cell_start, cell_segments = _bucket_segments(line, lo, float(cell), shape[0], shape[1])
        line = line.view()
        for a in (line, cum, lo, cell_start, cell_segments):  # read-only, whatever the source: one type for the kernels
            a.setflags(write=False)
        return PolylineIndex(line, cum, lo, float(cell), shape, cell_start, cell_segments)

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(arc_length, distance)`` [m] of ``points`` ``(..., 2)``, each ``(...)``, as :func:`polyline_project`."""
        points = np.asarray(points, dtype=np.float64)
        if points.shape[-1:] != (2,):
            raise ValueError(f"points: expected shape (..., 2), got {points.shape}")
        if len(self.polyline) < 2:
            return np.zeros(points.shape[:-1]), np.linalg.norm(points - self.polyline[0], axis=-1)
        flat = np.ascontiguousarray(points.reshape(-1, 2))
        nx, ny = self.shape
        arc, dist = _project(flat, self.polyline, self.cum, self.origin, self.cell, nx, ny, self.cell_start, self.cell_segments)
        return arc.reshape(points.shape[:-1]), dist.reshape(points.shape[:-1])


@njit(cache=True, error_model="numpy")
def _bucket_segments(line, origin, cell, nx, ny):
    """CSR lists of the segments whose bounding box touches each cell (cell id = ix * ny + iy)."""
    s_count = len(line) - 1
    lo = np.empty((s_count, 2), np.int64)
    hi = np.empty((s_count, 2), np.int64)
    counts = np.zeros(nx * ny + 1, np.int64)
    for i in range(s_count):
        for k in range(2):
            a = (min(line[i, k], line[i + 1, k]) - origin[k]) / cell
            b = (max(line[i, k], line[i + 1, k]) - origin[k]) / cell
            lo[i, k] = max(int(np.floor(a)) - 1 if a - np.floor(a) < 1e-9 else int(np.floor(a)), 0)
            hi[i, k] = min(int(np.floor(b)) + 1 if np.ceil(b) - b < 1e-9 else int(np.floor(b)), (nx, ny)[k] - 1)
        for ix in range(lo[i, 0], hi[i, 0] + 1):
            for iy in range(lo[i, 1], hi[i, 1] + 1):
                counts[ix * ny + iy + 1] += 1
    start = np.cumsum(counts)
    fill = start[:-1].copy()
    segments = np.empty(start[-1], np.int64)
    for i in range(s_count):
        for ix in range(lo[i, 0], hi[i, 0] + 1):
            for iy in range(lo[i, 1], hi[i, 1] + 1):
                segments[fill[ix * ny + iy]] = i
                fill[ix * ny + iy] += 1
    return start, segments


@njit(cache=True, inline="always")
def _pair(px, py, line, i):
    """(squared distance, clipped parameter u) of point p to segment i: the brute force's arithmetic, step by step."""
    sx, sy = line[i, 0], line[i, 1]
    dx, dy = line[i + 1, 0] - sx, line[i + 1, 1] - sy
    len2 = dx * dx + dy * dy
    u = ((px - sx) * dx + (py - sy) * dy) / len2 if len2 > 0 else 0.0
    u = min(max(u, 0.0), 1.0)
    ex = px - (sx + u * dx)
    ey = py - (sy + u * dy)
    return ex * ex + ey * ey, u


@njit(cache=True, error_model="numpy")
def _scan_cell(px, py, line, cell_start, cell_segments, c, best, best_d2, best_u):
    for k in range(cell_start[c], cell_start[c + 1]):
        i = cell_segments[k]
        d2, u = _pair(px, py, line, i)
        if best < 0 or d2 < best_d2 or (d2 == best_d2 and i < best):
            best, best_d2, best_u = i, d2, u
    return best, best_d2, best_u


@njit(cache=True, error_model="numpy")
def _project(points, line, cum, origin, cell, nx, ny, cell_start, cell_segments):
    n = len(points)
    arc = np.empty(n)
    dist = np.empty(n)
    for p in range(n):
        px, py = points[p, 0], points[p, 1]
        best, best_d2, best_u = -1, np.inf, 0.0
        if np.isfinite(px) and np.isfinite(py):
            cx = int(min(max(np.floor((px - origin[0]) / cell), -1e9), 1e9))
            cy = int(min(max(np.floor((py - origin[1]) / cell), -1e9), 1e9))
            r = 0
            while True:  # examine the ring of cells at Chebyshev distance r from (cx, cy)
                y0, y1 = max(cy - r, 0), min(cy + r, ny - 1)
                for ix in range(max(cx - r, 0), min(cx + r, nx - 1) + 1):
                    if ix == cx - r or ix == cx + r:
                        for iy in range(y0, y1 + 1):
                            best, best_d2, best_u = _scan_cell(px, py, line, cell_start, cell_segments, ix * ny + iy,
                                                               best, best_d2, best_u)
                    else:
                        for iy in (cy - r, cy + r):
                            if 0 <= iy < ny:
                                best, best_d2, best_u = _scan_cell(px, py, line, cell_start, cell_segments, ix * ny + iy,
                                                                   best, best_d2, best_u)
                if cx - r <= 0 and cy - r <= 0 and cx + r >= nx - 1 and cy + r >= ny - 1:
                    break  # every cell examined
                # Every segment not examined yet lies outside the square of cells cx +- r, cy +- r.
                gap = min(px - (origin[0] + (cx - r) * cell), origin[0] + (cx + r + 1) * cell - px,
                          py - (origin[1] + (cy - r) * cell), origin[1] + (cy + r + 1) * cell - py)
                if best >= 0 and np.sqrt(best_d2) * (1.0 + 1e-9) + 1e-6 < gap:
                    break
                r += 1
        else:  # NaN or inf: every segment, as numpy's argmin would
            best, best_d2, best_u = _scan_all(px, py, line)
        arc[p], dist[p] = _arc_and_distance(line, cum, best, best_d2, best_u)
    return arc, dist


def distinct_points(points: np.ndarray) -> np.ndarray:
    """``points`` ``(P, 2)`` as float64 without the repeats of the point before (a zero-length segment has no
    direction)."""
    p = np.asarray(points, dtype=np.float64)
    keep = np.ones(len(p), bool)
    keep[1:] = np.any(np.diff(p, axis=0) != 0, axis=1)
    return p[keep]


def join_polylines(pieces: list[np.ndarray]) -> np.ndarray:
    """Polylines ``(P_k, 2)`` that follow one another, each starting where the one before ends, as one ``(C, 2)``:
    each piece after the first without its first point, then no point within 1 um of the one before."""
    points = np.concatenate([p if n == 0 else p[1:] for n, p in enumerate(pieces)])
    keep = np.ones(len(points), bool)
    keep[1:] = np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-6
    return points[keep]


def polyline_poses(line: np.ndarray, arc: np.ndarray) -> np.ndarray:
    """Poses ``(..., 3)`` at arc lengths ``arc`` [m] along polyline ``line`` ``(P, 2)`` (clipped to its length);
    the heading is that of the segment the pose lies on, unwrapped along the line."""
    seg = np.diff(line, axis=0)
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(seg, axis=1))])
    heading = unwrap_angles(np.arctan2(seg[:, 1], seg[:, 0]))
    a = np.clip(arc, 0.0, cum[-1])
    k = np.clip(np.searchsorted(cum, a, side="right") - 1, 0, len(seg) - 1)
    return np.stack([np.interp(a, cum, line[:, 0]), np.interp(a, cum, line[:, 1]), heading[k]], axis=-1)


def waypoint_headings(xy: np.ndarray, min_step: float = 0.05) -> np.ndarray:
    """Headings ``(..., K)`` [rad] of waypoints ``(..., K, 2)`` that follow the origin (the rear axle at t0, heading
    0, ego frame): the direction of each step from the previous waypoint, the first from the origin. A step shorter
    than ``min_step`` [m] keeps the previous heading (0 before the first long step), so a standing or creeping plan
    does not turn on its positions' rounding. For plans given as positions only (WAM-Flow's output)."""
    xy = np.asarray(xy, dtype=np.float64)
    step = np.diff(xy, axis=-2, prepend=np.zeros(xy.shape[:-2] + (1, 2)))
    heading = np.arctan2(step[..., 1], step[..., 0])
    k = np.arange(xy.shape[-2])
    last = np.maximum.accumulate(np.where(np.hypot(step[..., 0], step[..., 1]) >= min_step, k, -1), axis=-1)
    return np.where(last >= 0, np.take_along_axis(heading, np.maximum(last, 0), axis=-1), 0.0)

