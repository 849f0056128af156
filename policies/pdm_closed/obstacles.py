"""What PDM-Closed's leader search measures: polygons against its driving corridor and against the ego's box.

NAVSIM does this with shapely (``PDMOccupancyMap.intersects`` with the corridor, ``Polygon.distance`` to the ego
box, ``LineString.project`` of each centroid). simbench has no shapely (its drivable-area and collision code is
numpy and python-fcl), and FCL's distance queries need meshes for the non-convex red-light polygons, so this is
exact segment geometry in numpy: every polygon's edges against every edge of the other shape at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from policies.pdm_closed.path import drop_collinear

_EPS = 1e-12


def _point_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points ``p`` to segments ``a``-``b`` (all ``(..., 2)``, broadcast)."""
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, axis=-1) / np.maximum(np.sum(ab * ab, axis=-1), _EPS), 0.0, 1.0)
    return np.linalg.norm(a + t[..., None] * ab - p, axis=-1)


def _orientation(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    return (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0])


def segment_distance(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray) -> np.ndarray:
    """Distance between segments ``a0``-``a1`` and ``b0``-``b1`` (``(..., 2)``, broadcast): 0 where they cross."""
    ends = [_point_segment(a0, b0, b1), _point_segment(a1, b0, b1), _point_segment(b0, a0, a1), _point_segment(b1, a0, a1)]
    d = np.minimum.reduce(ends)
    a_splits_b = _orientation(a0, a1, b0) * _orientation(a0, a1, b1) < 0
    crossing = a_splits_b & (_orientation(b0, b1, a0) * _orientation(b0, b1, a1) < 0)
    return np.where(crossing, 0.0, d)


@dataclass(frozen=True, slots=True)
class Polygons:
    """N polygons padded to M vertices: ``vertices`` ``(N, M, 2)`` (rings, not closed), ``mask`` ``(N, M)`` real vertices.

    A padded slot repeats the ring's first vertex, so every edge k -> k+1 of a row is an edge of its ring or a
    zero-length one at the first vertex, which changes no distance and no crossing count.
    """

    vertices: np.ndarray
    mask: np.ndarray

    @classmethod
    def from_rings(cls, rings: list[np.ndarray]) -> Polygons:
        m = max((len(r) for r in rings), default=1)
        vertices = np.zeros((len(rings), m, 2))
        mask = np.zeros((len(rings), m), bool)
        for i, ring in enumerate(rings):
            ring = np.asarray(ring, dtype=np.float64)
            vertices[i, : len(ring)] = ring
            vertices[i, len(ring) :] = ring[0]
            mask[i, : len(ring)] = True
        return cls(vertices, mask)

    def __len__(self) -> int:
        return len(self.vertices)

    def edges(self) -> tuple[np.ndarray, np.ndarray]:
        """Edge starts and ends ``(N, M, 2)``: vertex k to k+1, the last back to the first."""
        return self.vertices, np.roll(self.vertices, -1, axis=1)

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Whether each polygon holds each of ``points`` ``(P, 2)`` strictly inside (even-odd rule): ``(N, P)``."""
        a, b = self.edges()
        a, b = a[:, None], b[:, None]  # (N, 1, M, 2)
        p = np.asarray(points, dtype=np.float64)[None, :, None]  # (1, P, 1, 2)
        straddles = (a[..., 1] > p[..., 1]) != (b[..., 1] > p[..., 1])
        with np.errstate(divide="ignore", invalid="ignore"):
            x = a[..., 0] + (p[..., 1] - a[..., 1]) * (b[..., 0] - a[..., 0]) / (b[..., 1] - a[..., 1])
        return np.sum(straddles & (p[..., 0] < x), axis=-1) % 2 == 1

    def distance_to_segments(self, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
        """Least distance ``(N,)`` from each polygon's outline to segments ``starts``-``ends`` ``(S, 2)``."""
        if len(self) == 0:
            return np.zeros(0)
        a, b = self.edges()
        d = segment_distance(a[:, :, None], b[:, :, None], np.asarray(starts)[None, None], np.asarray(ends)[None, None])
        return d.reshape(len(self), -1).min(axis=1)

    def distance_to_ring(self, ring: np.ndarray) -> np.ndarray:
        """Distance ``(N,)`` from each polygon to the polygon ``ring`` ``(K, 2)``: 0 where they overlap or one holds the other."""
        return self.distance_to_rings(np.asarray(ring, dtype=np.float64)[None])[:, 0]

    def distance_to_rings(self, rings: np.ndarray) -> np.ndarray:
        """Distances ``(N, R)`` from each polygon to each of the polygons ``rings`` ``(R, K, 2)`` (0 where they meet)."""
        rings = np.asarray(rings, dtype=np.float64)
        if len(self) == 0:
            return np.zeros((0, len(rings)))
        a, b = self.edges()
        c, d = rings, np.roll(rings, -1, axis=1)
        dist = segment_distance(a[:, :, None, None], b[:, :, None, None], c[None, None], d[None, None])  # (N, M, R, K)
        dist = dist.min(axis=(1, 3))
        inside = self.contains(rings[:, 0]) | Polygons(rings, np.ones(rings.shape[:2], bool)).contains(self.vertices[:, 0]).T
        return np.where(inside, 0.0, dist)

    def distance_to_polyline(self, line: np.ndarray) -> np.ndarray:
        """Distance ``(N,)`` from each polygon to the polyline ``line`` ``(L, 2)``: 0 where the line enters it."""
        line = np.asarray(line, dtype=np.float64)
        d = self.distance_to_segments(line[:-1], line[1:])
        return np.where(self.contains(line[:1])[:, 0], 0.0, d)

    def centroids(self) -> np.ndarray:
        """Area centroids ``(N, 2)`` (shapely's ``centroid``); the vertex mean for a ring without area."""
        a, b = self.edges()
        cross = a[..., 0] * b[..., 1] - b[..., 0] * a[..., 1]  # padded edges contribute 0
        area = cross.sum(axis=1) / 2.0
        with np.errstate(divide="ignore", invalid="ignore"):
            c = np.stack([((a[..., k] + b[..., k]) * cross).sum(axis=1) for k in (0, 1)], axis=1) / (6.0 * area[:, None])
        mean = (self.vertices * self.mask[..., None]).sum(axis=1) / self.mask.sum(axis=1, keepdims=True)
        return np.where(np.abs(area)[:, None] > _EPS, c, mean)


