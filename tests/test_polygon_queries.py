"""The compiled point-in-polygon queries on Delaunay-flipped triangles against the numpy queries on earcut's
triangles (the code they replaced, kept in benchmarks/legacy_scoring.py), on scenes shaped like real ones."""

from __future__ import annotations

import functools
import sys
from pathlib import Path

import numpy as np
import pytest

import simbench.scene.polygon_index as polygon_index
from simbench.scene.polygon_index import PolygonIndex, triangulate
from simbench.scene.record import Ragged

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import legacy_scoring  # noqa: E402
from scenes import curved_scene  # noqa: E402


@functools.cache
def _indexes(which: str) -> tuple[PolygonIndex, PolygonIndex, Ragged]:
    scene = curved_scene()
    rings = scene.map.lanes.polygons if which == "lanes" else scene.map.areas.polygons
    new = PolygonIndex.build(rings)
    with legacy_scoring.legacy_path():
        old = PolygonIndex.build(rings)
    return new, old, rings


def _points(rings: Ragged, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Points anywhere and near the outlines but on no vertex, and (second) the polygons' vertices."""
    rng = np.random.default_rng(seed)
    vertices = rings.values
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    anywhere = np.vstack([
        rng.uniform(lo, hi, (20_000, 2)),
        vertices[rng.integers(0, len(vertices), 3_000)] + rng.normal(0, 0.3, (3_000, 2)),
        ((vertices + np.roll(vertices, -1, axis=0)) / 2)[:2_000],  # on (most) edges, give or take rounding
    ])
    exact_vertex = np.isin(anywhere.view(np.complex128).ravel(), vertices.view(np.complex128).ravel())
    return anywhere[~exact_vertex], vertices


@pytest.mark.parametrize("which", ["lanes", "areas"])
def test_compiled_queries_match_the_numpy_ones(which):
    new, old, rings = _indexes(which)
    points, vertices = _points(rings)
    # The same answers as the numpy queries, on the flipped triangles and on earcut's own.
    for reference in (new, old):
        got, want = new.contains(points), legacy_scoring.contains(reference, points)
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
        mask = np.arange(new.num_polygons) % 3 == 0
        assert np.array_equal(new.contains_any(points), legacy_scoring.contains_any(reference, points))
        assert np.array_equal(new.contains_any(points, mask), legacy_scoring.contains_any(reference, points, mask))
    assert len(np.unique(new.contains(points)[0])) > 1000
    # A vertex is on its polygon's boundary, so outside it, also where rounding puts it a hair off an edge's
    # line (the numpy queries called a few of them inside, on either triangulation).
    owner = np.repeat(np.arange(len(rings)), np.diff(rings.offsets))
    point, polygon = new.contains(vertices)
    assert not np.any(owner[point] == polygon)


def test_flipped_triangles_are_small_and_tile_each_polygon():
    new, old, rings = _indexes("lanes")
    extent = lambda t: (t.max(axis=1) - t.min(axis=1)).max(axis=1)  # noqa: E731
    assert np.median(extent(old.triangles)) > 10.0 and extent(new.triangles).max() < 4.0  # earcut's fans vs strips
    area = lambda t: 0.5 * np.abs(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]))  # noqa: E731
    for k in range(0, len(rings), 7):
        np.testing.assert_allclose(area(new.triangles[new.polygon == k]).sum(), area(old.triangles[old.polygon == k]).sum(),
                                   rtol=1e-12)
    tris, boundary, owner = triangulate(rings)
    assert boundary.sum() == sum(len(rings[k]) for k in range(len(rings)))  # every outline edge, once


def test_non_finite_and_off_grid_points_are_outside():
    new, old, _ = _indexes("areas")
    points = np.array([[np.nan, 0.0], [0.0, np.inf], [-np.inf, -np.inf], [1e9, 1e9], [0.0, 0.0]])
    assert new.contains_any(points)[:4].tolist() == [False] * 4
    assert np.array_equal(new.contains_any(points), legacy_scoring.contains_any(old, points))
    assert new.contains(points[:4])[0].tolist() == []


