"""Property tests for the geometry stack against independent oracles.

- FCL's narrow phase (``BoxCollider.overlaps``) against a vectorised separating-axis test (the 4-axis
  formula for two oriented rectangles: project both onto the four edge normals), on random and near-touching oriented boxes.
- The broad phase (``candidate_pairs``) never drops a pair that FCL says collides.
- Frame transforms round-trip; ``wrap_angle`` lands in [-pi, pi).
- ``segment_hits_box`` against dense sampling along the segment.
- ``PolygonIndex.contains`` against even-odd ray casting, and boundary points are outside.
- ``polyline_project`` against a brute-force distance to the segments.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from simbench.collision import BoxCollider, candidate_pairs
from simbench.geometry import (
    polyline_project,
    polyline_project_rows,
    segment_hits_box,
    to_local,
    to_world,
    wrap_angle,
)
from simbench.scene.polygon_index import PolygonIndex
from simbench.scene.record import Ragged

FAST = settings(max_examples=250, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
BATCH = settings(max_examples=40, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
TOUCH_EXCLUSION = 1e-6  # |SAT margin| below this is ambiguous (FCL and the SAT test disagree on exact contact)

seeds = st.integers(min_value=0, max_value=2**32 - 1)


# --------------------------------------------------------------------------------------------------
# Independent oracle: the separating-axis test on the four edge normals of the two boxes.
# --------------------------------------------------------------------------------------------------


def sat_margin(xi, yi, ti, ai, bi, xj, yj, tj, aj, bj):
    """SAT margin of oriented rectangles (centre, yaw, half length a, half width b): > 0 separated, <= 0 overlapping."""
    ci, si, cj, sj = np.cos(ti), np.sin(ti), np.cos(tj), np.sin(tj)
    dx, dy = xj - xi, yj - yi
    big_c = np.abs(ci * cj + si * sj)
    big_s = np.abs(ci * sj - si * cj)
    m1 = np.abs(dx * ci + dy * si) - (ai + aj * big_c + bj * big_s)
    m2 = np.abs(-dx * si + dy * ci) - (bi + aj * big_s + bj * big_c)
    m3 = np.abs(dx * cj + dy * sj) - (aj + ai * big_c + bi * big_s)
    m4 = np.abs(-dx * sj + dy * cj) - (bj + ai * big_s + bi * big_c)
    return np.maximum(np.maximum(m1, m2), np.maximum(m3, m4))


def touching_distance(ti, ai, bi, tj, aj, bj, phi, iterations=80):
    """Centre distance along direction ``phi`` at which box j (yaw tj) just touches box i at the origin.

    Each SAT term is nondecreasing in the distance along a ray, so the margin is too: bisection works.
    """
    lo = np.zeros(np.broadcast(ti, tj, phi).shape)
    hi = lo + np.hypot(ai, bi) + np.hypot(aj, bj) + 1.0
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        m = sat_margin(0.0, 0.0, ti, ai, bi, mid * np.cos(phi), mid * np.sin(phi), tj, aj, bj)
        lo = np.where(m <= 0, mid, lo)
        hi = np.where(m <= 0, hi, mid)
    return 0.5 * (lo + hi)


def random_box_pairs(rng: np.random.Generator, count: int, near_touching: bool):
    """Box pairs (centres, yaws, sizes): vehicle-sized boxes, random and near-touching."""
    length = rng.uniform(3.5, 12.0, (count, 2))
    width = rng.uniform(1.5, 2.6, (count, 2))
    yaw = rng.uniform(-4 * np.pi, 4 * np.pi, (count, 2))
    ci = rng.uniform(-50, 50, (count, 2))
    if near_touching:
        phi = rng.uniform(-np.pi, np.pi, count)
        r = touching_distance(yaw[:, 0], length[:, 0] / 2, width[:, 0] / 2, yaw[:, 1], length[:, 1] / 2, width[:, 1] / 2, phi)
        r = r + rng.uniform(-1e-3, 1e-3, count)
        cj = ci + np.column_stack([r * np.cos(phi), r * np.sin(phi)])
    else:
        dist = rng.uniform(0, 14, count)
        phi = rng.uniform(-np.pi, np.pi, count)
        cj = ci + np.column_stack([dist * np.cos(phi), dist * np.sin(phi)])
    return ci, cj, yaw, np.stack([length, width], axis=-1)  # sizes (count, 2 boxes, 2)


def pair_margin(ci, cj, yaw, sizes):
    return sat_margin(
        ci[:, 0], ci[:, 1], yaw[:, 0], sizes[:, 0, 0] / 2, sizes[:, 0, 1] / 2,
        cj[:, 0], cj[:, 1], yaw[:, 1], sizes[:, 1, 0] / 2, sizes[:, 1, 1] / 2,
    )  # fmt: skip


# --------------------------------------------------------------------------------------------------
# 1. FCL narrow phase versus SAT.
# --------------------------------------------------------------------------------------------------


def test_sat_oracle_sanity():
    # Axis-aligned unit squares: gap 1 along x is margin 1, overlap 0.5 is -0.5, edge contact is 0.
    assert sat_margin(0, 0, 0, 0.5, 0.5, 2.0, 0, 0, 0.5, 0.5) == pytest.approx(1.0)
    assert sat_margin(0, 0, 0, 0.5, 0.5, 0.5, 0, 0, 0.5, 0.5) == pytest.approx(-0.5)
    assert sat_margin(0, 0, 0, 0.5, 0.5, 1.0, 0, 0, 0.5, 0.5) == pytest.approx(0.0)
    # A square rotated 45 degrees, its corner 0.1 m from the other's edge.
    d = 0.5 + np.sqrt(0.5) + 0.1
    assert sat_margin(0, 0, 0, 0.5, 0.5, d, 0, np.pi / 4, 0.5, 0.5) == pytest.approx(0.1)


@st.composite
def box_pair(draw):
    size = st.floats(0.3, 15.0)
    yaw = st.floats(-10.0, 10.0)
    li, wi, lj, wj = draw(size), draw(size), draw(size), draw(size)
    ti, tj = draw(yaw), draw(yaw)
    xi, yi = draw(st.floats(-100, 100)), draw(st.floats(-100, 100))
    phi = draw(st.floats(-np.pi, np.pi))
    if draw(st.booleans()):  # near-touching: placed at the contact distance, then nudged
        r = float(touching_distance(ti, li / 2, wi / 2, tj, lj / 2, wj / 2, phi)) + draw(st.floats(-1e-3, 1e-3))
    else:
        r = draw(st.floats(0.0, 25.0))
    return (xi, yi, ti, li, wi), (xi + r * np.cos(phi), yi + r * np.sin(phi), tj, lj, wj)


@FAST
@given(box_pair())
def test_fcl_agrees_with_sat_single(pair):
    (xi, yi, ti, li, wi), (xj, yj, tj, lj, wj) = pair
    margin = float(sat_margin(xi, yi, ti, li / 2, wi / 2, xj, yj, tj, lj / 2, wj / 2))
    assume(abs(margin) >= TOUCH_EXCLUSION)
    hit = BoxCollider().overlaps(
        np.array([[xi, yi]]), np.array([ti]), np.array([[li, wi]]),
        np.array([[xj, yj]]), np.array([tj]), np.array([[lj, wj]]),
    )  # fmt: skip
    assert bool(hit[0]) == (margin <= 0), f"FCL says {bool(hit[0])}, SAT margin {margin:.3e}"


@BATCH
@given(seed=seeds, near_touching=st.booleans())
def test_fcl_agrees_with_sat_batch(seed, near_touching):
    rng = np.random.default_rng(seed)
    ci, cj, yaw, sizes = random_box_pairs(rng, 250, near_touching)
    margin = pair_margin(ci, cj, yaw, sizes)
    keep = np.abs(margin) >= TOUCH_EXCLUSION
    collider = BoxCollider()
    hit = collider.overlaps(ci[keep], yaw[keep, 0], sizes[keep, 0], cj[keep], yaw[keep, 1], sizes[keep, 1])
    expected = margin[keep] <= 0
    bad = np.flatnonzero(hit != expected)
    assert len(bad) == 0, f"{len(bad)} disagreements, margins {margin[keep][bad][:5]}"
    # Reusing one collider across calls (objects are cached per size and re-posed) gives the same answers.
    again = collider.overlaps(ci[keep], yaw[keep, 0], sizes[keep, 0], cj[keep], yaw[keep, 1], sizes[keep, 1])
    np.testing.assert_array_equal(again, hit)


def test_fcl_touching_counts_as_overlap():
    # Exactly touching edges (representable numbers): the docstring says touching counts.
    hit = BoxCollider().overlaps(
        np.array([[0.0, 0.0]]), np.array([0.0]), np.array([[4.0, 2.0]]),
        np.array([[4.0, 0.0]]), np.array([0.0]), np.array([[4.0, 2.0]]),
    )  # fmt: skip
    assert hit[0]


# --------------------------------------------------------------------------------------------------
# 2. The broad phase never drops an FCL collision.
# --------------------------------------------------------------------------------------------------


@BATCH
@given(
    seed=seeds,
    g_count=st.integers(1, 5),
    s_count=st.integers(1, 6),
    n_count=st.integers(1, 12),
    spread=st.floats(2.0, 40.0),
)
def test_broadphase_keeps_every_fcl_collision(seed, g_count, s_count, n_count, spread):
    rng = np.random.default_rng(seed)
    ego_half = (float(rng.uniform(1.0, 4.0)), float(rng.uniform(0.5, 1.5)))
    ego_center = rng.uniform(-spread, spread, (g_count, s_count, 2))
    ego_heading = rng.uniform(-2 * np.pi, 2 * np.pi, (g_count, s_count))
    agent_half = np.column_stack([rng.uniform(0.2, 6.0, n_count), rng.uniform(0.2, 1.5, n_count)])
    agent_center = rng.uniform(-spread, spread, (s_count, n_count, 2))
    agent_heading = rng.uniform(-2 * np.pi, 2 * np.pi, (s_count, n_count))
    # Place about a third of the agents almost touching some proposal's box (within +-1e-4 of contact).
    near = rng.random((s_count, n_count)) < 0.35
    for s, n in zip(*np.nonzero(near)):
        g = rng.integers(g_count)
        phi = rng.uniform(-np.pi, np.pi)
        r = touching_distance(ego_heading[g, s], *ego_half, agent_heading[s, n], *agent_half[n], phi)
        r += rng.uniform(-1e-4, 1e-4)
        agent_center[s, n] = ego_center[g, s] + r * np.array([np.cos(phi), np.sin(phi)])
    agent_valid = rng.random((s_count, n_count)) < 0.85

    cg, cs, cn = candidate_pairs(ego_center, ego_heading, ego_half, agent_center, agent_heading, agent_half, agent_valid)
    candidates = set(zip(cg.tolist(), cs.tolist(), cn.tolist()))
    assert len(candidates) == len(cg), "duplicate candidate triples"
    assert all(agent_valid[s, n] for _, s, n in candidates), "an invalid agent became a candidate"

    g, s, n = (a.ravel() for a in np.meshgrid(np.arange(g_count), np.arange(s_count), np.arange(n_count), indexing="ij"))
    sel = agent_valid[s, n]
    g, s, n = g[sel], s[sel], n[sel]
    hit = BoxCollider().overlaps(
        ego_center[g, s], ego_heading[g, s], np.broadcast_to(2 * np.array(ego_half), (len(g), 2)),
        agent_center[s, n], agent_heading[s, n], 2 * agent_half[n],
    )  # fmt: skip
    dropped = [t for t in zip(g[hit].tolist(), s[hit].tolist(), n[hit].tolist()) if t not in candidates]
    assert not dropped, f"FCL collisions missing from the candidates: {dropped[:5]}"


def test_broadphase_empty_when_far_or_invalid():
    ego_center = np.zeros((2, 3, 2))
    ego_heading = np.zeros((2, 3))
    agent_center = np.full((3, 4, 2), 1000.0)
    agent_heading = np.zeros((3, 4))
    agent_half = np.ones((4, 2))
    out = candidate_pairs(ego_center, ego_heading, (2.0, 1.0), agent_center, agent_heading, agent_half, np.ones((3, 4), bool))
    assert all(len(a) == 0 for a in out)
    agent_center[:] = 0.0  # now overlapping everywhere, but invalid
    out = candidate_pairs(ego_center, ego_heading, (2.0, 1.0), agent_center, agent_heading, agent_half, np.zeros((3, 4), bool))
    assert all(len(a) == 0 for a in out)


# --------------------------------------------------------------------------------------------------
# 3. Frame transforms and angle wrapping.
# --------------------------------------------------------------------------------------------------

coord = st.floats(-1e4, 1e4, allow_nan=False)
angle = st.floats(-50.0, 50.0, allow_nan=False)
pose = st.tuples(coord, coord, angle).map(np.array)


def angle_diff(a, b):
    d = np.asarray(a) - np.asarray(b)
    return np.abs(np.arctan2(np.sin(d), np.cos(d)))


@FAST
@given(p=pose, o=pose)
def test_to_local_inverts_to_world(p, o):
    scale = 1.0 + np.abs(p[:2]).max() + np.abs(o[:2]).max()
    back = to_local(to_world(p, o), o)
    np.testing.assert_allclose(back[:2], p[:2], rtol=0, atol=1e-12 * scale)
    assert angle_diff(back[2], p[2]) < 1e-12 * (1 + abs(p[2]) + abs(o[2]))
    fwd = to_world(to_local(p, o), o)
    np.testing.assert_allclose(fwd[:2], p[:2], rtol=0, atol=1e-12 * scale)
    assert angle_diff(fwd[2], p[2]) < 1e-12 * (1 + abs(p[2]) + abs(o[2]))
    # Distances are preserved.
    q = to_world(np.zeros(3), o)
    assert np.hypot(*(to_world(p, o)[:2] - q[:2])) == pytest.approx(np.hypot(*p[:2]), rel=1e-12, abs=1e-12 * scale)


@FAST
@given(o=pose)
def test_origin_maps_to_zero(o):
    np.testing.assert_array_equal(to_local(o, o), np.zeros(3))
    w = to_world(np.zeros(3), o)
    np.testing.assert_array_equal(w[:2], o[:2])
    assert angle_diff(w[2], o[2]) < 1e-13 * (1 + abs(o[2]))


def test_transforms_broadcast():
    rng = np.random.default_rng(0)
    p = rng.normal(size=(4, 5, 3))
    o = rng.normal(size=(4, 1, 3))
    out = to_local(to_world(p, o), o)
    assert out.shape == (4, 5, 3)
    np.testing.assert_allclose(out[..., :2], p[..., :2], atol=1e-12)
    np.testing.assert_allclose(angle_diff(out[..., 2], p[..., 2]), 0, atol=1e-12)


@settings(max_examples=300, deadline=None, database=None)
@given(a=st.floats(-1e6, 1e6, allow_nan=False))
@example(a=float(np.nextafter(-np.pi, -np.inf)))  # a + pi is a tiny negative number
@example(a=-np.pi)
@example(a=np.pi)
@example(a=3 * np.pi)
@example(a=-3 * np.pi)
@example(a=0.0)
def test_wrap_angle_range(a):
    w = float(wrap_angle(a))
    assert -np.pi <= w < np.pi, f"wrap_angle({a!r}) = {w!r} is outside [-pi, pi)"
    assert angle_diff(w, a) < 1e-15 * max(1.0, abs(a)) * 8


def test_wrap_angle_vectorised():
    a = np.linspace(-20, 20, 1001)
    w = wrap_angle(a)
    assert w.shape == a.shape
    assert np.all((w >= -np.pi) & (w < np.pi))
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-12)
    np.testing.assert_allclose(np.sin(w), np.sin(a), atol=1e-12)


# --------------------------------------------------------------------------------------------------
# 4. segment_hits_box against dense sampling.
# --------------------------------------------------------------------------------------------------

SAMPLES = 4001


def box_excess(points, center, heading, length, width):
    """max(|u| - L/2, |v| - W/2) in the box frame: <= 0 inside the closed box (a Chebyshev-like gauge)."""
    d = points - center
    c, s = np.cos(heading), np.sin(heading)
    u = c * d[..., 0] + s * d[..., 1]
    v = -s * d[..., 0] + c * d[..., 1]
    return np.maximum(np.abs(u) - length / 2, np.abs(v) - width / 2)


@BATCH
@given(seed=seeds)
def test_segment_hits_box_matches_sampling(seed):
    rng = np.random.default_rng(seed)
    k = 300
    center = rng.uniform(-20, 20, (k, 2))
    heading = rng.uniform(-4 * np.pi, 4 * np.pi, k)
    length = rng.uniform(0.5, 8.0, k)
    width = rng.uniform(0.3, 3.0, k)
    a = center + rng.normal(0, 5, (k, 2))
    b = a + rng.normal(0, 6, (k, 2))
    b[: k // 10] = a[: k // 10]  # degenerate segments: a point test
    # Segments along an axis of the box (a component of the direction is exactly zero in the box frame).
    m = slice(k // 10, k // 5)
    along = np.column_stack([np.cos(heading[m]), np.sin(heading[m])]) * rng.uniform(-8, 8, (k // 10, 1))
    b[m] = a[m] + along

    t = np.linspace(0.0, 1.0, SAMPLES)
    pts = a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]
    f = box_excess(pts, center[:, None, :], heading[:, None], length[:, None], width[:, None])
    f_min = f.min(axis=1)
    # f is convex along the segment with Lipschitz constant |b - a|: the sampled minimum exceeds the
    # true one by at most |b - a| / (SAMPLES - 1) / 2. Keep only cases decided with a safety margin.
    slack = np.linalg.norm(b - a, axis=1) / (SAMPLES - 1) + 1e-9
    decided_hit = f_min < -1e-9
    decided_miss = f_min > slack
    keep = decided_hit | decided_miss
    got = segment_hits_box(a, b, center, heading, length, width)
    assert got.shape == (k,)
    bad = np.flatnonzero(keep & (got != decided_hit))
    assert len(bad) == 0, f"disagreements at {bad[:5]}: got {got[bad[:5]]}, sampled min {f_min[bad[:5]]}"
    # Endpoints inside the box always hit.
    endpoint_inside = (f[:, 0] <= 0) | (f[:, -1] <= 0)
    assert np.all(got[endpoint_inside])
    # Symmetric in the segment's direction.
    np.testing.assert_array_equal(segment_hits_box(b, a, center, heading, length, width)[keep], got[keep])
    assert keep.mean() > 0.9


def test_segment_hits_box_edges():
    c, h, L, W = np.zeros(2), 0.0, 4.0, 2.0
    # Touching an edge exactly counts (closed set); passing just outside does not.
    assert segment_hits_box(np.array([-5.0, 1.0]), np.array([5.0, 1.0]), c, h, L, W)
    assert not segment_hits_box(np.array([-5.0, 1.0 + 1e-9]), np.array([5.0, 1.0 + 1e-9]), c, h, L, W)
    # Segment that ends before the box.
    assert not segment_hits_box(np.array([-5.0, 0.0]), np.array([-2.0 - 1e-9, 0.0]), c, h, L, W)
    assert segment_hits_box(np.array([-5.0, 0.0]), np.array([-2.0, 0.0]), c, h, L, W)
    # Cutting a corner, and passing just outside it (the corner is at (2, 1)).
    assert segment_hits_box(np.array([1.5, 1.5]), np.array([2.5, 0.2]), c, h, L, W)
    assert not segment_hits_box(np.array([1.9, 1.5]), np.array([2.5, 0.5]), c, h, L, W)
    # A rotated box: heading pi/2 swaps the extents.
    assert segment_hits_box(np.array([0.0, 1.9]), np.array([3.0, 1.9]), c, np.pi / 2, L, W)
    assert not segment_hits_box(np.array([1.1, -3.0]), np.array([1.1, 3.0]), c, np.pi / 2, L, W)


# --------------------------------------------------------------------------------------------------
# 5. PolygonIndex.contains against even-odd ray casting.
# --------------------------------------------------------------------------------------------------


def ray_cast_inside(points, ring):
    """Even-odd rule, ray towards +x: ``(P,)`` bool for one ring ``(n, 2)`` (not closed)."""
    x1, y1 = ring[:, 0], ring[:, 1]
    x2, y2 = np.roll(x1, -1), np.roll(y1, -1)
    px, py = points[:, None, 0], points[:, None, 1]
    straddle = (y1 > py) != (y2 > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = x1 + (py - y1) * (x2 - x1) / (y2 - y1)
    crossings = straddle & (px < x_cross)
    return (crossings.sum(axis=1) % 2) == 1


def distance_to_ring(points, ring):
    """Distance ``(P,)`` from points to the ring's edges, as the minimum over vertices and perpendicular feet."""
    a = ring
    b = np.roll(ring, -1, axis=0)
    d = b - a
    rel = points[:, None, :] - a[None]
    vertex = np.linalg.norm(rel, axis=-1).min(axis=1)
    length = np.linalg.norm(d, axis=-1)
    along = np.einsum("pek,ek->pe", rel, d) / length
    perp = np.abs(d[:, 0] * rel[..., 1] - d[:, 1] * rel[..., 0]) / length
    perp = np.where((along >= 0) & (along <= length), perp, np.inf)
    return np.minimum(vertex, perp.min(axis=1))


