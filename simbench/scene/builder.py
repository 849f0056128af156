"""Small scenes in a few lines of code: straight multi-lane roads, junction squares, constant-velocity agents.

For tests, examples and hand-made benchmarks. Coordinates: world frame, metres, radians.

>>> scene = make_scene(straight_road(lanes=2), ego_speed=10.0, agents=[agent("lead", x=30.0, speed=5.0)])
>>> scene.agents.num_agents, scene.agents.num_frames
(1, 51)
"""

from __future__ import annotations

import numpy as np

from simbench.geometry import distinct_points
from simbench.scene.record import (
    NUM_AGENT_FRAMES,
    AgentTracks,
    AgentType,
    AreaKind,
    Areas,
    EgoHistory,
    EgoState,
    Lanes,
    MapGeometry,
    NavigationCommand,
    Ragged,
    RedLights,
    Scene,
    SceneMeta,
)
from simbench.states import PACIFICA, STATE_SIZE, STEP, StateIndex
from simbench.trajectory import Trajectory


def lane_polygon(centerline: np.ndarray, width: float) -> np.ndarray:
    """Outline ring ``(2P, 2)`` of a lane: right border forward, then left border backward.

    P counts the centreline's points once repeated consecutive points are dropped (a zero-length segment has
    no direction); a lane without length, such as SUMO's zero-length junction lanes, is its one point twice.
    """
    p = distinct_points(centerline)
    if len(p) < 2:
        return np.concatenate([p, p])
    tangent = np.gradient(p, axis=0)
    norm = np.linalg.norm(tangent, axis=1)
    turn_back = norm == 0  # the path returns to its previous point (p[i - 1] == p[i + 1]): use the incoming segment
    if turn_back.any():
        tangent[turn_back] = (p[1:] - p[:-1])[np.flatnonzero(turn_back) - 1]
        norm[turn_back] = np.linalg.norm(tangent[turn_back], axis=1)
    tangent /= norm[:, None]
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
    return np.concatenate([p - normal * width / 2, (p + normal * width / 2)[::-1]])


def straight_road(
    length: float = 200.0, lanes: int = 2, lane_width: float = 3.5, x0: float = -50.0, route_lane: int = 0,
    oncoming_lanes: int = 0,
) -> MapGeometry:
    """An eastbound road along y = 0 of ``lanes`` lanes (lane 0 centred on y = 0, more lanes to the left),
    plus ``oncoming_lanes`` westbound lanes beyond them. One roadblock per direction; the route is lane ``route_lane``."""
    rows, polys, ids, on_route = [], [], [], []
    for k in range(lanes):
        y = k * lane_width
        rows.append([[x0, y], [x0 + length, y]])
        ids.append(f"east_{k}")
        on_route.append(True)
    for k in range(oncoming_lanes):
        y = (lanes + k) * lane_width
        rows.append([[x0 + length, y], [x0, y]])
        ids.append(f"west_{k}")
        on_route.append(False)
    polys = [lane_polygon(np.asarray(r), lane_width) for r in rows]
    half = lane_width / 2
    areas = [
        np.array([[x0, -half], [x0 + length, -half], [x0 + length, lanes * lane_width - half], [x0, lanes * lane_width - half]])
    ]
    if oncoming_lanes:
        top = (lanes + oncoming_lanes) * lane_width - half
        areas.append(
            np.array([[x0, lanes * lane_width - half], [x0 + length, lanes * lane_width - half], [x0 + length, top], [x0, top]])
        )
    n = len(rows)
    lane_table = Lanes(
        ids=tuple(ids),
        centerlines=Ragged.from_rows(rows),
        polygons=Ragged.from_rows(polys),
        width=np.full(n, lane_width),
        successors=Ragged.from_rows([[] for _ in range(n)], width=None, dtype=np.int64),
        on_route=np.array(on_route),
        is_connector=np.zeros(n, bool),
        speed_limit=np.full(n, 15.0),
    )
    area_table = Areas(
        tuple(f"road_{k}" for k in range(len(areas))), np.full(len(areas), AreaKind.ROADBLOCK, np.int8), Ragged.from_rows(areas)
    )
    return MapGeometry(lane_table, area_table, np.array([route_lane], np.int64), np.asarray(rows[route_lane], dtype=np.float64))


def with_area(map_: MapGeometry, polygon, kind: AreaKind = AreaKind.INTERSECTION, area_id: str = "junction") -> MapGeometry:
    """``map_`` with one more drivable area polygon."""
    a = map_.areas
    rows = [a.polygons[i] for i in range(len(a.ids))] + [np.asarray(polygon, dtype=np.float64)]
    areas = Areas(a.ids + (area_id,), np.append(a.kind, np.int8(kind)), Ragged.from_rows(rows))
    return MapGeometry(map_.lanes, areas, map_.route, map_.centerline)


