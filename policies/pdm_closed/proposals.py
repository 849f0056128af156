"""PDM-Closed's proposals: three paths (the centreline and parallels at +-1 m) x five IDM speed profiles.

IDM with NAVSIM's constants (gap 1 m, headway 1.5 s, 1.5 / 3.0 m/s^2, exponent 10, acceleration
clipped, forward Euler at 0.1 s, speed not clipped at 0), the leader searched every 2 steps among
obstacles in the driving corridor (the path ahead, half the ego's width to each side, as long as the
fastest target speed covers in 5 s): forecast agents and red lights (stopped).
"""

from __future__ import annotations

import numpy as np

from simbench import (
    PACIFICA,
    STEP,
    BoxCollider,
    PolygonIndex,
    Ragged,
    Scene,
    box_corners,
    polyline_poses,
    polyline_project,
    rear_axle_to_center,
    to_local,
)

SPEED_FRACTIONS = (0.2, 0.4, 0.6, 0.8, 1.0)
LATERAL_OFFSETS = (0.0, -1.0, 1.0)  # [m], positive to the left; the centreline first, as tuplan_garage (it wins ties)
MIN_GAP, HEADWAY, ACCEL, DECEL, EXPONENT = 1.0, 1.5, 1.5, 3.0, 10.0
LEADER_UPDATE_STEPS = 2
FALLBACK_SPEED = 15.0  # [m/s] when the lane has no speed limit


def offset_path(line: np.ndarray, offset: float) -> np.ndarray:
    """``line`` ``(C, 2)`` moved ``offset`` metres to its left (along heading + pi/2)."""
    tangent = np.gradient(line, axis=0)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-9)
    return line + offset * np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)


def idm_acceleration(speed, target, gap, leader_speed):
    """IDM with PDM-Closed's constants; ``gap`` [m] bumper to bumper (inf: no leader). Clipped to [-DECEL, ACCEL]."""
    free = 1.0 - (np.maximum(speed, 0.0) / np.maximum(target, 0.1)) ** EXPONENT
    desired = MIN_GAP + speed * HEADWAY + speed * (speed - leader_speed) / (2.0 * np.sqrt(ACCEL * DECEL))
    interaction = np.where(np.isfinite(gap), (np.maximum(desired, 0.0) / np.maximum(gap, 0.01)) ** 2, 0.0)
    return np.clip(ACCEL * (free - interaction), -DECEL, ACCEL)


def _obstacle_points(scene: Scene, frame: int):
    """Corners ``(M, 4, 2)`` and world velocities ``(M, 2)`` of the agents and red lights in ``frame``."""
    a = scene.agents
    f = min(frame, a.num_frames - 1)
    valid = a.valid[f]
    corners = box_corners(a.center[f, valid], a.heading[f, valid], a.length[valid], a.width[valid])
    velocity = a.velocity[f, valid]
    lights = scene.red_lights
    rings = (
        [lights.polygons[r] for r in np.flatnonzero(lights.active[min(f, len(lights.active) - 1)])] if lights.active.size else []
    )
    points = [c for c in corners] + [np.asarray(r) for r in rings]
    speeds = list(velocity) + [np.zeros(2)] * len(rings)
    return points, speeds


def densify(ring: np.ndarray, spacing: float = 0.25) -> np.ndarray:
    """Points along a closed ring's edges at most ``spacing`` metres apart (vertices included)."""
    ring = np.asarray(ring, dtype=np.float64)
    closed = np.vstack([ring, ring[:1]])
    pieces = []
    for a, b in zip(closed[:-1], closed[1:]):
        n = max(int(np.ceil(np.linalg.norm(b - a) / spacing)), 1)
        pieces.append(a + (b - a) * (np.arange(n)[:, None] / n))
    return np.concatenate(pieces)