def star_polygon(rng, center, n, r_lo, r_hi, integer=False):
    """A simple star-shaped polygon: sorted distinct angles with gaps below pi, random radii, ccw or cw."""
    while True:
        ang = np.sort(rng.uniform(0, 2 * np.pi, n))
        gaps = np.diff(np.concatenate([ang, [ang[0] + 2 * np.pi]]))
        if gaps.max() < 0.9 * np.pi and gaps.min() > 1e-3:
            break
    r = rng.uniform(r_lo, r_hi, n)
    ring = center + np.column_stack([r * np.cos(ang), r * np.sin(ang)])
    if integer:
        ring = np.round(ring)
        keep = np.ones(len(ring), bool)
        keep[1:] = np.any(np.diff(ring, axis=0) != 0, axis=1)
        ring = ring[keep]
        if len(ring) > 1 and np.array_equal(ring[0], ring[-1]):
            ring = ring[:-1]
    if rng.random() < 0.5:
        ring = ring[::-1]
    return ring


def is_simple(ring):
    """Brute-force: no two non-adjacent edges intersect (closed segments) and no repeated vertex."""
    n = len(ring)
    if n < 3 or len(np.unique(ring, axis=0)) != n:
        return False
    a, b = ring, np.roll(ring, -1, axis=0)

    def orient(p, q, r):
        return np.sign((q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0]))

    for i in range(n):
        for j in range(i + 1, n):
            if j == i + 1 or (i == 0 and j == n - 1):
                continue
            o1, o2 = orient(a[i], b[i], a[j]), orient(a[i], b[i], b[j])
            o3, o4 = orient(a[j], b[j], a[i]), orient(a[j], b[j], b[i])
            if o1 != o2 and o3 != o4:
                return False
            if 0 in (o1, o2, o3, o4):  # collinear touching: treat as not simple
                return False
    # Adjacent edges folding back onto each other.
    u, v = b - a, np.roll(b - a, -1, axis=0)
    cross = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
    dot = np.einsum("ek,ek->e", u, v)
    return not np.any((cross == 0) & (dot < 0))