def corridor_hits(polygons: Polygons, line: np.ndarray, half_width: float) -> np.ndarray:
    """Which polygons intersect the corridor: ``line`` ``(L, 2)`` buffered by ``half_width`` with square caps
    (shapely's ``buffer(half_width, cap_style=square)``: the round buffer plus a square beyond each end)."""
    line = drop_collinear(np.asarray(line, dtype=np.float64))
    caps = []
    for end, before in ((line[0], line[1]), (line[-1], line[-2])):
        direction = (end - before) / max(np.linalg.norm(end - before), _EPS)
        normal = np.array([-direction[1], direction[0]]) * half_width
        outward = direction * half_width
        caps.append([end + normal, end - normal, end - normal + outward, end + normal + outward])
    return _corridor_hits(np.ascontiguousarray(polygons.vertices), polygons.mask, np.ascontiguousarray(line), np.array(caps),
                          float(half_width))


@njit(cache=True)
def _corridor_hits(vertices, mask, line, caps, half_width):
    """:func:`corridor_hits` over padded rings ``(N, M, 2)``: the numpy formulation's arithmetic, polygon by polygon."""
    n_count, m_count = vertices.shape[0], vertices.shape[1]
    hit = np.zeros(n_count, np.bool_)
    lo_x, lo_y = line[:, 0].min() - 2 * half_width, line[:, 1].min() - 2 * half_width
    hi_x, hi_y = line[:, 0].max() + 2 * half_width, line[:, 1].max() + 2 * half_width
    for n in range(n_count):
        box_lo_x = box_lo_y = np.inf
        box_hi_x = box_hi_y = -np.inf
        for m in range(m_count):
            if mask[n, m]:
                box_lo_x, box_lo_y = min(box_lo_x, vertices[n, m, 0]), min(box_lo_y, vertices[n, m, 1])
                box_hi_x, box_hi_y = max(box_hi_x, vertices[n, m, 0]), max(box_hi_y, vertices[n, m, 1])
        if not (box_hi_x >= lo_x and box_lo_x <= hi_x and box_hi_y >= lo_y and box_lo_y <= hi_y):
            continue  # only polygons near the corridor's bounding box can reach it
        ring = vertices[n]
        d = np.inf
        for i in range(m_count):
            for k in range(len(line) - 1):
                e = segment_distance_2d(ring[i, 0], ring[i, 1], ring[(i + 1) % m_count, 0], ring[(i + 1) % m_count, 1],
                                        line[k, 0], line[k, 1], line[k + 1, 0], line[k + 1, 1])
                d = min(d, e)
        if ring_contains(ring, line[0, 0], line[0, 1]):
            d = 0.0
        hit[n] = d <= half_width or ring_distance(ring, caps[0]) == 0.0 or ring_distance(ring, caps[1]) == 0.0
    return hit


