"""The scorer's hot paths as they were before the compiled indexes, kept to time the old code path as a baseline.

``legacy_path()`` patches them back in for the duration of a ``with`` block: earcut's triangles without
the Delaunay flips, the numpy point-in-triangle queries, the numpy broad phase and the brute-force
projection. Indexes must be built inside the block too (the triangulation is part of the index).
Also NC's and TTC's contact classification and multiple-lanes test as numpy calls, and the contact sweep
posing every candidate's boxes up front. Results are bit-identical to the current path (``bench_scoring.py``
and ``tests/test_contact_kernels.py`` check it), only slower.
"""

from __future__ import annotations

import contextlib

import fcl
import numpy as np
from projection_brute_force import polyline_project_brute_force

import simbench.metrics as metrics
import simbench.metrics.rollout as rollout_module
import simbench.scene.index as scene_index
import simbench.scene.polygon_index as polygon_index
from simbench.collision import rotations
from simbench.geometry import PolylineIndex, segment_hits_box
from simbench.metrics.base import NO_VIOLATION, MetricResult
from simbench.metrics.collision import AHEAD_ANGLE, BEHIND_ANGLE, STOPPED_SPEED, agent_mask
from simbench.metrics.rollout import EgoRollout
from simbench.metrics.ttc import STOPPED_SPEED as TTC_STOPPED_SPEED
from simbench.metrics.ttc import _shifted_boxes, _slots
from simbench.scene.polygon_index import PolygonIndex
from simbench.scene.record import AgentType
from simbench.states import STEP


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


def candidate_pairs(ego_center, ego_heading, ego_half, agent_center, agent_heading, agent_half, agent_valid, agent_box=None,
                    ego_trig=None, agent_trig=None):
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