@BATCH
@given(seed=seeds, num_polygons=st.integers(1, 4), close_rings=st.booleans(), cell=st.sampled_from([0.7, 2.0, 5.0]))
def test_polygon_index_matches_ray_casting(seed, num_polygons, close_rings, cell):
    rng = np.random.default_rng(seed)
    rings = []
    for _ in range(num_polygons):
        center = rng.uniform(-15, 15, 2)
        r_lo = rng.uniform(0.5, 3.0)
        rings.append(star_polygon(rng, center, int(rng.integers(3, 25)), r_lo, r_lo + rng.uniform(0.1, 8.0)))
    assume(all(is_simple(r) for r in rings))
    stored = [np.vstack([r, r[:1]]) if close_rings else r for r in rings]
    index = PolygonIndex.build(Ragged.from_rows(stored), cell=cell)
    points = [rng.uniform(-28, 28, (1000, 2))]
    for ring in rings:  # dense sampling of each polygon's bounding box, so that some points are inside
        points.append(rng.uniform(ring.min(axis=0), ring.max(axis=0), (300, 2)))
    points = np.vstack(points)
    near_edge = np.zeros(len(points), bool)
    expected = np.zeros((len(points), num_polygons), bool)
    for k, ring in enumerate(rings):
        near_edge |= distance_to_ring(points, ring) <= 1e-9
        expected[:, k] = ray_cast_inside(points, ring)
    pi, pk = index.contains(points)
    got = np.zeros_like(expected)
    got[pi, pk] = True
    # Sorted by point, then polygon, and unique.
    order = np.lexsort((pk, pi))
    np.testing.assert_array_equal(order, np.arange(len(pi)))
    assert len(set(zip(pi.tolist(), pk.tolist()))) == len(pi)
    bad = np.argwhere((got != expected) & ~near_edge[:, None])
    assert len(bad) == 0, f"{len(bad)} disagreements, e.g. point {points[bad[0, 0]]} polygon {bad[0, 1]}"
    assert expected[~near_edge].any(), "no point inside any polygon: weak case"