def agent(
    agent_id: str,
    x: float,
    y: float = 0.0,
    heading: float = 0.0,
    speed: float = 0.0,
    kind: AgentType = AgentType.VEHICLE,
    length: float = 4.5,
    width: float = 1.9,
    deceleration: float = 0.0,
    frames: tuple[int, int] | None = None,
) -> dict:
    """A constant-heading agent (box centre at x, y) moving at ``speed`` and braking at ``deceleration`` m/s^2 to a stop."""
    return dict(
        id=agent_id,
        x=x,
        y=y,
        heading=heading,
        speed=speed,
        kind=kind,
        length=length,
        width=width,
        decel=deceleration,
        frames=frames,
    )


def agent_tracks(specs: list[dict], num_frames: int = NUM_AGENT_FRAMES) -> AgentTracks:
    """Agent tables from :func:`agent` specs."""
    n = len(specs)
    t = np.arange(num_frames) * STEP
    center = np.zeros((num_frames, n, 2))
    heading = np.zeros((num_frames, n))
    velocity = np.zeros((num_frames, n, 2))
    valid = np.zeros((num_frames, n), bool)
    for k, a in enumerate(specs):
        if a["decel"] > 0:
            t_stop = a["speed"] / a["decel"]
            tt = np.minimum(t, t_stop)
            dist = a["speed"] * tt - 0.5 * a["decel"] * tt**2
            v = np.maximum(a["speed"] - a["decel"] * t, 0.0)
        else:
            dist, v = a["speed"] * t, np.full(num_frames, a["speed"])
        d = np.array([np.cos(a["heading"]), np.sin(a["heading"])])
        center[:, k] = np.array([a["x"], a["y"]]) + dist[:, None] * d
        heading[:, k] = a["heading"]
        velocity[:, k] = v[:, None] * d
        lo, hi = a["frames"] or (0, num_frames)
        valid[lo:hi, k] = True
    # Values where an agent is absent carry no meaning; keep them 0 so that every form round-trips.
    center[~valid], heading[~valid], velocity[~valid] = 0.0, 0.0, 0.0
    return AgentTracks(
        ids=tuple(a["id"] for a in specs),
        kind=np.array([a["kind"] for a in specs], dtype=np.int8),
        length=np.array([a["length"] for a in specs], dtype=np.float64),
        width=np.array([a["width"] for a in specs], dtype=np.float64),
        center=center,
        heading=heading,
        velocity=velocity,
        valid=valid,
    )


def constant_speed_plan(speed: float, y: float = 0.0, heading: float = 0.0, num: int = 8, interval: float = 0.5) -> Trajectory:
    """A straight plan (ego frame) at ``speed`` m/s, ``y`` m to the left, heading ``heading``."""
    s = speed * interval * np.arange(1, num + 1)
    return Trajectory(np.stack([s, np.full(num, y), np.full(num, heading)], axis=-1), interval)


def make_scene(
    map_: MapGeometry,
    ego_x: float = 0.0,
    ego_y: float = 0.0,
    ego_heading: float = 0.0,
    ego_speed: float = 0.0,
    agents: list[dict] = (),
    reference: Trajectory | None = None,
    human: Trajectory | None = None,
    red_lights: RedLights | None = None,
    history: EgoHistory | None = None,
    scene_id: str = "hand-built",
) -> Scene:
    """A validated scene with the ego's rear axle at (ego_x, ego_y); reference defaults to constant speed."""
    pose = np.array([ego_x, ego_y, ego_heading], dtype=np.float64)
    if history is None:
        t = np.arange(-15, 1) * STEP
        states = np.zeros((len(t), STATE_SIZE))
        states[:, StateIndex.X] = ego_x + ego_speed * t * np.cos(ego_heading)
        states[:, StateIndex.Y] = ego_y + ego_speed * t * np.sin(ego_heading)
        states[:, StateIndex.HEADING] = ego_heading
        states[:, StateIndex.VELOCITY_X] = ego_speed
        history = EgoHistory(t, states)
    return Scene(
        meta=SceneMeta(scene_id),
        ego=EgoState(pose, np.array([ego_speed, 0.0]), np.zeros(2), vehicle=PACIFICA),
        history=history,
        agents=agent_tracks(list(agents)),
        map=map_,
        red_lights=red_lights or RedLights.empty(),
        reference=reference if reference is not None else constant_speed_plan(ego_speed),
        human=human,
        command=NavigationCommand.STRAIGHT,
    ).validate()
