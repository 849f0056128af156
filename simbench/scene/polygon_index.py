"""Point-in-polygon membership without shapely: triangulated polygons in a uniform grid (CSR layout).

Each polygon ring is triangulated with earcut. A point is inside a polygon when it lies strictly
inside one of its triangles, where a triangle edge that is also a polygon edge must be passed
strictly and an internal diagonal may be touched (but not at a vertex). That is exact and matches shapely's ``contains``
(NAVSIM's test): points on the polygon boundary are outside; points on an internal diagonal are inside.
"""

from __future__ import annotations

from dataclasses import dataclass

import mapbox_earcut
import numpy as np

from simbench.scene.record import Ragged


@dataclass(frozen=True, slots=True)
class PolygonIndex:
    """Triangles ``(F, 3, 2)`` of ``num_polygons`` polygons, bucketed in a grid of ``cell``-metre squares."""

    triangles: np.ndarray
    boundary: np.ndarray  # (F, 3) bool: edge k (vertex k -> k+1) lies on the polygon's outline
    edges: np.ndarray  # (F, 3, 3) half-plane (a, b, c) per edge: a x + b y + c > 0 on the inner side
    polygon: np.ndarray  # (F,) int64 owning polygon
    num_polygons: int
    origin: np.ndarray  # (2,) lower-left corner of the grid [m]
    cell: float
    shape: tuple[int, int]
    cell_start: np.ndarray  # (nx * ny + 1,) CSR offsets into cell_triangles
    cell_triangles: np.ndarray

    @staticmethod
    def build(polygons: Ragged, cell: float = 2.0) -> "PolygonIndex":
        triangles, boundary, owner = triangulate(polygons)
        edges = _half_planes(triangles)
        if len(triangles) == 0:
            empty = np.zeros(2, np.int64)
            return PolygonIndex(triangles, boundary, edges, owner, len(polygons), np.zeros(2), cell, (1, 1), empty[:2], empty[:0])
        lo = triangles.min(axis=(0, 1)) - cell
        hi = triangles.max(axis=(0, 1)) + cell
        shape = tuple(int(v) for v in np.ceil((hi - lo) / cell).astype(np.int64) + 1)
        t_lo = np.floor((triangles.min(axis=1) - lo) / cell).astype(np.int64)
        t_hi = np.floor((triangles.max(axis=1) - lo) / cell).astype(np.int64)
        span = t_hi - t_lo + 1
        counts = span[:, 0] * span[:, 1]
        tri = np.repeat(np.arange(len(triangles)), counts)
        local = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
        cx = t_lo[tri, 0] + local // span[tri, 1]
        cy = t_lo[tri, 1] + local % span[tri, 1]
        cell_id = cx * shape[1] + cy
        order = np.argsort(cell_id, kind="stable")
        cell_start = np.zeros(shape[0] * shape[1] + 1, dtype=np.int64)
        np.add.at(cell_start, cell_id + 1, 1)
        return PolygonIndex(
            triangles, boundary, edges, owner, len(polygons), lo, float(cell), shape, np.cumsum(cell_start), tri[order]
        )

    def _hits(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(point_index, triangle_index)`` for every point strictly inside a triangle (a point may repeat)."""
        if len(self.cell_triangles) == 0 or len(points) == 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        ij = np.floor((points - self.origin) / self.cell).astype(np.int64)
        inside_grid = (ij[:, 0] >= 0) & (ij[:, 0] < self.shape[0]) & (ij[:, 1] >= 0) & (ij[:, 1] < self.shape[1])
        cell_id = np.where(inside_grid, ij[:, 0] * self.shape[1] + ij[:, 1], 0)
        start = self.cell_start[cell_id]
        count = np.where(inside_grid, self.cell_start[cell_id + 1] - start, 0)
        point = np.repeat(np.arange(len(points)), count)
        local = np.arange(len(point)) - np.repeat(np.cumsum(count) - count, count)
        tri = self.cell_triangles[start[point] + local]
        e = self.edges[tri]  # (K, 3, 3)
        side = e[..., 0] * points[point, 0, None] + e[..., 1] * points[point, 1, None] + e[..., 2]
        on_line = side == 0
        # On an internal diagonal counts as inside; on two lines means a triangle vertex, which is
        # always a polygon vertex (earcut adds none), hence on the boundary.
        inside = np.all((side > 0) | (on_line & ~self.boundary[tri]), axis=1) & (on_line.sum(axis=1) < 2)
        return point[inside], tri[inside]

    def contains(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unique ``(point_index, polygon_index)`` pairs with the point strictly inside the polygon.

        ``points`` is ``(P, 2)``; pairs are sorted by point, then polygon.
        """
        point, tri = self._hits(np.asarray(points, dtype=np.float64).reshape(-1, 2))
        key = np.unique(point * self.num_polygons + self.polygon[tri])
        return key // max(self.num_polygons, 1), key % max(self.num_polygons, 1)

    def contains_any(self, points: np.ndarray, polygon_mask: np.ndarray | None = None) -> np.ndarray:
        """Whether each point ``(P, 2)`` is strictly inside any polygon (of those in ``polygon_mask``): ``(P,)`` bool."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        point, tri = self._hits(points)
        if polygon_mask is not None:
            point = point[polygon_mask[self.polygon[tri]]]
        out = np.zeros(len(points), dtype=bool)
        out[point] = True
        return out


def _half_planes(triangles: np.ndarray) -> np.ndarray:
    """Edge lines ``(F, 3, 3)`` of counter-clockwise triangles: (a, b, c) with a x + b y + c > 0 inside."""
    a = triangles
    b = np.roll(triangles, -1, axis=1)
    d = b - a
    normal_x, normal_y = -d[..., 1], d[..., 0]
    return np.stack([normal_x, normal_y, -(normal_x * a[..., 0] + normal_y * a[..., 1])], axis=-1)


def triangulate(polygons: Ragged) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    tris, bounds, owners = [], [], []
    for k in range(len(polygons)):
        ring = np.array(polygons[k], dtype=np.float64)  # a writable copy: earcut refuses read-only (memory-mapped) arrays
        if len(ring) > 3 and np.array_equal(ring[0], ring[-1]):
            ring = ring[:-1]
        n = len(ring)
        if n < 3:
            continue
        faces = np.asarray(mapbox_earcut.triangulate_float64(ring, np.array([n], dtype=np.uint32)), dtype=np.int64)
        faces = faces.reshape(-1, 3)
        if len(faces) == 0:
            continue
        corners = ring[faces]  # (f, 3, 2)
        # Orient every triangle counter-clockwise so "inside" is the left of each edge.
        cross = _cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
        flip = cross < 0
        faces[flip] = faces[flip][:, ::-1]
        corners = ring[faces]
        nxt = np.roll(faces, -1, axis=1)
        gap = (nxt - faces) % n
        tris.append(corners)
        bounds.append((gap == 1) | (gap == n - 1))
        owners.append(np.full(len(faces), k, dtype=np.int64))
    if not tris:
        return np.zeros((0, 3, 2)), np.zeros((0, 3), bool), np.zeros(0, np.int64)
    return np.concatenate(tris), np.concatenate(bounds), np.concatenate(owners)


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