def integer_star_ring(seed):
    rng = np.random.default_rng(seed)
    ring = star_polygon(rng, np.round(rng.uniform(-20, 20, 2)), int(rng.integers(4, 14)), 4.0, 25.0, integer=True)
    assume(len(ring) >= 3 and is_simple(ring))
    return ring


@BATCH
@given(seed=seeds)
def test_polygon_index_edge_points_are_outside(seed):
    """Points exactly on an edge (midpoints and quarter points of integer edges, exact in floating point) are outside."""
    ring = integer_star_ring(seed)
    index = PolygonIndex.build(Ragged.from_rows([ring]))
    nxt = np.roll(ring, -1, axis=0)
    on_edges = np.vstack([(ring + nxt) / 2, ring + (nxt - ring) / 4, ring + 3 * (nxt - ring) / 4])
    assert np.all(distance_to_ring(on_edges, ring) == 0)
    pi, _ = index.contains(on_edges)
    assert len(pi) == 0, f"edge points reported inside: {on_edges[np.unique(pi)][:6].tolist()} of ring {ring.tolist()}"
    # Sanity: the vertex mean, when it is inside (and off the boundary), is reported inside.
    inner = ring.mean(axis=0, keepdims=True)
    if ray_cast_inside(inner, ring)[0] and distance_to_ring(inner, ring)[0] > 1e-9:
        assert len(index.contains(inner)[0]) == 1