@njit(cache=True, inline="always")
def _point_segment_2d(px, py, ax, ay, bx, by):
    abx, aby = bx - ax, by - ay
    t = ((px - ax) * abx + (py - ay) * aby) / max(abx * abx + aby * aby, _EPS)
    t = min(max(t, 0.0), 1.0)
    dx, dy = ax + t * abx - px, ay + t * aby - py
    return math.sqrt(dx * dx + dy * dy)


@njit(cache=True, inline="always")
def _orientation_2d(ax, ay, bx, by, cx, cy):
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@njit(cache=True, inline="always")
def segment_distance_2d(a0x, a0y, a1x, a1y, b0x, b0y, b1x, b1y):
    """:func:`segment_distance` for one pair of segments, with its arithmetic (compiled code calls this)."""
    d = min(min(_point_segment_2d(a0x, a0y, b0x, b0y, b1x, b1y), _point_segment_2d(a1x, a1y, b0x, b0y, b1x, b1y)),
            min(_point_segment_2d(b0x, b0y, a0x, a0y, a1x, a1y), _point_segment_2d(b1x, b1y, a0x, a0y, a1x, a1y)))
    a_splits_b = _orientation_2d(a0x, a0y, a1x, a1y, b0x, b0y) * _orientation_2d(a0x, a0y, a1x, a1y, b1x, b1y) < 0
    if a_splits_b and _orientation_2d(b0x, b0y, b1x, b1y, a0x, a0y) * _orientation_2d(b0x, b0y, b1x, b1y, a1x, a1y) < 0:
        return 0.0
    return d


@njit(cache=True, inline="always")
def ring_contains(ring, px, py):
    """Whether ``ring`` ``(M, 2)`` (padded or not) holds the point strictly inside: :meth:`Polygons.contains` for one."""
    m = ring.shape[0]
    inside = False
    for k in range(m):
        ax, ay = ring[k, 0], ring[k, 1]
        bx, by = ring[(k + 1) % m, 0], ring[(k + 1) % m, 1]
        if (ay > py) != (by > py):
            if px < ax + (py - ay) * (bx - ax) / (by - ay):
                inside = not inside
    return inside


@njit(cache=True)
def ring_distance(ring, other):
    """:meth:`Polygons.distance_to_rings` for one polygon ``(M, 2)`` (padded) and one ring ``(K, 2)``: 0 where they meet."""
    m, k_count = ring.shape[0], other.shape[0]
    best = np.inf
    for i in range(m):
        a0x, a0y, a1x, a1y = ring[i, 0], ring[i, 1], ring[(i + 1) % m, 0], ring[(i + 1) % m, 1]
        for k in range(k_count):
            b0x, b0y = other[k, 0], other[k, 1]
            b1x, b1y = other[(k + 1) % k_count, 0], other[(k + 1) % k_count, 1]
            d = segment_distance_2d(a0x, a0y, a1x, a1y, b0x, b0y, b1x, b1y)
            if d < best:
                best = d
    if ring_contains(ring, other[0, 0], other[0, 1]) or ring_contains(other, ring[0, 0], ring[0, 1]):
        return 0.0
    return best