@pytest.mark.parametrize("which", ["lanes", "areas"])
def test_queries_answer_alike_before_and_after_the_raster_is_filled_in(which):
    _, _, rings = _indexes(which)
    index = PolygonIndex.build(rings)
    points, _ = _points(rings, seed=2)
    quads = points[: len(points) // 4 * 4].reshape(-1, 4, 2)
    mask = np.arange(index.num_polygons) % 2 == 0
    before = index.contains_any(points), index.contains_any(points, mask), index.straddles(quads)
    assert index._raster_state[1] is polygon_index.NO_RASTER  # not built for an index queried a few times
    for _ in range(index.raster_after):
        after = index.contains_any(points), index.contains_any(points, mask), index.straddles(quads)
    assert (index._raster_state[1] >= 0).sum() > 100
    for b, a in zip(before, after):
        assert np.array_equal(b, a)


@pytest.mark.parametrize("which", ["lanes", "areas"])
def test_cells_the_raster_decides_hold_what_it_says(which):
    new, _, _ = _indexes(which)
    for _ in range(new.raster_after):
        new.contains_any(np.zeros((1, 2)))
    ny = 2 * new.shape[1]
    code = new._raster_state[1]
    decided = np.flatnonzero(code != polygon_index.UNKNOWN)
    assert len(decided) > 100 and (code >= 0).sum() > 100 and (code == polygon_index.HELD_BY_NONE).any()
    rng = np.random.default_rng(1)
    cell = rng.choice(decided, 20_000)
    # Anywhere in the cell, its corners included.
    offset = np.where(rng.random((20_000, 1)) < 0.1, rng.integers(0, 2, (20_000, 2)), rng.random((20_000, 2)))
    points = new.origin + (np.column_stack([cell // ny, cell % ny]) + offset) * new.cell / 2
    inside = (points - new.origin) // (new.cell / 2)
    keep = (inside[:, 0] * ny + inside[:, 1]) == cell  # a corner point may belong to the neighbour
    points, cell = points[keep], cell[keep]
    point, polygon = new.contains(points)
    count = np.bincount(point, minlength=len(points))
    held = np.full(len(points), polygon_index.HELD_BY_NONE)
    held[point[count[point] == 1]] = polygon[count[point] == 1]
    held[count > 1] = polygon_index.HELD_BY_SEVERAL
    assert np.array_equal(held, code[cell])


def _numpy_ring_faces(ring: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The numpy form of ``_ring_faces`` that the compiled helpers replaced (orientation, flips, outline edges)."""
    n = len(ring)
    faces = np.asarray(polygon_index.mapbox_earcut.triangulate_float64(ring, np.array([n], dtype=np.uint32)), np.int64)
    faces = faces.reshape(-1, 3)
    if len(faces) == 0:
        return faces, np.zeros((0, 3), bool)
    corners = ring[faces]
    u, v = corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]
    flip = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0] < 0
    faces[flip] = faces[flip][:, ::-1]
    faces = polygon_index.delaunay_flips(ring, faces)
    gap = (np.roll(faces, -1, axis=1) - faces) % n
    return faces, (gap == 1) | (gap == n - 1)


def _numpy_index(polygons: Ragged, cell: float) -> dict[str, np.ndarray]:
    """PolygonIndex.build's arrays as the per-ring loop and the argsort bucketing made them."""
    tris, bounds, owners = [], [], []
    for k in range(len(polygons)):
        ring = np.array(polygons[k], dtype=np.float64)
        if len(ring) > 3 and np.array_equal(ring[0], ring[-1]):
            ring = ring[:-1]
        if len(ring) < 3:
            continue
        faces, boundary = _numpy_ring_faces(ring)
        if len(faces):
            tris.append(ring[faces])
            bounds.append(boundary)
            owners.append(np.full(len(faces), k, dtype=np.int64))
    triangles = np.concatenate(tris)
    lo = triangles.min(axis=(0, 1)) - cell
    shape = tuple(int(v) for v in np.ceil((triangles.max(axis=(0, 1)) + cell - lo) / cell).astype(np.int64) + 1)
    t_lo = np.floor((triangles.min(axis=1) - lo) / cell).astype(np.int64)
    span = np.floor((triangles.max(axis=1) - lo) / cell).astype(np.int64) - t_lo + 1
    counts = span[:, 0] * span[:, 1]
    tri = np.repeat(np.arange(len(triangles)), counts)
    local = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    cell_id = (t_lo[tri, 0] + local // span[tri, 1]) * shape[1] + t_lo[tri, 1] + local % span[tri, 1]
    cell_start = np.zeros(shape[0] * shape[1] + 1, dtype=np.int64)
    np.add.at(cell_start, cell_id + 1, 1)
    order = np.argsort(cell_id, kind="stable")
    return {"triangles": triangles, "boundary": np.concatenate(bounds), "polygon": np.concatenate(owners), "origin": lo,
            "shape": np.array(shape), "cell_start": np.cumsum(cell_start), "cell_triangles": tri[order]}


def _random_rings(seed: int) -> Ragged:
    """Rings of 0-11 vertices, closed (first vertex repeated) or not, either winding, some degenerate."""
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(40):
        n = int(rng.integers(0, 12))
        angles = np.sort(rng.uniform(0, 2 * np.pi, n)) * (1 if rng.random() < 0.5 else -1)
        radius = rng.uniform(0.5, 6.0, n)
        ring = np.column_stack([radius * np.cos(angles), radius * np.sin(angles)]) + rng.uniform(-40, 40, 2)
        if n > 3 and rng.random() < 0.5:
            ring = np.vstack([ring, ring[:1]])
        rows.append(ring.reshape(-1, 2))
    rows.append(np.zeros((3, 2)))  # every vertex the same: no triangle
    return Ragged.from_rows(rows)


@pytest.mark.parametrize("rings", ["lanes", "areas", 0, 1, 2])
@pytest.mark.parametrize("cell", [2.0, 0.7])
def test_the_compiled_index_build_is_the_numpy_one_bit_for_bit(rings, cell):
    # triangulate without per-ring copies, the compiled orientation and outline, the counting-sort grid: the same
    # arrays, byte for byte, as the numpy code they replaced (so every query answers exactly as before).
    polygons = _indexes(rings)[2] if isinstance(rings, str) else _random_rings(rings)
    polygon_index._ring_faces.cache_clear()  # built here, not served from another test's cache
    index = PolygonIndex.build(polygons, cell)
    want = _numpy_index(polygons, cell)
    got = {name: getattr(index, name) for name in want if name != "shape"} | {"shape": np.array(index.shape)}
    for name, value in want.items():
        assert got[name].dtype == value.dtype and got[name].shape == value.shape, name
        assert got[name].tobytes() == value.tobytes(), name
    assert isinstance(index.shape[0], int) and index.num_polygons == len(polygons)


def test_an_infinite_vertex_is_a_clear_error():
    rings = Ragged.from_rows([np.zeros((3, 2)), [[0.0, 0.0], [1.0, np.inf], [1.0, 1.0]]])
    with pytest.raises(ValueError, match=r"polygons\[1\]: expected finite vertices, got \[\[0.0, 0.0\], \[1.0, inf\]"):
        PolygonIndex.build(rings)


def test_a_large_grid_waits_longer_for_its_raster():
    # A city map's whole-route index is queried a few hundred times by an episode's scoring: its raster (0.1-0.2 s to
    # build) waits for proportionally more queries; a scene-sized grid keeps RASTER_AFTER.
    small = Ragged.from_rows([[[0.0, 0.0], [40.0, 0.0], [40.0, 40.0], [0.0, 40.0]]])
    road, far = [[0.0, 0.0], [2000.0, 0.0], [2000.0, 3.0], [0.0, 3.0]], [[0.0, 1000.0], [3.0, 1000.0], [3.0, 1003.0]]
    large = Ragged.from_rows([road, far])  # a 2 km x 1 km grid
    assert PolygonIndex.build(small).raster_after == polygon_index.RASTER_AFTER
    index = PolygonIndex.build(large)
    assert index.raster_after == 4 * index.shape[0] * index.shape[1] // polygon_index.RASTER_CELLS_PER_QUERY > 1000
    point = np.array([[5.0, 1.5]])
    for _ in range(polygon_index.RASTER_AFTER):
        index.contains_any(point)
    assert index._raster_state[1] is polygon_index.NO_RASTER
    for _ in range(index.raster_after - polygon_index.RASTER_AFTER):
        assert index.contains_any(point).tolist() == [True]
    assert (index._raster_state[1] >= 0).any()  # built on the raster_after-th query, and the answer is the same
    assert index.contains_any(point).tolist() == [True]