@BATCH
@given(seed=seeds)
def test_polygon_index_vertices_are_outside(seed):
    """A point exactly on a polygon vertex is on the boundary, so outside (as shapely's contains, which NAVSIM uses)."""
    ring = integer_star_ring(seed)
    index = PolygonIndex.build(Ragged.from_rows([ring]))
    pi, _ = index.contains(ring)
    assert len(pi) == 0, f"vertices reported inside: {ring[np.unique(pi)].tolist()} of ring {ring.tolist()}"


def test_polygon_index_vertex_of_a_pentagon_is_outside():
    """Smallest case found: a convex pentagon (earcut fans it from the apex); its apex (2, 5) must be outside."""
    house = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [2.0, 5.0], [0.0, 4.0]])
    index = PolygonIndex.build(Ragged.from_rows([house]))
    pi, _ = index.contains(house)
    assert pi.tolist() == [], f"vertices reported inside: {house[pi].tolist()}"


def test_polygon_index_square_examples():
    square = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]])
    index = PolygonIndex.build(Ragged.from_rows([square]))
    pts = np.array([[2.0, 2.0], [0.0, 2.0], [4.0, 4.0], [2.0, 0.0], [1.0, 1.0], [3.0, 1.0], [5.0, 2.0], [2.0, 4.0 - 1e-12]])
    pi, pk = index.contains(pts)
    # (1, 1) and (3, 1) may lie on an internal diagonal: still inside.
    assert pi.tolist() == [0, 4, 5, 7]
    assert pk.tolist() == [0, 0, 0, 0]


