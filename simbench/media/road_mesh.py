"""The road surface as a triangle mesh (trimesh), for replays: every lane and junction polygon, triangulated."""

from __future__ import annotations

import hashlib

import numpy as np
import trimesh

from simbench.scene.polygon_index import triangulate
from simbench.scene.record import MapGeometry

_CACHE: dict[str, trimesh.Trimesh] = {}
_CACHE_SIZE = 16


def road_surface(geometry: MapGeometry) -> trimesh.Trimesh:
    """Lane and area polygons as one mesh at z = 0, world frame [m] (shift it before logging: rerun stores float32).

    Built once per map in a process (a suite's scenarios of one family often share a map): keyed by
    a hash of the polygons.
    """
    key = _map_key(geometry)
    mesh = _CACHE.get(key)
    if mesh is None:
        parts = [triangulate(geometry.lanes.polygons)[0], triangulate(geometry.areas.polygons)[0]]
        triangles = np.concatenate([p for p in parts if len(p)]) if any(len(p) for p in parts) else np.zeros((0, 3, 2))
        vertices = np.zeros((len(triangles) * 3, 3))
        vertices[:, :2] = triangles.reshape(-1, 2)
        mesh = trimesh.Trimesh(vertices, np.arange(len(vertices)).reshape(-1, 3), process=True)  # process merges shared corners
        if len(_CACHE) >= _CACHE_SIZE:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = mesh
    return mesh


def _map_key(geometry: MapGeometry) -> str:
    h = hashlib.sha1()
    for array in (geometry.lanes.polygons.values, geometry.lanes.polygons.offsets, geometry.areas.polygons.values,
                  geometry.areas.polygons.offsets):
        h.update(np.ascontiguousarray(array).tobytes())
    return h.hexdigest()


__all__ = ["road_surface"]