def relative_angle(rear_axle: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Angle [rad, 0..pi] between the heading of rear-axle poses ``(K, 3)`` and the vector to ``target`` ``(K, 2)``."""
    d = target - rear_axle[:, :2]
    norm = np.linalg.norm(d, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = (d[:, 0] * np.cos(rear_axle[:, 2]) + d[:, 1] * np.sin(rear_axle[:, 2])) / norm
    return np.arccos(np.clip(cos, -1.0, 1.0))  # NaN (never ahead or behind) for a coincident centre



def multiple_lanes_at(self: EgoRollout, g: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(K,) bool at states (g, t): corners in more than one lane, and no lane holds all four (numpy)."""
    if len(g) == 0:
        return np.zeros(0, bool)
    states, inverse = np.unique(g * self.states.shape[1] + t, return_inverse=True)
    gu, tu = np.divmod(states, self.states.shape[1])
    point, lane = self.index.lanes.contains(self.corners[gu, tu].reshape(-1, 2))
    num_lanes = max(self.index.lanes.num_polygons, 1)
    key, corner_count = np.unique((point // 4) * num_lanes + lane, return_counts=True)
    state = key // num_lanes
    touched = np.bincount(state, minlength=len(states))
    full = np.zeros(len(states), bool)
    full[state[corner_count == 4]] = True
    return ((touched > 1) & ~full)[inverse.reshape(-1)]


def classify_contacts(rollout, index, g, t, n):
    """NC's classification of candidates (g, t, n) as numpy calls: at fault, and the value of such a hit."""
    agents = index.scene.agents
    static = agents.kind[n] == AgentType.STATIC
    ego_stopped = rollout.speed[g, t] <= STOPPED_SPEED
    track_stopped = static | (index.agent_first_speed[n] <= STOPPED_SPEED)
    behind = relative_angle(rollout.states[g, t, :3], agents.center[t, n]) > BEHIND_ANGLE
    corners = rollout.corners[g, t]
    front = segment_hits_box(
        corners[:, 0], corners[:, 3], agents.center[t, n], agents.heading[t, n], agents.length[n], agents.width[n]
    )
    lateral = ~ego_stopped & ~track_stopped & ~behind & ~front
    lateral_at_fault = rollout.non_drivable[g, t].copy()
    lateral_at_fault[lateral] |= rollout.multiple_lanes_at(g[lateral], t[lateral])
    at_fault = ~ego_stopped & (track_stopped | (~behind & (front | lateral_at_fault)))
    return at_fault, np.where(static, 0.5, 0.0)


def sweep_contacts(collider, num_proposals, g, step, agent, ego_center, ego_heading, ego_size, agent_center,
                   agent_heading, agent_objects, infraction, penalty):
    """The contact sweep with every candidate's boxes posed up front."""
    value = np.ones(num_proposals)
    first = np.full(num_proposals, NO_VIOLATION, dtype=np.int64)
    if len(g) == 0:
        return value, first
    floor = penalty.min()
    objects, which = agent_objects[0], agent_objects[1][agent].tolist()
    ego = collider._object(0, float(ego_size[0]), float(ego_size[1]))
    r_ego, r_agent = rotations(ego_heading), rotations(agent_heading)
    t_ego = np.column_stack([ego_center, np.zeros(len(g))])
    t_agent = np.column_stack([agent_center, np.zeros(len(g))])
    ignored: set[tuple[int, int]] = set()
    decided = [False] * num_proposals
    for k in range(len(g)):
        gk = int(g[k])
        if decided[gk] or (gk, int(agent[k])) in ignored:
            continue
        ego.setRotation(r_ego[k])
        ego.setTranslation(t_ego[k])
        ob = objects[which[k]]
        ob.setRotation(r_agent[k])
        ob.setTranslation(t_agent[k])
        if fcl.collide(ego, ob, collider._request, fcl.CollisionResult()) == 0:
            continue
        if infraction[k]:
            value[gk] = min(value[gk], penalty[k])
            if first[gk] == NO_VIOLATION:
                first[gk] = step[k]
            decided[gk] = value[gk] <= floor
        else:
            ignored.add((gk, int(agent[k])))
    return value, first


def no_at_fault_collision(rollout, index, drop_initial_overlaps=False):
    """NC with the numpy classification."""
    g_count, t_count = rollout.states.shape[:2]
    center, heading = rollout.center[..., :2], rollout.center[..., 2]
    g, t, n = index.candidates(center, heading, np.arange(t_count), agent_mask(index, drop_initial_overlaps))
    if len(g) == 0:
        return MetricResult(np.ones(g_count), np.full(g_count, NO_VIOLATION, dtype=np.int64))
    agents = index.scene.agents
    at_fault, penalty = classify_contacts(rollout, index, g, t, n)
    value, first = sweep_contacts(index.boxes, g_count, g, t, n, center[g, t], heading[g, t], index.ego_size,
                                  agents.center[t, n], agents.heading[t, n], _agent_objects(index), at_fault, penalty)
    return MetricResult(value, first)


def time_to_collision(rollout, index, truncate=0, drop_initial_overlaps=False):
    """TTC with the numpy classification."""
    g_count, t_count = rollout.states.shape[:2]
    times, offsets, frames = _slots(max(t_count - truncate, 0))
    center, heading, speed, _, _ = _shifted_boxes(rollout.center, rollout.speed, rollout.cos_heading, rollout.sin_heading,
                                                  times, offsets, STEP)
    g, s, n = index.candidates(center, heading, frames, agent_mask(index, drop_initial_overlaps))
    moving = speed[g, s] >= TTC_STOPPED_SPEED
    if not moving.any():
        return MetricResult(np.ones(g_count), np.full(g_count, NO_VIOLATION, dtype=np.int64))
    g, s, n = g[moving], s[moving], n[moving]
    t = times[s]
    agents = index.scene.agents
    frame = frames[s]
    angle = relative_angle(rollout.states[g, t, :3], agents.center[frame, n])
    ahead, behind = angle < AHEAD_ANGLE, angle > BEHIND_ANGLE
    side = ~ahead & ~behind
    risky_area = rollout.non_drivable[g, t].copy()
    risky_area[side] |= rollout.multiple_lanes_at(g[side], t[side]) | rollout.rear_axle_in_intersection_at(g[side], t[side])
    infraction = ahead | (risky_area & ~behind)
    value, first = sweep_contacts(
        index.boxes, g_count, g, t, n, center[g, s], heading[g, s], index.ego_size,
        agents.center[frame, n], agents.heading[frame, n], _agent_objects(index), infraction, np.zeros(len(g)),
    )
    return MetricResult(value, first)


def ego_areas(index, corners, center, intersections: bool, projection: bool) -> tuple[np.ndarray, np.ndarray]:
    """:func:`simbench.metrics.rollout.ego_areas` as one query call each (which the legacy path makes numpy's)."""
    g, t = center.shape[:2]
    centers = center[..., :2].reshape(-1, 2)
    flags = np.zeros((3, g, t), bool)
    flags[0] = ~index.drivable.contains_any(corners.reshape(-1, 2)).reshape(g * t, 4).all(axis=1).reshape(g, t)
    flags[1] = ~index.lanes.contains_any(centers, index.scene.map.lanes.on_route).reshape(g, t)
    if intersections:
        flags[2] = index.intersections.contains_any(centers).reshape(g, t)
    arc_distance = np.stack(index.centerline.project(center[..., :2] if projection else center[:, [0, -1], :2]))
    return flags, arc_distance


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
        (EgoRollout, "multiple_lanes_at", EgoRollout.multiple_lanes_at),
        (rollout_module, "ego_areas", rollout_module.ego_areas),
        (rollout_module, "ego_areas_and_state_metrics", rollout_module.ego_areas_and_state_metrics),
        (metrics, "no_at_fault_collision", metrics.no_at_fault_collision),
        (metrics, "time_to_collision", metrics.time_to_collision),
    ]
    polygon_index.delaunay_flips = lambda ring, faces: faces
    polygon_index._ring_faces = polygon_index._ring_faces.__wrapped__  # uncached: the cache holds flipped triangles
    PolygonIndex.contains, PolygonIndex.contains_any = contains, contains_any
    PolylineIndex.project = project
    scene_index.candidate_pairs = candidate_pairs
    EgoRollout.multiple_lanes_at = multiple_lanes_at
    rollout_module.ego_areas = ego_areas
    # No state metrics from the build: each metric computes its own, as before the fused call.
    rollout_module.ego_areas_and_state_metrics = lambda index, corners, center, intersections, projection, *_: (
        *ego_areas(index, corners, center, intersections, projection), {})
    metrics.no_at_fault_collision, metrics.time_to_collision = no_at_fault_collision, time_to_collision
    try:
        yield
    finally:
        for owner, name, value in saved:
            setattr(owner, name, value)


def _agent_objects(index):
    """FCL boxes per distinct agent size and each agent's box index (what the SceneIndex held before it posed agents once)."""
    agents = index.scene.agents
    return index.boxes.objects_for_sizes(1, np.column_stack([agents.length, agents.width]))
