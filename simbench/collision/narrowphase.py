"""FCL's exact narrow phase for oriented boxes and for polygons (as flat triangle meshes).

FCL objects are built once per box size and re-posed for each pair, never rebuilt. FCL objects
cannot be pickled, so a :class:`BoxCollider` lives in the process that uses it; the objects it re-poses, and
the buffers it poses them through, are each thread's own, so that threads scoring one scene at once never
test a pose another thread set.
"""

from __future__ import annotations

import math
import threading

import fcl
import numpy as np
from numba import njit

from simbench.collision.broadphase import SEPARATION_MARGIN

BOX_HEIGHT = 2.0  # [m] all boxes share z, so the 3-D test is the 2-D one


def rotations(heading: np.ndarray) -> np.ndarray:
    """z-rotation matrices ``(..., 3, 3)`` for headings ``(...)``."""
    c, s = np.cos(heading), np.sin(heading)
    r = np.zeros(np.shape(heading) + (3, 3))
    r[..., 0, 0], r[..., 0, 1], r[..., 1, 0], r[..., 1, 1], r[..., 2, 2] = c, -s, s, c, 1.0
    return r


class BoxCollider:
    """Exact overlap tests between pairs of oriented boxes, reusing one FCL object per (role, size) and thread."""

    def __init__(self) -> None:
        self._request = fcl.CollisionRequest()  # read only: shared
        self._local = threading.local()

    @property
    def pose_buffers(self) -> tuple[np.ndarray, np.ndarray]:
        """This thread's rotation (3, 3) and translation (3,) to pose the collider's objects through (FCL copies them in)."""
        try:
            return self._local.buffers
        except AttributeError:
            self._local.buffers = (np.eye(3), np.zeros(3))
            return self._local.buffers

    def _object(self, role: int, length: float, width: float) -> fcl.CollisionObject:
        """This thread's FCL box of ``role`` (0 or 1: the two sides of a pair) and size, made on first use."""
        try:
            objects = self._local.objects
        except AttributeError:
            objects = self._local.objects = {}
        key = (role, length, width)
        obj = objects.get(key)
        if obj is None:
            obj = objects[key] = fcl.CollisionObject(fcl.Box(length, width, BOX_HEIGHT), fcl.Transform())
        return obj

    def overlaps(
        self,
        a_center: np.ndarray,
        a_heading: np.ndarray,
        a_size: np.ndarray,
        b_center: np.ndarray,
        b_heading: np.ndarray,
        b_size: np.ndarray,
    ) -> np.ndarray:
        """Whether box pairs overlap (touching counts), ``(K,)`` bool.

        Centres ``(K, 2)``, headings ``(K,)``, sizes ``(K, 2)`` as (length, width) in metres.
        Consecutive pairs with the same first box reuse its pose (sort pairs by it for speed).
        """
        count = len(a_heading)
        result = np.zeros(count, dtype=bool)
        if count == 0:
            return result
        objects_a, which_a = self.objects_for_sizes(0, a_size)
        objects_b, which_b = self.objects_for_sizes(1, b_size)
        ra, rb = rotations(a_heading), rotations(b_heading)
        ta = np.column_stack([a_center, np.zeros(count)])
        tb = np.column_stack([b_center, np.zeros(count)])
        same_a = np.zeros(count, dtype=bool)
        same_a[1:] = (which_a[1:] == which_a[:-1]) & np.all(ta[1:] == ta[:-1], axis=1) & (a_heading[1:] == a_heading[:-1])
        request = self._request
        for k in range(count):
            oa = objects_a[which_a[k]]
            if not same_a[k]:
                oa.setRotation(ra[k])
                oa.setTranslation(ta[k])
            ob = objects_b[which_b[k]]
            ob.setRotation(rb[k])
            ob.setTranslation(tb[k])
            result[k] = fcl.collide(oa, ob, request, fcl.CollisionResult()) > 0
        return result

    def objects_for_sizes(self, role: int, sizes: np.ndarray) -> tuple[list[fcl.CollisionObject], np.ndarray]:
        """FCL objects for each distinct (length, width) row of ``sizes`` ``(K, 2)``, and each row's object index."""
        unique, inverse = np.unique(np.asarray(sizes, dtype=np.float64), axis=0, return_inverse=True)
        return [self._object(role, float(l), float(w)) for l, w in unique], inverse.reshape(-1)


