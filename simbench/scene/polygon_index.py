"""Point-in-polygon membership without shapely: triangulated polygons in a uniform grid (CSR layout).

Each polygon ring is triangulated with earcut, then made Delaunay by edge flips (earcut fans long strips
into slivers that cross every grid cell of the strip; flipping a diagonal of a convex quad keeps the
same vertices and the same union, so the polygon is tiled exactly as before). A point is inside a polygon when it lies strictly
inside one of its triangles, where a triangle edge that is also a polygon edge must be passed
strictly and an internal diagonal may be touched (but not at a vertex, always a polygon vertex). That matches
shapely's ``contains`` (NAVSIM's test): points on the polygon boundary are outside; points on an internal diagonal are inside.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import mapbox_earcut
import numpy as np
from numba import njit

from simbench.scene.record import Ragged
from simbench.util.identity_memo import IdentityMemo

_KEPT = IdentityMemo(4)  # PolygonIndex.kept's: a few maps' lane indexes (as many maps as sumo_map keeps)
NO_RASTER = np.full(1, -1, np.int64)  # the raster before it is built: every cell UNKNOWN
NO_RASTER.setflags(write=False)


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
    #: [queries so far, raster, (all-True mask)]: the raster, once built (:meth:`_raster`), holds per half-size
    #: cell of the same grid the one polygon holding all of it (no other polygon reaches into it), or
    #: HELD_BY_NONE / HELD_BY_SEVERAL where that holds for all of it, else UNKNOWN (an outline crosses it)
    _raster_state: list = field(default_factory=lambda: [0, NO_RASTER], init=False, repr=False, compare=False)
    #: query_inputs' answers per mask (keyed by its id, the mask held so that the id stays its), kept once final
    _inputs_memo: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        # Read-only, as a memory-mapped scene's arrays are: the compiled queries see one array type whichever way the
        # index was made (each type is a compilation of its own).
        for a in (self.triangles, self.boundary, self.edges, self.polygon, self.origin, self.cell_start, self.cell_triangles):
            a.setflags(write=False)

    @staticmethod
    def build(polygons: Ragged, cell: float = 2.0) -> "PolygonIndex":
        if np.isinf(polygons.values).any():  # (a NaN ring gives earcut no triangle: it is skipped, as before)
            row = int(np.searchsorted(polygons.offsets, np.argwhere(np.isinf(polygons.values))[0, 0], side="right") - 1)
            raise ValueError(f"PolygonIndex.build: polygons[{row}]: expected finite vertices, got {polygons[row].tolist()}")
        triangles, boundary, owner = triangulate(polygons)
        edges = _half_planes(triangles)
        if len(triangles) == 0:
            empty = np.zeros(2, np.int64)
            return PolygonIndex(triangles, boundary, edges, owner, len(polygons), np.zeros(2), cell, (1, 1), empty[:2], empty[:0])
        lo, shape, cell_start, cell_triangles = _grid_buckets(triangles, float(cell))
        return PolygonIndex(
            triangles, boundary, edges, owner, len(polygons), lo, float(cell), (int(shape[0]), int(shape[1])), cell_start,
            cell_triangles,
        )

    @staticmethod
    def kept(polygons: Ragged, cell: float = 2.0) -> "PolygonIndex":
        """``build(polygons, cell)``, kept by the identity of ``polygons`` for the last few (see :meth:`if_kept`): for a
        map's own records, which the world indexes to find the lane under a point and the episode's scoring again."""
        return _KEPT.get((polygons,), float(cell), lambda: PolygonIndex.build(polygons, cell))

    @staticmethod
    def if_kept(polygons: Ragged, cell: float = 2.0) -> "PolygonIndex | None":
        """The index :meth:`kept` made of these very ``polygons`` at this ``cell``, or None (nothing is built)."""
        return _KEPT.peek((polygons,), float(cell))

    def contains(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unique ``(point_index, polygon_index)`` pairs with the point strictly inside the polygon.

        ``points`` is ``(P, 2)``; pairs are sorted by point, then polygon.
        """
        points = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 2))
        if len(self.cell_triangles) == 0 or len(points) == 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        return _contains_pairs(points, *self._grid())

    def contains_any(self, points: np.ndarray, polygon_mask: np.ndarray | None = None) -> np.ndarray:
        """Whether each point ``(P, 2)`` is strictly inside any polygon (of those in ``polygon_mask``): ``(P,)`` bool."""
        points = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 2))
        if len(self.cell_triangles) == 0 or len(points) == 0:
            return np.zeros(len(points), dtype=bool)
        mask = self._all_polygons() if polygon_mask is None else np.ascontiguousarray(polygon_mask, dtype=bool)
        return _contains_any(points, mask, self._raster(), *self._grid())

    def straddles(self, quads: np.ndarray) -> np.ndarray:
        """Whether the four points of each quad ``(K, 4, 2)`` lie inside more than one polygon while no polygon
        holds all four (NAVSIM's "in multiple lanes" for box corners): ``(K,)`` bool."""
        quads = np.ascontiguousarray(np.asarray(quads, dtype=np.float64).reshape(-1, 4, 2))
        if len(self.cell_triangles) == 0 or len(quads) == 0:
            return np.zeros(len(quads), dtype=bool)
        return _straddles(quads, self._raster(), *self._grid())

    def query_inputs(self, mask: np.ndarray | None = None) -> tuple:
        """What a compiled caller passes to this index's kernels (:func:`contains_any_compiled`,
        :func:`straddles_compiled`): the polygon mask (all polygons, or ``mask``), the raster (counted as one query, as
        :meth:`contains_any` counts it; never built for an empty index) and the grid. Once the raster is built, the
        answer for each mask is kept: a scored scene asks for the same few several times a call."""
        hit = self._inputs_memo.get(id(mask))
        if hit is not None and hit[0] is mask:
            return hit[1]
        given = mask
        mask = self._all_polygons() if mask is None else np.ascontiguousarray(mask, dtype=bool)
        if mask.flags.writeable:  # read-only, as _all_polygons' is: one argument type for the compiled callers
            mask = mask.view()
            mask.setflags(write=False)
        raster = NO_RASTER if len(self.cell_triangles) == 0 else self._raster()
        inputs = (mask, raster) + self._grid()
        if (raster is not NO_RASTER or len(self.cell_triangles) == 0) and len(self._inputs_memo) < 8:
            self._inputs_memo[id(given)] = (given, inputs)
        return inputs

    @property
    def raster_after(self) -> int:
        """The query on which the raster is built: the ``RASTER_AFTER``-th, later for a grid of more than
        ``RASTER_CELLS_PER_QUERY`` half-size cells a query (a city map's whole-route index: its raster costs 40-70 ns
        a cell, 0.1-0.2 s, and on real networks' narrow lanes saves nothing per point; a closed-loop episode queries
        it a few hundred times)."""
        return max(RASTER_AFTER, 4 * self.shape[0] * self.shape[1] // RASTER_CELLS_PER_QUERY)

    def _raster(self) -> np.ndarray:
        """The raster of cells wholly inside one polygon, built on this index's :attr:`raster_after`-th query (before:
        ``NO_RASTER``, which the queries read as "test the triangles"): an index queried a few times (a scene scored
        once) does not pay for it, one queried thousands of times (a reward service's scene) skips most of its
        triangle tests. Built whole, then published with one assignment: safe under threads."""
        state = self._raster_state
        queries = state[0] = state[0] + 1  # a count two threads race on may miss one: at worst one builds it twice
        if queries == self.raster_after:
            raster = _inside_cells(self)
            raster.setflags(write=False)  # read-only as NO_RASTER is: one array type for the compiled queries
            state[1] = raster
        return state[1]

    def _all_polygons(self) -> np.ndarray:
        """A read-only all-True polygon mask, made once."""
        state = self._raster_state
        if len(state) == 2:
            mask = np.ones(self.num_polygons, bool)
            mask.setflags(write=False)
            state.append(mask)
        return state[2]

    def _grid(self) -> tuple:
        return (self.origin, self.cell, self.shape[0], self.shape[1], self.cell_start, self.cell_triangles, self.triangles,
                self.edges, self.boundary, self.polygon)


@njit(cache=True, inline="always")
def _cell_of(x, y, origin, cell, nx, ny):
    """The grid cell id of a point, or -1 off the grid."""
    ix = np.floor((x - origin[0]) / cell)
    iy = np.floor((y - origin[1]) / cell)
    if not (ix >= 0 and ix < nx and iy >= 0 and iy < ny):  # also NaN
        return -1
    return int(ix) * ny + int(iy)


@njit(cache=True, inline="always")
def _inside(x, y, triangles, edges, boundary, t):
    """Strictly inside triangle ``t``: on the inner side of every edge, where an internal diagonal may be
    touched but not a vertex: every triangle vertex is a polygon vertex (neither earcut nor the flips add
    any), hence on the boundary. A vertex is found on two edge lines, or, where rounding puts it a hair
    off the line of the edge ending there, on the line of the edge starting there (exactly 0 by
    construction) and equal to that vertex."""
    on_lines = 0
    on_edge = -1
    for k in range(3):
        side = edges[t, k, 0] * x + edges[t, k, 1] * y + edges[t, k, 2]
        if side == 0.0:
            if boundary[t, k]:
                return False
            on_lines += 1
            on_edge = k
        elif not side > 0.0:
            return False
    if on_lines == 1:
        for v in (on_edge, (on_edge + 1) % 3):
            if x == triangles[t, v, 0] and y == triangles[t, v, 1]:
                return False
    return on_lines < 2


@njit(cache=True, error_model="numpy")
def _contains_any(points, mask, cell_inside, origin, cell, nx, ny, cell_start, cell_triangles, triangles, edges, boundary,
                  owner):
    out = np.zeros(len(points), np.bool_)
    rastered = len(cell_inside) > 1
    for p in range(len(points)):
        x, y = points[p, 0], points[p, 1]
        if rastered:  # the raster's half-size cells cover the grid exactly: off the one is off the other
            half = _cell_of(x, y, origin, cell / 2.0, 2 * nx, 2 * ny)
            if half < 0:
                continue
            holder = cell_inside[half]
            if holder >= 0:  # inside that polygon only
                out[p] = mask[holder]
                continue
            if holder == HELD_BY_NONE:
                continue
        c = _cell_of(x, y, origin, cell, nx, ny)
        if c < 0:
            continue
        for k in range(cell_start[c], cell_start[c + 1]):
            t = cell_triangles[k]
            if mask[owner[t]] and _inside(x, y, triangles, edges, boundary, t):
                out[p] = True
                break
    return out


@njit(cache=True, error_model="numpy")
def contains_any_compiled(points, inputs):
    """:meth:`PolygonIndex.contains_any` for a compiled caller: ``inputs`` is :meth:`PolygonIndex.query_inputs`."""
    if len(inputs[7]) == 0 or len(points) == 0:  # no triangles
        return np.zeros(len(points), np.bool_)
    return _contains_any(points, *inputs)


@njit(cache=True, error_model="numpy")
def straddles_compiled(quads, inputs):
    """:meth:`PolygonIndex.straddles` for a compiled caller (``inputs``: :meth:`PolygonIndex.query_inputs`)."""
    if len(inputs[7]) == 0 or len(quads) == 0:
        return np.zeros(len(quads), np.bool_)
    return _straddles(quads, *inputs[1:])


@njit(cache=True, error_model="numpy")
def _contains_pairs(points, origin, cell, nx, ny, cell_start, cell_triangles, triangles, edges, boundary, owner):
    point_out = []
    polygon_out = []
    found = np.empty(64, np.int64)
    for p in range(len(points)):
        c = _cell_of(points[p, 0], points[p, 1], origin, cell, nx, ny)
        if c < 0:
            continue
        count = 0
        for k in range(cell_start[c], cell_start[c + 1]):
            t = cell_triangles[k]
            if _inside(points[p, 0], points[p, 1], triangles, edges, boundary, t):
                if count == len(found):
                    grown = np.empty(2 * count, np.int64)
                    grown[:count] = found
                    found = grown
                found[count] = owner[t]
                count += 1
        if count:
            ids = np.unique(found[:count])
            for i in ids:
                point_out.append(p)
                polygon_out.append(i)
    return np.array(point_out, np.int64), np.array(polygon_out, np.int64)


@njit(cache=True, error_model="numpy")
def _straddles(quads, cell_inside, origin, cell, nx, ny, cell_start, cell_triangles, triangles, edges, boundary, owner):
    out = np.zeros(len(quads), np.bool_)
    holders = np.empty(64, np.int64)  # (polygon, corner) pairs of one quad, a polygon once per corner
    corner_of = np.empty(64, np.int64)
    for q in range(len(quads)):
        count = 0
        for corner in range(4):
            x, y = quads[q, corner, 0], quads[q, corner, 1]
            c = _cell_of(x, y, origin, cell, nx, ny)
            if c < 0:
                continue
            sole = UNKNOWN if len(cell_inside) == 1 else cell_inside[_cell_of(x, y, origin, cell / 2.0, 2 * nx, 2 * ny)]
            if sole == HELD_BY_NONE:
                continue
            if sole >= 0:
                if count == len(holders):
                    holders = np.concatenate((holders, np.empty(count, np.int64)))
                    corner_of = np.concatenate((corner_of, np.empty(count, np.int64)))
                holders[count] = sole
                corner_of[count] = corner
                count += 1
                continue
            start = count
            for k in range(cell_start[c], cell_start[c + 1]):
                t = cell_triangles[k]
                if not _inside(x, y, triangles, edges, boundary, t):
                    continue
                known = False
                for j in range(start, count):
                    known = known or holders[j] == owner[t]
                if known:
                    continue
                if count == len(holders):
                    holders = np.concatenate((holders, np.empty(count, np.int64)))
                    corner_of = np.concatenate((corner_of, np.empty(count, np.int64)))
                holders[count] = owner[t]
                corner_of[count] = corner
                count += 1
        distinct = 0
        full = False
        for j in range(count):
            first = True
            corners = 0
            for i in range(count):
                if holders[i] == holders[j]:
                    first = first and i >= j
                    corners += 1
            distinct += first
            full = full or corners == 4
        out[q] = distinct > 1 and not full
    return out


OUTLINE_MARGIN = 1e-6  # [m] an outline edge this close to a cell (far above rounding) counts as in it
RASTER_AFTER = 4  # queries of an index before its raster is built (one scoring call makes 1-3 per index)
RASTER_CELLS_PER_QUERY = 2_000  # half-size cells of a grid per query it waits for (a NAVSIM-sized scene: 4 queries)
# the raster's codes besides a polygon index
UNKNOWN, HELD_BY_SEVERAL, HELD_BY_NONE = -1, -2, -3


def _inside_cells(index: PolygonIndex) -> np.ndarray:
    """The raster of :meth:`PolygonIndex._raster`, on half-size cells (a finer raster than the triangles' grid
    pays for itself: most query points fall in a cell it decides)."""
    nx, ny = 2 * index.shape[0], 2 * index.shape[1]
    out = np.full(nx * ny, HELD_BY_NONE, np.int64)
    _mark_outlines(out, index.triangles, index.boundary, index.origin, index.cell / 2.0, ny, OUTLINE_MARGIN)
    free = np.flatnonzero(out == HELD_BY_NONE)
    coarse = free // ny // 2 * index.shape[1] + free % ny // 2
    free = free[np.diff(index.cell_start)[coarse] > 0]  # a cell no triangle reaches is held by none
    centers = index.origin + (np.column_stack([free // ny, free % ny]) + 0.5) * (index.cell / 2.0)
    out[free] = _holders(np.ascontiguousarray(centers), *index._grid())
    return out


@njit(cache=True, error_model="numpy")
def _mark_outlines(codes, triangles, boundary, origin, cell, ny, margin):
    """Mark UNKNOWN every ``cell``-metre cell (``ny`` per column) that an outline edge touches or comes within
    ``margin`` of. Any other cell is wholly inside or wholly outside each polygon, so the polygons strictly
    holding its centre hold every point of it."""
    for t in range(triangles.shape[0]):
        for k in range(3):
            if not boundary[t, k]:
                continue
            a, b = triangles[t, k], triangles[t, (k + 1) % 3]
            x_lo = int(np.floor((min(a[0], b[0]) - margin - origin[0]) / cell))
            x_hi = int(np.floor((max(a[0], b[0]) + margin - origin[0]) / cell))
            y_lo = int(np.floor((min(a[1], b[1]) - margin - origin[1]) / cell))
            y_hi = int(np.floor((max(a[1], b[1]) + margin - origin[1]) / cell))
            for ix in range(x_lo, x_hi + 1):
                for iy in range(y_lo, y_hi + 1):
                    codes[ix * ny + iy] = UNKNOWN


@njit(cache=True, error_model="numpy")
def _holders(points, origin, cell, nx, ny, cell_start, cell_triangles, triangles, edges, boundary, owner):
    """Per point, the one polygon strictly holding it, or HELD_BY_NONE, or HELD_BY_SEVERAL."""
    out = np.full(len(points), HELD_BY_NONE, np.int64)
    for p in range(len(points)):
        c = _cell_of(points[p, 0], points[p, 1], origin, cell, nx, ny)
        if c < 0:
            continue
        for k in range(cell_start[c], cell_start[c + 1]):
            t = cell_triangles[k]
            if _inside(points[p, 0], points[p, 1], triangles, edges, boundary, t):
                if out[p] == HELD_BY_NONE or out[p] == owner[t]:
                    out[p] = owner[t]
                else:
                    out[p] = HELD_BY_SEVERAL
                    break
    return out


def _half_planes(triangles: np.ndarray) -> np.ndarray:
    """Edge lines ``(F, 3, 3)`` of counter-clockwise triangles: (a, b, c) with a x + b y + c > 0 inside."""
    a = triangles
    b = np.roll(triangles, -1, axis=1)
    d = b - a
    normal_x, normal_y = -d[..., 1], d[..., 0]
    return np.stack([normal_x, normal_y, -(normal_x * a[..., 0] + normal_y * a[..., 1])], axis=-1)


@njit(cache=True, error_model="numpy")
def _grid_buckets(triangles, cell):
    """The grid of ``cell``-metre squares over ``triangles`` ``(F, 3, 2)`` (one cell of margin): its lower-left corner
    ``(2,)``, shape ``(2,)`` and, in CSR layout, the triangles whose bounding box reaches each cell (row-major cells,
    triangles in index order within a cell). A counting sort: the numpy form (a stable argsort of every (triangle,
    cell) pair's cell id, ``np.add.at`` for the counts) was half of a city map's index build."""
    f_count = triangles.shape[0]
    lo = np.empty(2)
    shape = np.empty(2, np.int64)
    for j in range(2):
        low, high = np.inf, -np.inf
        for f in range(f_count):
            for k in range(3):
                low = min(low, triangles[f, k, j])
                high = max(high, triangles[f, k, j])
        lo[j] = low - cell
        shape[j] = np.int64(np.ceil(((high + cell) - lo[j]) / cell)) + 1
    t_lo = np.empty((f_count, 2), np.int64)
    t_hi = np.empty((f_count, 2), np.int64)
    for f in range(f_count):
        for j in range(2):
            low = min(triangles[f, 0, j], triangles[f, 1, j], triangles[f, 2, j])
            high = max(triangles[f, 0, j], triangles[f, 1, j], triangles[f, 2, j])
            t_lo[f, j] = np.int64(np.floor((low - lo[j]) / cell))
            t_hi[f, j] = np.int64(np.floor((high - lo[j]) / cell))
    cell_start = np.zeros(shape[0] * shape[1] + 1, np.int64)
    for f in range(f_count):
        for cx in range(t_lo[f, 0], t_hi[f, 0] + 1):
            for cy in range(t_lo[f, 1], t_hi[f, 1] + 1):
                cell_start[cx * shape[1] + cy + 1] += 1
    for c in range(1, len(cell_start)):
        cell_start[c] += cell_start[c - 1]
    fill = cell_start[:-1].copy()
    cell_triangles = np.empty(cell_start[-1], np.int64)
    for f in range(f_count):
        for cx in range(t_lo[f, 0], t_hi[f, 0] + 1):
            for cy in range(t_lo[f, 1], t_hi[f, 1] + 1):
                c = cx * shape[1] + cy
                cell_triangles[fill[c]] = f
                fill[c] += 1
    return lo, shape, cell_start, cell_triangles


def triangulate(polygons: Ragged) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Triangles ``(F, 3, 2)`` of every ring of ``polygons`` (a closing vertex equal to the first dropped; rings of fewer
    than 3 vertices skipped), which of their edges lie on the outline ``(F, 3)``, and each one's ring ``(F,)``."""
    values = np.ascontiguousarray(polygons.values, dtype=np.float64).reshape(-1, 2)
    starts, ends = polygons.offsets[:-1], polygons.offsets[1:].copy()
    long = np.flatnonzero(ends - starts > 3)
    closed = np.all(values[ends[long] - 1] == values[starts[long]], axis=1)  # NaN never equal, as np.array_equal
    ends[long[closed]] -= 1
    faces, bounds, owners, firsts = [], [], [], []
    data, first_of, end_of = values.tobytes(), starts.tolist(), ends.tolist()  # one bytes copy, sliced per ring
    size = values.itemsize * 2  # bytes a vertex
    for k in np.flatnonzero(ends - starts >= 3).tolist():
        start = first_of[k]
        ring_faces, boundary = _ring_faces(data[start * size : end_of[k] * size])  # the ring's bytes: its key
        if len(ring_faces):
            faces.append(ring_faces)
            bounds.append(boundary)
            owners.append(k)
            firsts.append(start)
    if not faces:
        return np.zeros((0, 3, 2)), np.zeros((0, 3), bool), np.zeros(0, np.int64)
    counts = [len(f) for f in faces]
    vertices = np.concatenate(faces) + np.repeat(np.array(firsts, dtype=np.int64), counts)[:, None]  # ring -> all values
    return values[vertices], np.concatenate(bounds), np.repeat(np.array(owners, dtype=np.int64), counts)


@functools.lru_cache(maxsize=1 << 16)
def _ring_faces(ring_bytes: bytes) -> tuple[np.ndarray, np.ndarray]:
    """The triangles ``(f, 3)`` (vertex indices, counter-clockwise, Delaunay-flipped) of one ring ``(n, 2)`` given as
    bytes, and which of their edges lie on the outline. Kept per process: the scenes of one episode (and the plans
    scored in them) crop the same map's polygons again and again, and triangulating them was most of an index build."""
    ring = np.frombuffer(ring_bytes, dtype=np.float64).reshape(-1, 2).copy()
    n = len(ring)
    faces = np.asarray(mapbox_earcut.triangulate_float64(ring, np.array([n], dtype=np.uint32)), dtype=np.int64)
    faces = faces.reshape(-1, 3)
    if len(faces) == 0:
        return faces, np.zeros((0, 3), bool)
    faces = delaunay_flips(ring, _counter_clockwise(ring, faces))
    boundary = _outline(faces, n)
    faces.flags.writeable = False
    boundary.flags.writeable = False
    return faces, boundary


@njit(cache=True, error_model="numpy")
def _counter_clockwise(ring, faces):
    """``faces`` ``(f, 3)`` of ``ring`` ``(n, 2)`` with each clockwise face's vertices reversed (in place)."""
    for f in range(faces.shape[0]):
        a, b, c = ring[faces[f, 0]], ring[faces[f, 1]], ring[faces[f, 2]]
        if (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]) < 0:  # (b - a) x (c - a)
            first = faces[f, 0]
            faces[f, 0] = faces[f, 2]
            faces[f, 2] = first
    return faces


@njit(cache=True)
def _outline(faces, n):
    """Which edges (vertex k -> k + 1) of ``faces`` ``(f, 3)`` join consecutive vertices of an ``n``-vertex ring."""
    boundary = np.empty(faces.shape, np.bool_)
    for f in range(faces.shape[0]):
        for k in range(3):
            gap = (faces[f, (k + 1) % 3] - faces[f, k]) % n
            boundary[f, k] = gap == 1 or gap == n - 1
    return boundary


@njit(cache=True, inline="always")
def _orient(ax, ay, bx, by, cx, cy):
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@njit(cache=True, error_model="numpy")
def delaunay_flips(points, faces):
    """Lawson's edge flips of a triangulation ``faces`` ``(F, 3)`` (counter-clockwise) of ``points`` ``(n, 2)``
    towards the constrained Delaunay one: an internal edge is flipped when the opposite vertex lies inside
    the circumcircle, and only when its quad is strictly convex (with margins far above rounding), so the
    union of the faces never changes. Boundary edges (one face) are never flipped; the flip count is bounded."""
    f_count = faces.shape[0]
    faces = faces.copy()
    n = points.shape[0]
    # Half-edge (u, v) of face f, slot k: u = faces[f, k], v = faces[f, (k + 1) % 3].
    keys = np.empty(3 * f_count, np.int64)
    for f in range(f_count):
        for k in range(3):
            keys[3 * f + k] = faces[f, k] * n + faces[f, (k + 1) % 3]
    order = np.argsort(keys)
    sorted_keys = keys[order]
    nb = np.full((f_count, 3), -1, np.int64)  # neighbour half-edge index 3 * g + j, or -1 (boundary)
    for f in range(f_count):
        a = points[faces[f, 0]]
        b = points[faces[f, 1]]
        c = points[faces[f, 2]]
        if _orient(a[0], a[1], b[0], b[1], c[0], c[1]) <= 0.0:
            continue  # degenerate: never flipped, never a neighbour
        for k in range(3):
            rev = faces[f, (k + 1) % 3] * n + faces[f, k]
            i = np.searchsorted(sorted_keys, rev)
            if i < len(sorted_keys) and sorted_keys[i] == rev and (i + 1 == len(sorted_keys) or sorted_keys[i + 1] != rev):
                # the matching half-edge is unique; it must belong to a non-degenerate face too
                h = order[i]
                g = h // 3
                pa = points[faces[g, 0]]
                pb = points[faces[g, 1]]
                pc = points[faces[g, 2]]
                if _orient(pa[0], pa[1], pb[0], pb[1], pc[0], pc[1]) > 0.0:
                    nb[f, k] = h
    stack = [0]
    stack.pop()
    for f in range(f_count):
        for k in range(3):
            if nb[f, k] >= 0:
                stack.append(3 * f + k)
    budget = 50 * f_count + 100
    while len(stack) > 0 and budget > 0:
        h = stack.pop()
        f, k = h // 3, h % 3
        o = nb[f, k]
        if o < 0:
            continue
        g, j = o // 3, o % 3
        ia, ib, ic = faces[f, k], faces[f, (k + 1) % 3], faces[f, (k + 2) % 3]
        id_ = faces[g, (j + 2) % 3]
        ax, ay = points[ia, 0], points[ia, 1]
        bx, by = points[ib, 0], points[ib, 1]
        cx, cy = points[ic, 0], points[ic, 1]
        dx, dy = points[id_, 0], points[id_, 1]
        scale = max(abs(ax - dx), abs(ay - dy), abs(bx - dx), abs(by - dy), abs(cx - dx), abs(cy - dy))
        if scale == 0.0:
            continue
        # In-circle test of d against (a, b, c), relative to d.
        adx, ady, bdx, bdy, cdx, cdy = ax - dx, ay - dy, bx - dx, by - dy, cx - dx, cy - dy
        det = ((adx * adx + ady * ady) * (bdx * cdy - cdx * bdy) - (bdx * bdx + bdy * bdy) * (adx * cdy - cdx * ady)
               + (cdx * cdx + cdy * cdy) * (adx * bdy - bdx * ady))
        if det <= 1e-9 * scale ** 4:
            continue
        # The quad a, d, b, c must be strictly convex: new faces (c, a, d) and (d, b, c) CCW with a margin.
        if _orient(cx, cy, ax, ay, dx, dy) <= 1e-9 * scale ** 2 or _orient(dx, dy, bx, by, cx, cy) <= 1e-9 * scale ** 2:
            continue
        budget -= 1
        n_ca = nb[f, (k + 2) % 3]  # outer neighbour of edge c -> a
        n_bc = nb[f, (k + 1) % 3]  # b -> c
        n_ad = nb[g, (j + 1) % 3]  # a -> d
        n_db = nb[g, (j + 2) % 3]  # d -> b
        faces[f, 0], faces[f, 1], faces[f, 2] = ic, ia, id_  # edges: c->a (0), a->d (1), d->c (2)
        faces[g, 0], faces[g, 1], faces[g, 2] = id_, ib, ic  # edges: d->b (0), b->c (1), c->d (2)
        for slot, face, outer in ((0, f, n_ca), (1, f, n_ad), (0, g, n_db), (1, g, n_bc)):
            nb[face, slot] = outer
            if outer >= 0:
                nb[outer // 3, outer % 3] = 3 * face + slot
                stack.append(3 * face + slot)
        nb[f, 2] = 3 * g + 2
        nb[g, 2] = 3 * f + 2
    return faces
