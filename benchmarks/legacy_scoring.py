"""The scorer's hot paths as they were before the compiled indexes, kept to time the old code path as a baseline.

``legacy_path()`` patches them back in for the duration of a ``with`` block: earcut's triangles without
the Delaunay flips, the numpy point-in-triangle queries, the numpy broad phase and the brute-force
projection. Indexes must be built inside the block too (the triangulation is part of the index).
Results are bit-identical to the current path (``bench_scoring.py`` checks it), only slower.
"""

from __future__ import annotations

import contextlib

import numpy as np
from projection_brute_force import polyline_project_brute_force

import simbench.scene.index as scene_index
import simbench.scene.polygon_index as polygon_index
from simbench.geometry import PolylineIndex
from simbench.scene.polygon_index import PolygonIndex


def _hits(self: PolygonIndex, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(point_index, triangle_index)`` for every point strictly inside a triangle (a point may repeat)."""
    if len(self.cell_triangles) == 0 or len(points) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    with np.errstate(invalid="ignore"):  # NaN points: any integer, then off the grid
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
    inside = np.all((side > 0) | (on_line & ~self.boundary[tri]), axis=1) & (on_line.sum(axis=1) < 2)
    return point[inside], tri[inside]


def contains(self: PolygonIndex, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    point, tri = _hits(self, np.asarray(points, dtype=np.float64).reshape(-1, 2))
    key = np.unique(point * self.num_polygons + self.polygon[tri])
    return key // max(self.num_polygons, 1), key % max(self.num_polygons, 1)


def contains_any(self: PolygonIndex, points: np.ndarray, polygon_mask: np.ndarray | None = None) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    point, tri = _hits(self, points)
    if polygon_mask is not None:
        point = point[polygon_mask[self.polygon[tri]]]
    out = np.zeros(len(points), dtype=bool)
    out[point] = True
    return out


def candidate_pairs(ego_center, ego_heading, ego_half, agent_center, agent_heading, agent_half, agent_valid):
    """The numpy broad phase: slot box, circles, then the separating-axis test on the ego's two axes."""
    ego_radius = float(np.hypot(*ego_half))
    agent_radius = np.hypot(agent_half[:, 0], agent_half[:, 1])
    reach = ego_radius + agent_radius
    lo = ego_center.min(axis=0)
    hi = ego_center.max(axis=0)
    gap = np.maximum(lo[:, None, :] - agent_center, 0.0) + np.maximum(agent_center - hi[:, None, :], 0.0)
    near = agent_valid & (np.einsum("snk,snk->sn", gap, gap) <= reach**2)
    s_idx, n_idx = np.nonzero(near)
    if len(s_idx) == 0:
        empty = np.zeros(0, np.int64)
        return empty, empty, empty
    d = ego_center[:, s_idx, :] - agent_center[s_idx, n_idx][None]
    close = np.einsum("gkc,gkc->gk", d, d) <= reach[n_idx] ** 2
    g_hit, k_hit = np.nonzero(close)
    s_hit, n_hit = s_idx[k_hit], n_idx[k_hit]
    dx = agent_center[s_hit, n_hit] - ego_center[g_hit, s_hit]
    h = ego_heading[g_hit, s_hit]
    c, s = np.cos(h), np.sin(h)
    rel = agent_heading[s_hit, n_hit] - h
    cr, sr = np.abs(np.cos(rel)), np.abs(np.sin(rel))
    a_half, b_half = agent_half[n_hit, 0], agent_half[n_hit, 1]
    along = np.abs(dx[:, 0] * c + dx[:, 1] * s) <= ego_half[0] + a_half * cr + b_half * sr
    across = np.abs(-dx[:, 0] * s + dx[:, 1] * c) <= ego_half[1] + a_half * sr + b_half * cr
    keep = along & across
    g, s, n = g_hit[keep], s_hit[keep], n_hit[keep]
    order = np.lexsort((n, s, g))
    return g[order], s[order], n[order]


def project(self: PolylineIndex, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return polyline_project_brute_force(points, self.polyline)


@contextlib.contextmanager
def legacy_path():
    """Within the block, indexes are built and queried as before the compiled indexes."""
    saved = [
        (polygon_index, "delaunay_flips", polygon_index.delaunay_flips),
        (polygon_index, "_ring_faces", polygon_index._ring_faces),
        (PolygonIndex, "contains", PolygonIndex.contains),
        (PolygonIndex, "contains_any", PolygonIndex.contains_any),
        (PolylineIndex, "project", PolylineIndex.project),
        (scene_index, "candidate_pairs", scene_index.candidate_pairs),
    ]
    polygon_index.delaunay_flips = lambda ring, faces: faces
    polygon_index._ring_faces = polygon_index._ring_faces.__wrapped__  # uncached: the cache holds flipped triangles
    PolygonIndex.contains, PolygonIndex.contains_any = contains, contains_any
    PolylineIndex.project = project
    scene_index.candidate_pairs = candidate_pairs
    try:
        yield
    finally:
        for owner, name, value in saved:
            setattr(owner, name, value)
