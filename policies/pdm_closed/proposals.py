"""PDM-Closed's proposals (NAVSIM's ``PDMGenerator``): three paths x five IDM speed profiles, unrolled at 0.1 s.

Each proposal advances along its path with IDM (NAVSIM's ``BatchIDMPolicy.propagate``): the desired gap
s* = g0 + v T + v (v - v_l) / (2 sqrt(a b)), the gap s = max(x_l - x - l_r, g0) (g0 = 1 m also clamps it),
a = a_max (1 - (v / v0)^10 - (s* / s)^2) clipped to [-b, a_max], then forward Euler: x += v dt, v += a dt (speed
not clipped at 0). The leader row (x_l its arc length, v_l its speed along the ego, l_r its rear length) comes
from ``PDMGenerator._update_leading_agents``:

- it is searched at even steps only, among the obstacles of that step's forecast that intersect the path's
  driving corridor (the path ahead of the ego's start, as long as the fastest target speed covers in 5 s,
  buffered by half the ego's width with square caps), from each proposal's previous state; odd steps keep the
  row before, so the leader holds still between searches;
- an obstacle leads once its centroid's arc length passes the ego's rear axle; the nearest by the distance
  between the ego's box and the obstacle's polygon wins (0 while the ego is inside a red light's polygon, so it
  stops there), and x_l is the ego's arc length plus that distance;
- v_l is an agent's speed projected on the ego's heading, 0 for static objects; a red light sets none.

Three of NAVSIM's behaviours look like bugs. They are reproduced by default (:data:`NAVSIM`) and corrected by
:data:`CORRECTED`; docs/metrics.md (PDM-Closed) measures what each changes.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from policies.pdm_closed.obstacles import Polygons, corridor_hits, ring_distance
from policies.pdm_closed.path import MIN_DISTANCE, PDMPath
from policies.pdm_closed.unroll import unroll
from simbench import PACIFICA, STEP, AgentType, Scene, box_corners, rear_axle_to_center, to_local

SPEED_FRACTIONS = (0.2, 0.4, 0.6, 0.8, 1.0)
LATERAL_OFFSETS = (0.0, -1.0, 1.0)  # [m], positive to the left; the centreline first, as NAVSIM (it wins ties)
MIN_GAP, HEADWAY, ACCEL, DECEL, EXPONENT = 1.0, 1.5, 1.5, 3.0, 10.0
LEADER_UPDATE_STEPS = 2
FALLBACK_SPEED = 15.0  # [m/s] target speed when the lane has no speed limit
CORRIDOR_HORIZON = 5.0  # [s] at the fastest target speed: NAVSIM's 50-pose output trajectory
PROGRESS, SPEED, REAR = 0, 1, 2  # the leader row (NAVSIM's LeadingAgentIndex)
_IDM = (MIN_GAP, HEADWAY, ACCEL, DECEL, EXPONENT, 2.0 * np.sqrt(ACCEL * DECEL), STEP)  # unroll's constants


@dataclass(frozen=True, slots=True)
class Quirks:
    """NAVSIM behaviours that look like bugs; True reproduces each.

    ``unfilled_first_leader``: step 1 copies the never-filled row of step 0 (a leader at arc length 0), so the
    gap clamps to 1 m and the ego brakes hard for 0.1 s; corrected, step 1 searches for the real leader.
    ``leader_at_path_end``: with nothing ahead, a stopped leader at the end of the path, half an ego length
    behind it; corrected, no leader (an open road).
    ``shared_leader_row``: one row is filled for the five proposals of a path in turn, so a field one proposal
    does not set (a red light's speed, a leader's rear length) keeps the previous proposal's value; corrected,
    each proposal gets a fresh row.
    """

    unfilled_first_leader: bool = True
    leader_at_path_end: bool = True
    shared_leader_row: bool = True


NAVSIM = Quirks()
CORRECTED = Quirks(unfilled_first_leader=False, leader_at_path_end=False, shared_leader_row=False)


@dataclass(frozen=True, slots=True)
class Proposals:
    """World-frame rear-axle poses ``(15, K + 1, 3)`` at t = 0, 0.1, ... s, path-major (LATERAL_OFFSETS order x
    SPEED_FRACTIONS): pose 0 is each path's point beside the ego, where NAVSIM's tracker reference starts."""

    poses: np.ndarray

    def in_ego_frame(self, ego_pose: np.ndarray) -> np.ndarray:
        return to_local(self.poses, ego_pose)


def idm_step(x, v, leader: np.ndarray, target, dt: float = STEP) -> tuple[np.ndarray, np.ndarray]:
    """One IDM step for arc lengths ``x`` and speeds ``v`` ``(J,)`` behind leader rows ``(J, 3)``."""
    s_star = MIN_GAP + v * HEADWAY + v * (v - leader[:, SPEED]) / (2.0 * np.sqrt(ACCEL * DECEL))
    gap = np.maximum(leader[:, PROGRESS] - x - leader[:, REAR], MIN_GAP)
    a = np.clip(ACCEL * (1.0 - (v / target) ** EXPONENT - (s_star / gap) ** 2), -DECEL, ACCEL)
    return x + dt * v, v + dt * a


@dataclass(frozen=True, slots=True)
class Obstacles:
    """The forecast's agents and the red lights at the search steps: polygons per step, and per obstacle whether it is a
    light, its t0 speed [m/s] (0 for static objects and lights) and box heading [rad]. Agents come first, then lights."""

    frames: tuple[int, ...]
    polygons: tuple[Polygons, ...]  # one per frame, the same N obstacles in the same order
    centroids: np.ndarray  # (F, N, 2)
    light: np.ndarray  # (N,)
    speed: np.ndarray  # (N,)
    heading: np.ndarray  # (N,)

    @classmethod
    def of(cls, scene: Scene, frames: tuple[int, ...]) -> Obstacles:
        a = scene.agents
        valid = a.valid[0]  # the forecast holds every agent in every frame
        f = np.minimum(np.asarray(frames), a.num_frames - 1)
        boxes = box_corners(a.center[f][:, valid], a.heading[f][:, valid], a.length[valid], a.width[valid])  # (F, n, 4, 2)
        lights = scene.red_lights
        red = np.flatnonzero(lights.active[0]) if lights.active.size else np.zeros(0, int)
        rings = Polygons.from_rings([np.asarray(lights.polygons[k]) for k in red] or [np.zeros((4, 2))])
        m = max(4, rings.vertices.shape[1])
        vertices = np.zeros((len(frames), int(valid.sum()) + len(red), m, 2))
        vertices[:, : boxes.shape[1], :4], vertices[:, : boxes.shape[1], 4:] = boxes, boxes[:, :, :1]
        padding = np.repeat(rings.vertices[:, :1], m - rings.vertices.shape[1], 1)
        vertices[:, boxes.shape[1] :] = np.concatenate([rings.vertices, padding], 1)[: len(red)]
        mask = np.zeros(vertices.shape[1:3], bool)
        mask[: boxes.shape[1], :4] = True
        mask[boxes.shape[1] :, : rings.mask.shape[1]] = rings.mask[: len(red)]
        polygons = tuple(Polygons(v, mask) for v in vertices)
        n = vertices.shape[1]
        centroids = Polygons(vertices.reshape(-1, m, 2), np.tile(mask, (len(frames), 1))).centroids().reshape(len(frames), n, 2)
        speed = np.linalg.norm(a.velocity[0, valid], axis=1)
        speed[a.kind[valid] == AgentType.STATIC] = 0.0
        return cls(
            tuple(frames), polygons, centroids,
            np.concatenate([np.zeros(boxes.shape[1], bool), np.ones(len(red), bool)]),
            np.concatenate([speed, np.zeros(len(red))]), np.concatenate([a.heading[0, valid], np.zeros(len(red))]),
        )

    def at(self, frames: slice) -> Obstacles:
        """The same obstacles at a slice of the frames."""
        return Obstacles(self.frames[frames], self.polygons[frames], self.centroids[frames], self.light, self.speed,
                         self.heading)

    def in_corridor(self, line: np.ndarray, half_width: float) -> np.ndarray:
        """``(F, N)`` which obstacles of each frame meet the corridor along ``line`` (one query for every frame)."""
        n = len(self.light)
        mask = np.tile(self.polygons[0].mask, (len(self.frames), 1))
        stacked = Polygons(np.concatenate([p.vertices for p in self.polygons]), mask)
        return corridor_hits(stacked, line, half_width).reshape(len(self.frames), n)


def ego_box(pose: np.ndarray) -> np.ndarray:
    """The ego's box ``(..., 4, 2)`` at rear-axle poses ``(..., 3)`` (nuPlan's ``CarFootprint.build_from_rear_axle``)."""
    center = rear_axle_to_center(pose, PACIFICA)
    return box_corners(center[..., :2], center[..., 2], PACIFICA.length, PACIFICA.width)


def initially_ignored(scene: Scene, obstacles: Obstacles) -> np.ndarray:
    """Obstacles NAVSIM drops (``PDMObservation.collided_track_ids``): agents whose box meets the ego's at t0, and red
    lights whose polygon holds the whole ego box. ``(N,)`` bool; ``obstacles`` must start at frame 0."""
    polygons = obstacles.polygons[0]
    box = ego_box(scene.ego.pose)
    touching = np.array([ring_distance(ring, box) == 0.0 for ring in polygons.vertices], bool)
    within = polygons.contains(box).all(axis=1)
    return np.where(obstacles.light, within, touching)


def search_frames(num_poses: int, quirks: Quirks) -> tuple[int, ...]:
    """The steps at which the leader is searched: every LEADER_UPDATE_STEPS-th, and step 1 when corrected."""
    first = 1 if not quirks.unfilled_first_leader else LEADER_UPDATE_STEPS
    return tuple(t for t in range(first, num_poses + 1) if t % LEADER_UPDATE_STEPS == 0 or t == 1)


def unroll_paths(
    scene: Scene, paths: tuple[PDMPath, ...], targets: np.ndarray, num_poses: int, obstacles: Obstacles, ignored: np.ndarray,
    quirks: Quirks = NAVSIM, padded: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Rear-axle poses ``(P * J, num_poses + 1, 3)``, path-major, of the IDM profiles ``targets`` [m/s] ``(J,)`` along
    each of ``paths``, all proposals advanced together by the compiled :func:`.unroll.unroll`.

    ``obstacles`` at :func:`search_frames`; ``ignored`` ``(N,)`` the obstacles NAVSIM drops; ``padded``: the paths'
    :func:`_padded` arrays, where the caller keeps them."""
    reach = abs(float(np.max(targets))) * CORRIDOR_HORIZON
    f, n = len(obstacles.frames), len(obstacles.light)
    points = np.vstack([scene.ego.pose[None, :2], obstacles.centroids.reshape(-1, 2)])  # projected together: one index
    x0 = np.zeros(len(paths))
    candidates = np.zeros((len(paths), f, n), bool)
    progress = np.zeros((len(paths), f, n))
    for p, path in enumerate(paths):
        arc = path.project(points)
        x0[p], progress[p] = arc[0], arc[1:].reshape(f, n)
        candidates[p] = obstacles.in_corridor(path.substring(x0[p], x0[p] + reach), PACIFICA.width / 2) & ~ignored
    search = np.full(num_poses + 1, -1, np.int64)
    for k, t in enumerate(obstacles.frames):
        if t <= num_poses:
            search[t] = k
    vertices = np.stack([polygons.vertices for polygons in obstacles.polygons])
    padded = _padded(paths) if padded is None else padded
    return unroll(
        *padded, x0, float(scene.ego.velocity[0]), np.asarray(targets, dtype=np.float64), search, vertices, candidates,
        progress, obstacles.light, obstacles.speed, obstacles.heading, quirks.shared_leader_row, quirks.leader_at_path_end,
        PACIFICA.rear_axle_to_center, PACIFICA.length, PACIFICA.width, MIN_DISTANCE, _IDM,
    )