# --------------------------------------------------------------------------------------------------
# 6. polyline_project against brute force.
# --------------------------------------------------------------------------------------------------


def brute_segment_distance(points, polyline):
    """Min distance ``(P,)`` to the segments: the nearest of vertices and perpendicular feet inside segments."""
    if len(polyline) == 1:
        return np.linalg.norm(points - polyline[0], axis=-1)
    a, b = polyline[:-1], polyline[1:]
    d = b - a
    rel = points[:, None, :] - a[None]
    best = np.linalg.norm(points[:, None, :] - polyline[None], axis=-1).min(axis=1)
    length = np.linalg.norm(d, axis=-1)
    ok = length > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        along = np.einsum("psk,sk->ps", rel, d) / length
        perp = np.abs(d[:, 0] * rel[..., 1] - d[:, 1] * rel[..., 0]) / length
    perp = np.where(ok & (along >= 0) & (along <= length), perp, np.inf)
    return np.minimum(best, perp.min(axis=1))


def point_at_arc(polyline, s):
    seg = np.diff(polyline, axis=0)
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(seg, axis=1))])
    x = np.interp(s, cum, polyline[:, 0])
    y = np.interp(s, cum, polyline[:, 1])
    return np.stack([x, y], axis=-1)


@BATCH
@given(seed=seeds, vertices=st.integers(1, 12), repeat=st.booleans())
def test_polyline_project_matches_brute_force(seed, vertices, repeat):
    rng = np.random.default_rng(seed)
    polyline = np.cumsum(rng.normal(0, 4, (vertices, 2)), axis=0)
    if repeat and vertices > 2:  # a zero-length segment
        j = int(rng.integers(1, vertices))
        polyline[j] = polyline[j - 1]
    points = rng.uniform(polyline.min() - 10, polyline.max() + 10, (400, 2))
    points[:20] = polyline[rng.integers(0, vertices, 20)]  # on vertices
    arc, dist = polyline_project(points, polyline)
    total = np.linalg.norm(np.diff(polyline, axis=0), axis=1).sum()
    assert arc.shape == dist.shape == (400,)
    np.testing.assert_allclose(dist, brute_segment_distance(points, polyline), rtol=1e-12, atol=1e-9)
    assert np.all(arc >= 0) and np.all(arc <= total * (1 + 1e-12) + 1e-12)
    if vertices > 1:
        # The point at the returned arc length is at the returned distance.
        foot = point_at_arc(polyline, arc)
        np.testing.assert_allclose(np.linalg.norm(points - foot, axis=1), dist, rtol=1e-9, atol=1e-7)
    np.testing.assert_allclose(dist[:20], 0.0, atol=1e-9)


