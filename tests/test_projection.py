"""PolylineIndex (the grid-bucketed projection) against the brute force over every (point, segment) pair, bit for bit."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from simbench import geometry
from simbench.geometry import PolylineIndex, polyline_project

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from projection_brute_force import polyline_project_brute_force  # noqa: E402

PROPERTY = settings(max_examples=200, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])


def assert_same(points, polyline, cell=None):
    want_arc, want_dist = polyline_project_brute_force(points, polyline)
    got_arc, got_dist = PolylineIndex.build(polyline, cell).project(points)
    assert got_arc.shape == want_arc.shape and got_dist.shape == want_dist.shape
    bad = np.flatnonzero((got_arc != want_arc).ravel() | (got_dist != want_dist).ravel())
    assert len(bad) == 0, (bad[:5], got_arc.ravel()[bad[:5]], want_arc.ravel()[bad[:5]])


@st.composite
def polylines_and_points(draw):
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    vertices = draw(st.integers(1, 60))
    scale = draw(st.sampled_from([0.01, 0.5, 3.0, 50.0]))
    integer = draw(st.booleans())  # integer coordinates: many exact ties
    line = np.cumsum(rng.normal(0.0, scale, (vertices, 2)), axis=0) + rng.uniform(-1e3, 1e3, 2)
    if draw(st.booleans()) and vertices > 2:  # zero-length segments
        j = rng.integers(1, vertices, size=3)
        line[j] = line[j - 1]
    points = rng.uniform(line.min(axis=0) - 3 * scale, line.max(axis=0) + 3 * scale, (200, 2))
    points[:20] = line[rng.integers(0, vertices, 20)]  # on vertices
    points[20:30] = rng.uniform(-1e4, 1e4, (10, 2))  # far off the grid
    if integer:
        line, points = np.round(line / scale), np.round(points / scale)
    cell = draw(st.sampled_from([None, 0.05, 1.0, 7.0]))
    return line, points, cell


@PROPERTY
@given(case=polylines_and_points())
def test_index_matches_brute_force(case):
    line, points, cell = case
    assert_same(points, line, None if cell is None else cell * max(float(np.ptp(line)), 1.0))


@PROPERTY
@given(case=polylines_and_points())
def test_small_queries_take_the_compiled_brute_force_with_the_same_answers(case):
    line, points, _ = case
    points = np.vstack([points[:40], [[np.nan, 1.0], [np.inf, -np.inf]]])
    assert len(points) * (len(line) - 1) <= geometry.BRUTE_FORCE_PAIRS
    want_arc, want_dist = polyline_project_brute_force(points, line)
    got_arc, got_dist = polyline_project(points, line)
    assert np.array_equal(got_arc, want_arc, equal_nan=True) and np.array_equal(got_dist, want_dist, equal_nan=True)


def test_zero_length_segments():
    line = np.array([[0.0, 0.0], [0.0, 0.0], [2.0, 0.0], [2.0, 0.0], [2.0, 0.0], [2.0, 3.0], [2.0, 3.0]])
    points = np.array([[-1.0, 0.0], [0.0, 0.0], [1.0, 1.0], [2.0, 0.0], [3.0, 1.5], [2.0, 4.0], [5.0, -5.0]])
    assert_same(points, line)
    arc, _ = polyline_project(points, line)
    assert arc.tolist() == [0.0, 0.0, 1.0, 2.0, 3.5, 5.0, 2.0]
    assert_same(points, np.array([[1.0, 1.0], [1.0, 1.0]]))  # only a zero-length segment


def test_point_equidistant_from_two_segments_goes_to_the_first():
    # (1, 1) is 1 m from both legs of the corner; (1, 5) from both ends of a U; (0, 1) from a vertex and a segment.
    corner = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]])
    arc, dist = polyline_project(np.array([[1.0, 1.0]]), corner)
    assert (arc[0], dist[0]) == (1.0, 1.0)
    u = np.array([[0.0, 0.0], [0.0, 4.0], [2.0, 4.0], [2.0, 0.0]])
    arc, dist = polyline_project(np.array([[1.0, 2.0], [1.0, 5.0]]), u)
    assert arc.tolist() == [2.0, 5.0] and dist.tolist() == [1.0, 1.0]
    back = np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 0.0]])  # the same segment twice, either way
    arc, _ = polyline_project(np.array([[1.0, 1.0], [3.0, -1.0]]), back)
    assert arc.tolist() == [1.0, 3.0]
    for line, pts in ((corner, [[1.0, 1.0]]), (u, [[1.0, 2.0], [1.0, 5.0]]), (back, [[1.0, 1.0], [3.0, -1.0]])):
        assert_same(np.array(pts), line)
        assert_same(np.array(pts), line, cell=0.5)


def test_shapes_single_vertex_and_non_finite_points():
    line = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    points = np.random.default_rng(0).uniform(-5, 15, (4, 41, 2))
    assert_same(points, line)
    assert PolylineIndex.build(line).project(points)[0].shape == (4, 41)
    arc, dist = polyline_project(np.array([3.0, 4.0]), np.array([[0.0, 0.0]]))
    assert arc.shape == () and arc == 0.0 and dist == 5.0
    special = np.array([[np.nan, 1.0], [np.inf, 0.0], [-np.inf, np.inf], [5.0, 1.0]])
    with np.errstate(invalid="ignore"):
        want = polyline_project_brute_force(special, line)
    got = polyline_project(special, line)
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])


def test_bad_shapes_name_the_argument():
    with pytest.raises(ValueError, match="polyline: expected points of shape"):
        PolylineIndex.build(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="points: expected shape"):
        PolylineIndex.build(np.zeros((3, 2))).project(np.zeros((4, 3)))
