"""PDM-Closed's proposals as they were before the numba unroll (issue 14): the per-path, per-step leader search in
numpy with a Python loop over the proposals. Kept only as the reference that tests/test_pdm_closed_unroll.py and
benchmarks/bench_closed_loop.py compare the current :func:`policies.pdm_closed.proposals.proposals` against.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from policies.pdm_closed.obstacles import _EPS, Polygons
from policies.pdm_closed.path import PDMPath, drop_collinear
from policies.pdm_closed.proposals import (
    CORRIDOR_HORIZON,
    LATERAL_OFFSETS,
    NAVSIM,
    PROGRESS,
    REAR,
    SPEED,
    Obstacles,
    Proposals,
    Quirks,
    ego_box,
    idm_step,
    initially_ignored,
    search_frames,
    target_speeds,
)
from simbench import PACIFICA, Scene


def corridor_hits(polygons: Polygons, line: np.ndarray, half_width: float) -> np.ndarray:
    """Which polygons intersect the corridor along ``line`` buffered by ``half_width`` with square caps (numpy)."""
    hit = np.zeros(len(polygons), bool)
    line = drop_collinear(np.asarray(line, dtype=np.float64))
    lo, hi = line.min(axis=0) - 2 * half_width, line.max(axis=0) + 2 * half_width
    box_lo = np.where(polygons.mask[..., None], polygons.vertices, np.inf).min(axis=1)
    box_hi = np.where(polygons.mask[..., None], polygons.vertices, -np.inf).max(axis=1)
    near = np.flatnonzero(np.all((box_hi >= lo) & (box_lo <= hi), axis=1))
    if len(near) == 0:
        return hit
    polygons = Polygons(polygons.vertices[near], polygons.mask[near])
    found = polygons.distance_to_polyline(line) <= half_width
    for end, before in ((line[0], line[1]), (line[-1], line[-2])):
        direction = (end - before) / max(np.linalg.norm(end - before), _EPS)
        normal = np.array([-direction[1], direction[0]]) * half_width
        outward = direction * half_width
        cap = np.array([end + normal, end - normal, end - normal + outward, end + normal + outward])
        found |= polygons.distance_to_ring(cap) == 0.0
    hit[near] = found
    return hit


def in_corridor(obstacles: Obstacles, line: np.ndarray, half_width: float) -> np.ndarray:
    """``(F, N)`` which obstacles of each frame meet the corridor along ``line``."""
    n = len(obstacles.light)
    mask = np.tile(obstacles.polygons[0].mask, (len(obstacles.frames), 1))
    stacked = Polygons(np.concatenate([p.vertices for p in obstacles.polygons]), mask)
    return corridor_hits(stacked, line, half_width).reshape(len(obstacles.frames), n)


def legacy_obstacles(scene: Scene, frames: tuple[int, ...]) -> Obstacles:
    """``Obstacles.of`` with the centroids computed frame by frame."""
    obstacles = Obstacles.of(scene, frames)
    return dataclasses.replace(obstacles, centroids=np.stack([p.centroids() for p in obstacles.polygons]))


def leader_rows(obstacles: Obstacles, k: int, candidates: np.ndarray, path: PDMPath, x: np.ndarray, poses: np.ndarray,
                quirks: Quirks) -> np.ndarray:
    """Leader rows ``(J, 3)`` at search frame index ``k`` for proposals at arc lengths ``x`` and rear-axle poses ``(J, 3)``."""
    idx = np.flatnonzero(candidates)
    progress = path.project(obstacles.centroids[k, idx]) if len(idx) else np.zeros(0)
    polygons = obstacles.polygons[k]
    distance = Polygons(polygons.vertices[idx], polygons.mask[idx]).distance_to_rings(ego_box(poses))  # (n, J)
    out = np.zeros((len(x), 3))
    row = np.zeros(3)
    for j in range(len(x)):
        if not quirks.shared_leader_row:
            row = np.zeros(3)
        ahead = np.flatnonzero(progress > x[j])
        if len(ahead):
            nearest = ahead[int(np.argmin(distance[ahead, j]))]
            row[PROGRESS] = x[j] + distance[nearest, j]
            obstacle = idx[nearest]
            if not obstacles.light[obstacle]:
                row[SPEED] = obstacles.speed[obstacle] * np.cos(obstacles.heading[obstacle] - poses[j, 2])
        elif quirks.leader_at_path_end:
            row[PROGRESS], row[REAR] = path.length, PACIFICA.length / 2
        else:
            row[:] = (np.inf, 0.0, 0.0)
        out[j] = row
    return out


def unroll_path(scene: Scene, path: PDMPath, targets: np.ndarray, num_poses: int, obstacles: Obstacles, ignored: np.ndarray,
                quirks: Quirks = NAVSIM) -> np.ndarray:
    """Rear-axle poses ``(J, num_poses + 1, 3)`` of the IDM profiles ``targets`` along ``path``."""
    j = len(targets)
    x = np.full(j, path.project(scene.ego.pose[:2]))
    v = np.full(j, float(scene.ego.velocity[0]))
    poses = np.zeros((j, num_poses + 1, 3))
    poses[:, 0] = path.interpolate(x)
    leader = np.zeros((j, 3))
    ahead_line = path.substring(x[0], x[0] + abs(float(np.max(targets))) * CORRIDOR_HORIZON)
    candidates = in_corridor(obstacles, ahead_line, PACIFICA.width / 2) & ~ignored
    search = {t: k for k, t in enumerate(obstacles.frames)}
    for t in range(1, num_poses + 1):
        if t in search:
            leader = leader_rows(obstacles, search[t], candidates[search[t]], path, x, poses[:, t - 1], quirks)
        x, v = idm_step(x, v, leader, targets)
        poses[:, t] = path.interpolate(x)
    return poses


def legacy_proposals(scene: Scene, speed_limit: float, num_poses: int = 40, quirks: Quirks = NAVSIM) -> Proposals:
    """The 15 proposals, computed the old way."""
    centre = PDMPath.from_points(scene.map.centerline)
    paths = tuple(centre if offset == 0.0 else centre.parallel(offset) for offset in LATERAL_OFFSETS)
    targets = target_speeds(speed_limit)
    obstacles = legacy_obstacles(scene, search_frames(num_poses, quirks))
    ignored = initially_ignored(scene, legacy_obstacles(scene, (0,)))
    return Proposals(np.concatenate([unroll_path(scene, p, targets, num_poses, obstacles, ignored, quirks) for p in paths]))
