"""Scenes shaped like real NAVSIM ones, for benchmarks: a curved road with dense geometry and 45 agents.

Real scenes differ from ``common.grid_scene`` in what the scorer's cost scales with: the PDM
centreline has hundreds of densely sampled points (nuPlan's baseline paths), lane and area
polygons have hundreds to thousands of vertices, and 40-50 agents sit within the scoring radius.
``curved_scene`` builds that: an S-curved road (3 lanes each way, lanes cut every 50 m, roadblocks
every 100 m) with a side street at a rounded junction, a car park, a red light, and traffic.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from simbench.geometry import to_local
from simbench.scene.builder import lane_polygon, make_scene
from simbench.scene.record import (
    NUM_AGENT_FRAMES,
    AgentTracks,
    AgentType,
    AreaKind,
    Areas,
    Lanes,
    MapGeometry,
    Ragged,
    RedLights,
)
from simbench.states import STEP
from simbench.trajectory import Trajectory

LANE_WIDTH = 3.5  # [m]
FORWARD_LANES, ONCOMING_LANES = 3, 3
ROAD_START, ROAD_END = -120.0, 240.0  # [m] arc length along the road; the ego starts at 0
JUNCTION_AT = 70.0  # [m] arc length of the side street's junction
EGO_SPEED = 10.0  # [m/s]


class CurvedRoad:
    """An S-curved road's reference line (lane 0's centre), as poses at arc lengths ``s`` [m]."""

    def __init__(self, spacing: float = 0.05):
        self.s = np.arange(ROAD_START, ROAD_END + spacing, spacing)
        curvature = np.sin(2 * np.pi * self.s / 320.0) / 140.0  # [1/m], radius >= 140 m
        self.heading = np.concatenate([[0.0], np.cumsum(0.5 * (curvature[1:] + curvature[:-1]) * spacing)])
        self.heading -= np.interp(0.0, self.s, self.heading)
        step = np.stack([np.cos(self.heading), np.sin(self.heading)], axis=-1) * spacing
        xy = np.concatenate([[[0.0, 0.0]], np.cumsum(0.5 * (step[1:] + step[:-1]), axis=0)])
        self.xy = xy - np.array([np.interp(0.0, self.s, xy[:, 0]), np.interp(0.0, self.s, xy[:, 1])])

    def poses(self, s: np.ndarray, offset: np.ndarray | float = 0.0) -> np.ndarray:
        """World poses ``(..., 3)`` at arc lengths ``s`` and lateral offsets ``offset`` [m, left positive]."""
        s = np.asarray(s, dtype=np.float64)
        h = np.interp(s, self.s, self.heading)
        x = np.interp(s, self.s, self.xy[:, 0]) - np.sin(h) * offset
        y = np.interp(s, self.s, self.xy[:, 1]) + np.cos(h) * offset
        return np.stack(np.broadcast_arrays(x, y, h), axis=-1)

    def line(self, s0: float, s1: float, offset: float, spacing: float) -> np.ndarray:
        """Points ``(P, 2)`` from arc length ``s0`` to ``s1`` (either direction) at ``spacing`` [m]."""
        n = max(int(round(abs(s1 - s0) / spacing)), 1) + 1
        return self.poses(np.linspace(s0, s1, n), offset)[:, :2]


def _lane_offsets() -> list[tuple[float, bool]]:
    forward = [(k * LANE_WIDTH, True) for k in range(FORWARD_LANES)]
    return forward + [((FORWARD_LANES + k) * LANE_WIDTH, False) for k in range(ONCOMING_LANES)]


def _lanes(road: CurvedRoad, lane_length: float, spacing: float) -> tuple[Lanes, np.ndarray]:
    rows, polys, ids, route = [], [], [], []
    cuts = np.arange(ROAD_START, ROAD_END + 1e-9, lane_length)
    for k, (offset, forward) in enumerate(_lane_offsets()):
        for s0, s1 in zip(cuts[:-1], cuts[1:]):
            line = road.line(s0, s1, offset, spacing) if forward else road.line(s1, s0, offset, spacing)
            rows.append(line)
            polys.append(lane_polygon(line, LANE_WIDTH))
            ids.append(f"lane_{k}_{s0:.0f}")
            route.append(k == 0)
    # The side street: two lanes crossing the road at the junction, 60 m each way.
    at = road.poses(np.array(JUNCTION_AT), 0.5 * (FORWARD_LANES + ONCOMING_LANES - 1) * LANE_WIDTH)
    normal = np.array([-np.sin(at[2]), np.cos(at[2])])
    along = np.array([np.cos(at[2]), np.sin(at[2])])
    for side, sign in (("north", 1.0), ("south", -1.0)):
        for k, shift in enumerate((-0.5 * LANE_WIDTH, 0.5 * LANE_WIDTH)):
            t = np.linspace(12.0, 72.0, int(60 / spacing) + 1)[:, None]
            line = at[:2] + sign * t * normal + shift * along
            rows.append(line if k else line[::-1])
            polys.append(lane_polygon(rows[-1], LANE_WIDTH))
            ids.append(f"side_{side}_{k}")
            route.append(False)
    n = len(rows)
    lanes = Lanes(
        tuple(ids), Ragged.from_rows(rows), Ragged.from_rows(polys), np.full(n, LANE_WIDTH),
        Ragged.from_rows([[] for _ in range(n)], width=None, dtype=np.int64), np.array(route), np.zeros(n, bool),
        np.full(n, 13.9),
    )
    return lanes, np.flatnonzero(route)


def _rounded_square(center: np.ndarray, half: float, radius: float, per_corner: int) -> np.ndarray:
    corners = []
    for k, (sx, sy) in enumerate(((1, 1), (-1, 1), (-1, -1), (1, -1))):
        a = np.linspace(0, np.pi / 2, per_corner) + k * np.pi / 2
        c = center + np.array([sx, sy]) * (half - radius)
        corners.append(c + radius * np.stack([np.cos(a), np.sin(a)], axis=-1))
    return np.concatenate(corners)


def _areas(road: CurvedRoad, spacing: float) -> Areas:
    rows, kinds = [], []
    right = -0.5 * LANE_WIDTH
    middle = (FORWARD_LANES - 0.5) * LANE_WIDTH
    left = (FORWARD_LANES + ONCOMING_LANES - 0.5) * LANE_WIDTH
    junction = (JUNCTION_AT - 12.0, JUNCTION_AT + 12.0)
    cuts = [ROAD_START, -20.0, junction[0], junction[1], 140.0, ROAD_END]
    for s0, s1 in zip(cuts[:-1], cuts[1:]):
        if (s0, s1) == junction:
            continue
        for lo, hi in ((right, middle), (middle, left)):  # one roadblock per direction
            rows.append(np.concatenate([road.line(s0, s1, lo, spacing), road.line(s1, s0, hi, spacing)]))
            kinds.append(AreaKind.ROADBLOCK)
    at = road.poses(np.array(JUNCTION_AT), 0.5 * (right + left))
    rows.append(_rounded_square(at[:2], 13.0, 4.0, 64))
    kinds.append(AreaKind.INTERSECTION)
    normal = np.array([-np.sin(at[2]), np.cos(at[2])])
    for sign in (1.0, -1.0):  # the side street's roadblocks
        a, b = at[:2] + sign * 12.5 * normal, at[:2] + sign * 72.0 * normal
        t = np.linspace(0.0, 1.0, int(60 / spacing) + 1)[:, None]
        across = np.array([np.cos(at[2]), np.sin(at[2])]) * LANE_WIDTH
        edge = a + t * (b - a)
        rows.append(np.concatenate([edge - across, (edge + across)[::-1]]))
        kinds.append(AreaKind.ROADBLOCK)
    # A car park beside the road, with a wiggly outline of about 1,500 vertices.
    park = road.poses(np.array(20.0), -30.0)
    a = np.linspace(0, 2 * np.pi, 1500, endpoint=False)
    r = 20.0 + 1.5 * np.sin(7 * a)
    rows.append(park[:2] + np.stack([r * np.cos(a), r * np.sin(a)], axis=-1))
    kinds.append(AreaKind.CARPARK)
    return Areas(tuple(f"area_{k}" for k in range(len(rows))), np.array(kinds, np.int8), Ragged.from_rows(rows))


def _agents(road: CurvedRoad, num_agents: int, rng: np.random.Generator) -> AgentTracks:
    """Traffic along the lanes (10 m or more apart; in the ego's lane only a lead 32 m ahead), a few parked
    cars and cones on the right edge, and pedestrians walking beside the road."""
    t = np.arange(NUM_AGENT_FRAMES) * STEP
    kinds, lengths, widths, centers, headings, velocities = [], [], [], [], [], []
    placed: list[tuple[int, float]] = []
    lanes = _lane_offsets()

    def add(kind, length, width, poses, speed):
        kinds.append(kind)
        lengths.append(length)
        widths.append(width)
        centers.append(poses[:, :2])
        headings.append(poses[:, 2])
        velocities.append(speed * np.stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])], axis=-1))

    for k in range(3):  # parked cars and cones on the right edge ahead
        s = 30.0 + 25.0 * k
        add(AgentType.VEHICLE, 4.6, 1.9, np.repeat(road.poses(np.array([s]), -2.6), len(t), axis=0), 0.0)
        add(AgentType.STATIC, 0.5, 0.5, np.repeat(road.poses(np.array([s - 6.0]), -1.9), len(t), axis=0), 0.0)
    for k in range(3):  # pedestrians on the left verge
        s = 15.0 + 20.0 * k + t * 1.3 * (-1) ** k
        add(AgentType.PEDESTRIAN, 0.6, 0.6, road.poses(s, (FORWARD_LANES + ONCOMING_LANES) * LANE_WIDTH), 1.3)
    add(AgentType.VEHICLE, 4.8, 1.9, road.poses(32.0 + 9.0 * t), 9.0)  # the lead in the ego's lane
    placed.append((0, 32.0))
    while len(kinds) < num_agents:
        lane = int(rng.integers(len(lanes)))
        offset, forward = lanes[lane]
        s0 = rng.uniform(-60.0, 120.0)
        if any(l == lane and abs(a - s0) < 10.0 for l, a in placed) or (lane == 0 and -15.0 < s0 < 45.0):
            continue
        placed.append((lane, s0))
        speed = rng.uniform(3.0, 13.0)
        poses = road.poses(s0 + (speed if forward else -speed) * t, offset)
        if not forward:
            poses[:, 2] += np.pi
        add(AgentType.VEHICLE, rng.uniform(4.2, 5.2), rng.uniform(1.8, 2.1), poses, speed)
    n = len(kinds)
    return AgentTracks(
        tuple(f"agent_{k}" for k in range(n)), np.array(kinds, np.int8), np.array(lengths), np.array(widths),
        np.stack(centers, axis=1), np.stack(headings, axis=1), np.stack(velocities, axis=1),
        np.ones((NUM_AGENT_FRAMES, n), bool),
    )


def _along_road(road: CurvedRoad, ego: np.ndarray, speed: float, offset: float = 0.0) -> Trajectory:
    t = np.arange(1, 9) * 0.5
    return Trajectory(to_local(road.poses(speed * t, offset), ego)[None])


def curved_scene(num_agents: int = 45, centerline_spacing: float = 0.5, polygon_spacing: float = 0.5, seed: int = 0):
    """A representative scene: the PDM centreline (lane 0, ``centerline_spacing`` m apart: ~720 points),
    lanes of ~200 vertices, roadblocks of 300-700, a junction, a 1,500-vertex car park, ``num_agents`` agents."""
    rng = np.random.default_rng(seed)
    road = CurvedRoad()
    lanes, route = _lanes(road, 50.0, polygon_spacing)
    centerline = road.line(ROAD_START, ROAD_END, 0.0, centerline_spacing)
    map_ = MapGeometry(lanes, _areas(road, polygon_spacing), route, centerline)
    ego = road.poses(np.array(0.0))
    at = road.poses(np.array(JUNCTION_AT - 20.0), 0.0)
    light = np.array([[-2.0, -1.75], [2.0, -1.75], [2.0, 1.75], [-2.0, 1.75]])
    c, s = np.cos(at[2]), np.sin(at[2])
    ring = at[:2] + light @ np.array([[c, s], [-s, c]])
    active = np.zeros((NUM_AGENT_FRAMES, 1), bool)
    active[25:] = True
    scene = make_scene(
        map_, ego_x=ego[0], ego_y=ego[1], ego_heading=ego[2], ego_speed=EGO_SPEED,
        reference=_along_road(road, ego, EGO_SPEED), human=_along_road(road, ego, 0.9 * EGO_SPEED, 0.3),
        red_lights=RedLights(("tl_0",), Ragged.from_rows([ring]), active), scene_id=f"curved-{num_agents}",
    )
    return dataclasses.replace(scene, agents=_agents(road, num_agents, rng)).validate()


def road_plans(scene, g: int, seed: int = 1) -> Trajectory:
    """``g`` plans a planner might propose here: along the curved road at 0.3-1.3x the ego's speed,
    drifting to lateral offsets between -2 and +5 m (off the road, across lanes), with noise."""
    rng = np.random.default_rng(seed)
    road = CurvedRoad()
    t = np.arange(1, 9) * 0.5
    speed = rng.uniform(0.3, 1.3, size=(g, 1)) * EGO_SPEED
    ramp = np.clip(t / 3.0, 0.0, 1.0)
    offset = rng.uniform(-2.0, 5.0, size=(g, 1)) * ramp * ramp * (3 - 2 * ramp) + rng.normal(0.0, 0.05, size=(g, 8))
    poses = road.poses(speed * t, offset)
    poses[..., 2] += rng.normal(0.0, 0.01, size=(g, 8))
    return Trajectory(to_local(poses, scene.ego.pose))