class PolygonCollider:
    """Exact box-versus-polygon tests; each polygon is a flat FCL triangle mesh at z = 0, built once.

    A compiled separating-axis test first drops the boxes that clear every triangle of the polygon by more
    than ``SEPARATION_MARGIN``; FCL decides the rest.
    """

    def __init__(self, triangles: np.ndarray, owner: np.ndarray, num_polygons: int) -> None:
        self._models: list[fcl.CollisionObject | None] = []
        order = np.argsort(owner, kind="stable")
        self._triangles = np.ascontiguousarray(triangles[order], dtype=np.float64).reshape(-1, 3, 2)
        self._start = np.searchsorted(owner[order], np.arange(num_polygons + 1)).astype(np.int64)
        self.center = np.zeros((num_polygons, 2))
        self.radius = np.zeros(num_polygons)
        for k in range(num_polygons):
            tris = triangles[owner == k]
            if len(tris) == 0:
                self._models.append(None)
                continue
            vertices = np.column_stack([tris.reshape(-1, 2), np.zeros(3 * len(tris))])
            faces = np.arange(len(vertices), dtype=np.int64).reshape(-1, 3)
            model = fcl.BVHModel()
            model.beginModel(len(vertices), len(faces))
            model.addSubModel(vertices, faces)
            model.endModel()
            self._models.append(fcl.CollisionObject(model, fcl.Transform()))
            pts = tris.reshape(-1, 2)
            self.center[k] = (pts.min(axis=0) + pts.max(axis=0)) / 2
            self.radius[k] = np.linalg.norm(pts - self.center[k], axis=1).max()
        self._boxes = BoxCollider()
        self._request = fcl.CollisionRequest()

    def overlaps(
        self, center: np.ndarray, heading: np.ndarray, size: tuple[float, float], polygon: np.ndarray,
        row: np.ndarray | None = None,
    ) -> np.ndarray:
        """Whether boxes ``(K, 2)``/``(K,)`` of one ``size`` touch polygons ``(K,)`` (indices), ``(K,)`` bool.

        ``row`` ``(K,)``, sorted: only each row's first touching pair is looked for; the row's later pairs are
        left False (all a "first violation" needs)."""
        result = np.zeros(len(polygon), dtype=bool)
        if len(polygon) == 0:
            return result
        center = np.ascontiguousarray(center, dtype=np.float64).reshape(-1, 2)
        heading = np.ascontiguousarray(heading, dtype=np.float64).reshape(-1)
        polygon = np.ascontiguousarray(polygon, dtype=np.int64)
        near = _box_may_touch_polygon(
            center, heading, float(size[0]) / 2, float(size[1]) / 2, polygon, self._triangles, self._start, SEPARATION_MARGIN
        )
        return self.touches(center, heading, size, polygon, np.flatnonzero(near), row)

    @property
    def triangle_lists(self) -> tuple[np.ndarray, np.ndarray]:
        """The triangles ``(F, 3, 2)`` sorted by polygon, and each polygon's start in them ``(P + 1,)``."""
        return self._triangles, self._start

    def touches(
        self, center: np.ndarray, heading: np.ndarray, size: tuple[float, float], polygon: np.ndarray,
        survivors: np.ndarray, row: np.ndarray | None = None,
    ) -> np.ndarray:
        """FCL's part of :meth:`overlaps`: of the pairs ``survivors`` (indices into the ``(K,)`` arguments), which
        touch; the rest are left False."""
        result = np.zeros(len(polygon), dtype=bool)
        if len(survivors) == 0:
            return result
        cos, sin = np.cos(heading[survivors]).tolist(), np.sin(heading[survivors]).tolist()  # as rotations() has them
        box = self._boxes._object(0, float(size[0]), float(size[1]))
        rows = None if row is None else row.tolist()
        done = None
        for j, k in enumerate(survivors.tolist()):
            model = self._models[polygon[k]]
            if model is None or (rows is not None and rows[k] == done):
                continue
            result[k] = self._touching(box, model, cos[j], sin[j], center[k, 0], center[k, 1])
            if result[k] and rows is not None:
                done = rows[k]
        return result

    def first_touch_of_rows(self, survivors: np.ndarray, size: tuple[float, float], first: np.ndarray) -> None:
        """For survivors ``(K, 6)`` of a separating-axis filter, rows (row, slot, polygon, box x, box y, box heading)
        sorted by row: set ``first[row]`` to the slot of the row's first pair FCL confirms (the rest of the row is
        not tested). :meth:`touches` for this one layout, with a tenth of its per-call work: TLC meets it on every
        call that passes a red light."""
        cos, sin = np.cos(survivors[:, 5]).tolist(), np.sin(survivors[:, 5]).tolist()  # as rotations() has them
        box = self._boxes._object(0, float(size[0]), float(size[1]))
        models = self._models
        done = -1.0
        for (row, slot, polygon, x, y, _), c, s in zip(survivors.tolist(), cos, sin):
            model = models[int(polygon)]
            if row != done and model is not None and self._touching(box, model, c, s, x, y):
                first[int(row)], done = int(slot), row

    def _touching(self, box: fcl.CollisionObject, model: fcl.CollisionObject, c: float, s: float, x: float, y: float
                  ) -> bool:
        """FCL's answer for ``box`` posed at (x, y) with heading cosine ``c`` and sine ``s`` against ``model``."""
        pose_box(box, *self._boxes.pose_buffers, c, s, x, y)
        return fcl.collide(box, model, self._request, fcl.CollisionResult()) > 0