def unroll_path(
    scene: Scene, path: PDMPath, targets: np.ndarray, num_poses: int, obstacles: Obstacles, ignored: np.ndarray,
    quirks: Quirks = NAVSIM,
) -> np.ndarray:
    """Rear-axle poses ``(J, num_poses + 1, 3)`` of the IDM profiles ``targets`` [m/s] ``(J,)`` along ``path``."""
    return unroll_paths(scene, (path,), targets, num_poses, obstacles, ignored, quirks)


def _padded(paths: tuple[PDMPath, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The paths' arc lengths ``(P, C)`` and vertex poses ``(P, C, 3)`` padded to the longest, and their lengths ``(P,)``."""
    counts = np.array([len(path.progress) for path in paths], np.int64)
    progress = np.zeros((len(paths), counts.max()))
    poses = np.zeros((len(paths), counts.max(), 3))
    for p, path in enumerate(paths):
        progress[p, : counts[p]], poses[p, : counts[p]] = path.progress, path.poses
    return progress, poses, counts


def clear_route_caches() -> None:
    """Forget the route paths (and their padded arrays) kept between replans: a planner then starts as on a new route."""
    _route_paths.cache_clear()
    _route_padded.cache_clear()


@functools.lru_cache(maxsize=8)
def _route_paths(centerline: bytes) -> tuple[PDMPath, ...]:
    """The three paths (LATERAL_OFFSETS) along a route centreline given as its float64 bytes: they stay the same
    between an episode's replans, so they are built once."""
    centre = PDMPath.from_points(np.frombuffer(centerline, dtype=np.float64).reshape(-1, 2))
    return tuple(centre if offset == 0.0 else centre.parallel(offset) for offset in LATERAL_OFFSETS)


@functools.lru_cache(maxsize=8)
def _route_padded(centerline: bytes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_padded` of :func:`_route_paths`, kept as they are (read-only): the same at every replan of a route."""
    out = _padded(_route_paths(centerline))
    for a in out:
        a.setflags(write=False)
    return out


def route_paths(centerline: np.ndarray) -> tuple[PDMPath, ...]:
    """PDM-Closed's three paths along ``centerline`` ``(C, 2)`` (the centre, then LATERAL_OFFSETS), cached by content."""
    return _route_paths(np.ascontiguousarray(centerline, dtype=np.float64).tobytes())


def target_speeds(speed_limit: float) -> np.ndarray:
    """The five IDM target speeds [m/s]: fractions of the lane's limit, or of FALLBACK_SPEED without one."""
    limit = speed_limit if np.isfinite(speed_limit) else FALLBACK_SPEED
    return np.array(SPEED_FRACTIONS) * limit


def proposals(scene: Scene, speed_limit: float, num_poses: int = 40, quirks: Quirks = NAVSIM) -> Proposals:
    """PDM-Closed's 15 proposals in ``scene`` (its forecast) for the lane's ``speed_limit`` [m/s] (NaN: none known)."""
    targets = target_speeds(speed_limit)
    both = Obstacles.of(scene, (0,) + search_frames(num_poses, quirks))  # t0's (what NAVSIM drops) and the search steps'
    obstacles, ignored = both.at(slice(1, None)), initially_ignored(scene, both.at(slice(0, 1)))
    line = np.ascontiguousarray(scene.map.centerline, dtype=np.float64).tobytes()
    return Proposals(unroll_paths(scene, _route_paths(line), targets, num_poses, obstacles, ignored, quirks,
                                  _route_padded(line)))


__all__ = [
    "CORRECTED",
    "LATERAL_OFFSETS",
    "NAVSIM",
    "Obstacles",
    "SPEED_FRACTIONS",
    "Proposals",
    "Quirks",
    "clear_route_caches",
    "ego_box",
    "idm_step",
    "initially_ignored",
    "proposals",
    "route_paths",
    "search_frames",
    "target_speeds",
    "unroll_path",
    "unroll_paths",
]