def test_polyline_project_examples():
    line = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    arc, dist = polyline_project(np.array([[5.0, 3.0], [12.0, 5.0], [-3.0, -4.0], [20.0, 20.0]]), line)
    np.testing.assert_allclose(arc, [5.0, 15.0, 0.0, 20.0])
    np.testing.assert_allclose(dist, [3.0, 2.0, 5.0, np.hypot(10, 10)])
    arc, dist = polyline_project(np.array([[3.0, 4.0]]), np.array([[0.0, 0.0]]))
    assert arc[0] == 0.0 and dist[0] == pytest.approx(5.0)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), closed=st.booleans())
def test_ragged_row_distances_equal_the_nearest_segment_per_row(seed, closed):
    """``Ragged.distances`` (all rows at once) against brute force per row, rows of 1 to 6 points, open or closed."""
    rng = np.random.default_rng(seed)
    rows = [rng.uniform(-20, 20, size=(int(rng.integers(1, 7)), 2)) for _ in range(int(rng.integers(1, 8)))]
    point = rng.uniform(-25, 25, size=2)
    got = Ragged.from_rows(rows).distances(point, closed=closed)
    want = [brute_segment_distance(point[None], np.vstack([r, r[:1]]) if closed and len(r) > 1 else r)[0] for r in rows]
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-9)
    picked = Ragged.from_rows(rows).take(np.array([len(rows) - 1, 0]))
    assert np.array_equal(picked[0], rows[-1]) and np.array_equal(picked[1], rows[0])


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), closed=st.booleans())
def test_ragged_within_is_distances_at_most_the_radius(seed, closed):
    """``Ragged.within`` (rows measured only where their bounding box comes near) equals ``distances <= radius``, bit
    for bit, with empty and one-point rows, radii that put rows on either side, and a Ragged asked twice (its boxes
    kept from the first call)."""
    rng = np.random.default_rng(seed)
    rows = [rng.uniform(-20, 20, size=(int(rng.integers(0, 7)), 2)) for _ in range(int(rng.integers(1, 12)))]
    ragged = Ragged.from_rows(rows)
    for _ in range(3):
        point = rng.uniform(-25, 25, size=2)
        distances = ragged.distances(point, closed=closed)
        finite = distances[np.isfinite(distances)]
        for radius in [rng.uniform(0, 30), *finite[:3]]:  # a row's own distance: on the boundary, kept
            assert np.array_equal(ragged.within(point, float(radius), closed=closed), distances <= radius)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1))
def test_polyline_project_rows_equals_one_call_per_row(seed):
    """One point projected onto several rows of a CSR layout in one call: bit for bit ``polyline_project`` per row,
    rows of 2 to 40 points (with repeated points: zero-length segments), in any order and repeated."""
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(int(rng.integers(1, 8))):
        line = np.cumsum(rng.normal(0, 3, size=(int(rng.integers(2, 41)), 2)), axis=0)
        if rng.random() < 0.3:
            line = np.repeat(line, 2, axis=0)  # every segment followed by one of zero length
        rows.append(line)
    ragged = Ragged.from_rows(rows)
    which = rng.integers(0, len(rows), size=int(rng.integers(1, 10)))
    point = rng.uniform(-30, 30, size=2)
    arc, dist = polyline_project_rows(point, ragged.values, ragged.offsets, which)
    for k, r in enumerate(which):
        want_arc, want_dist = polyline_project(point, rows[r])
        assert arc[k] == want_arc and dist[k] == want_dist