def pose_box(obj: fcl.CollisionObject, rotation: np.ndarray, translation: np.ndarray, c, s, x, y) -> None:
    """Pose ``obj`` at (x, y) with the z-rotation of cosine ``c`` and sine ``s`` (as ``collision.rotations``
    builds it), through the buffers ``rotation`` (3, 3) and ``translation`` (3,)."""
    rotation[0, 0], rotation[0, 1], rotation[1, 0], rotation[1, 1] = c, -s, s, c
    translation[0], translation[1] = x, y
    obj.setRotation(rotation)
    obj.setTranslation(translation)


@njit(cache=True, error_model="numpy")
def _box_may_touch_polygon(center, heading, half_length, half_width, polygon, triangles, start, margin):
    """Per box k, False when each triangle of ``polygon[k]`` is separated from it by more than ``margin`` along
    one of the five axes (the box's two, the triangle's three edge normals); True otherwise."""
    out = np.zeros(len(polygon), np.bool_)
    for k in range(len(polygon)):
        c, s = math.cos(heading[k]), math.sin(heading[k])
        cx, cy = center[k, 0], center[k, 1]
        for t in range(start[polygon[k]], start[polygon[k] + 1]):
            separated = False
            for axis in range(5):
                if axis == 0:
                    ux, uy, reach = c, s, half_length
                elif axis == 1:
                    ux, uy, reach = -s, c, half_width
                else:
                    a, b = triangles[t, axis - 2], triangles[t, (axis - 1) % 3]
                    ex, ey = b[0] - a[0], b[1] - a[1]
                    norm = math.sqrt(ex * ex + ey * ey)
                    if norm == 0.0:
                        continue
                    ux, uy = -ey / norm, ex / norm
                    reach = half_length * abs(ux * c + uy * s) + half_width * abs(-ux * s + uy * c)
                lo, hi = math.inf, -math.inf
                for v in range(3):
                    p = (triangles[t, v, 0] - cx) * ux + (triangles[t, v, 1] - cy) * uy
                    lo, hi = min(lo, p), max(hi, p)
                if lo > reach + margin or hi < -reach - margin:
                    separated = True
                    break
            if not separated:
                out[k] = True
                break
    return out