def leaders(scene: Scene, paths: list[np.ndarray], ego_arc: np.ndarray, frame: int, length: float, ignore: set[int]):
    """The gap [m] from the ego's front to the nearest obstacle in each corridor ahead, and that obstacle's speed along the path.

    ``ego_arc`` ``(P, J)``: rear-axle arc of proposal j on path p. An obstacle is in the corridor when
    its outline (edges sampled every 0.25 m, so that a red-light polygon spanning the lane is seen)
    comes within half the ego's width of the path. Returns ``(gap, speed)``, each ``(P, J)``.
    """
    points, speeds = _obstacle_points(scene, frame)
    half_width = PACIFICA.width / 2
    gap = np.full(ego_arc.shape, np.inf)
    speed = np.zeros(ego_arc.shape)
    outlines = [densify(pts) if m not in ignore else None for m, pts in enumerate(points)]
    for p, line in enumerate(paths):
        front = ego_arc[p] + PACIFICA.front  # (J,)
        for m, outline in enumerate(outlines):
            if outline is None:
                continue
            arc, lateral = polyline_project(outline, line)
            arc = arc[lateral <= half_width]
            if len(arc) == 0:
                continue
            ahead = (arc[None, :] >= ego_arc[p][:, None]) & (arc[None, :] <= (front + length)[:, None])  # (J, K)
            nearest = np.where(ahead, arc[None, :], np.inf).min(axis=1)  # (J,)
            closer = nearest - front < gap[p]
            if not closer.any():
                continue
            heading = polyline_poses(line, np.array([float(nearest[closer].min())]))[0, 2]
            along = float(speeds[m] @ np.array([np.cos(heading), np.sin(heading)]))
            gap[p] = np.where(closer, np.maximum(nearest - front, 0.0), gap[p])
            speed[p] = np.where(closer, along, speed[p])
    return gap, speed


def proposals(scene: Scene, speed_limit: float, num_poses: int = 40) -> tuple[np.ndarray, list[np.ndarray]]:
    """Rear-axle proposal poses ``(15, num_poses, 3)`` in the ego frame at 0.1 s, path-major
    (paths in LATERAL_OFFSETS order x 5 speeds)."""
    ego = scene.ego
    centre = scene.map.centerline
    paths = [offset_path(centre, o) for o in LATERAL_OFFSETS]
    start_arc = np.array([polyline_project(ego.pose[:2], line)[0] for line in paths])
    limit = speed_limit if np.isfinite(speed_limit) and speed_limit > 0 else FALLBACK_SPEED
    targets = np.array(SPEED_FRACTIONS) * limit
    corridor = targets.max() * 5.0
    ignore = _initially_overlapping(scene)
    n_paths, n_speeds = len(paths), len(targets)
    arc = np.repeat(start_arc[:, None], n_speeds, axis=1)  # (3, 5) rear-axle arc
    v = np.full((n_paths, n_speeds), max(float(ego.velocity[0]), 0.0))
    out = np.zeros((n_paths, n_speeds, num_poses))
    gap = speed = None
    for k in range(num_poses):
        if k % LEADER_UPDATE_STEPS == 0:
            gap, speed = leaders(scene, paths, arc, k, corridor, ignore)
        a = idm_acceleration(v, targets[None], gap, speed)
        advance = v * STEP + 0.5 * a * STEP**2
        gap = gap - advance + speed * STEP
        v = v + a * STEP
        arc = arc + advance
        out[:, :, k] = arc
    poses = np.stack([polyline_poses(paths[p], out[p]) for p in range(n_paths)])  # (3, 5, K, 3)
    return to_local(poses.reshape(-1, num_poses, 3), ego.pose), paths


def _initially_overlapping(scene: Scene) -> set[int]:
    """Obstacles NAVSIM ignores: agents whose box overlaps the ego at t0, red lights the ego is fully inside."""

    points, _ = _obstacle_points(scene, 0)
    if not points:
        return set()
    a = scene.agents
    valid = a.valid[0]
    num_agents = int(valid.sum())
    center = rear_axle_to_center(scene.ego.pose, PACIFICA)
    ignore = set()
    if num_agents:
        hit = BoxCollider().overlaps(
            np.broadcast_to(center[:2], (num_agents, 2)),
            np.full(num_agents, center[2]),
            np.broadcast_to([PACIFICA.length, PACIFICA.width], (num_agents, 2)),
            a.center[0, valid],
            a.heading[0, valid],
            np.column_stack([a.length[valid], a.width[valid]]),
        )
        ignore |= set(np.flatnonzero(hit).tolist())
    if len(points) > num_agents:
        ego_box = box_corners(center[:2], center[2], PACIFICA.length, PACIFICA.width)
        index = PolygonIndex.build(Ragged.from_rows(points[num_agents:]))
        corner, light = index.contains(ego_box)
        counts = np.bincount(light, minlength=index.num_polygons)
        ignore |= {num_agents + int(k) for k in np.flatnonzero(counts == 4)}
    return ignore
