"""What a sensor-less planner sees at t0: the Observation, and its bird's-eye raster.

World frame, metres, radians, as the Scene; the planner answers with a Trajectory in the ego frame
at t0 (rear axle). ``agents`` holds the last :data:`simbench.scene.record.HISTORY_FRAMES` frames (1.5 s at 0.1 s), the
last one being t0. Lanes are those within :data:`RADIUS` of the ego.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simbench.geometry import box_corners, to_local
from simbench.scene.polygon_index import PolygonIndex
from simbench.scene.record import (
    AgentTracks,
    Areas,
    EgoHistory,
    EgoState,
    Lanes,
    MapGeometry,
    NavigationCommand,
    Ragged,
    RedLights,
    Scene,
)

RADIUS = 100.0  # [m]
RASTER_CHANNELS = ("drivable", "lanes", "route", "agents", "red_lights")


@dataclass(frozen=True, slots=True)
class Observation:
    """``time`` [s] since the episode start; ``agents`` over the past frames; ``red_lights.active`` (1, R) now."""

    scenario_id: str
    time: float
    ego: EgoState
    history: EgoHistory
    command: NavigationCommand
    agents: AgentTracks
    lanes: Lanes
    areas: Areas  # drivable areas (roadblocks, intersections, car parks) near the ego
    route_centerline: np.ndarray  # (C, 2)
    red_lights: RedLights
    speed_limit: float  # [m/s] the highest limit among ``lanes`` (those within RADIUS; NaN if none is known)

    def raster(self, size: int = 200, resolution: float = 0.5, agent_margin: float = 0.0) -> np.ndarray:
        """Ego-centred bird's-eye view ``(5, size, size)`` float32 in {0, 1}, ego frame, x forward = up.

        Channels: drivable area, lane centrelines, route centreline, agent boxes (now, grown by ``agent_margin`` m on
        every side: see :meth:`agent_boxes`), red lights. A cell is set when its centre lies inside a shape.
        Cell (i, j) covers ego-frame x = (size/2 - i - 0.5) * resolution, y = (size/2 - j - 0.5) * resolution.
        """
        pose = self.ego.pose
        world = self._grid_world(size, resolution)
        out = np.zeros((len(RASTER_CHANNELS), size, size), dtype=np.float32)
        out[0] = PolygonIndex.build(self.areas.polygons).contains_any(world).reshape(size, size)
        out[1] = _rasterise_lines([self.lanes.centerlines[i] for i in range(len(self.lanes.ids))], pose, size, resolution)
        out[2] = _rasterise_lines([self.route_centerline], pose, size, resolution)
        out[3] = self.agent_boxes(0, size, resolution, world, agent_margin)
        red = (
            [self.red_lights.polygons[k] for k in np.flatnonzero(self.red_lights.active[-1])]
            if self.red_lights.active.size
            else []
        )
        if red:
            out[4] = PolygonIndex.build(Ragged.from_rows(red)).contains_any(world).reshape(size, size)
        return out

    def agent_boxes(self, frames_ago: int = 0, size: int = 200, resolution: float = 0.5,
                    world: np.ndarray | None = None, margin: float = 0.0) -> np.ndarray:
        """``(size, size)`` float32 in {0, 1}: the agents' boxes ``frames_ago`` frames (0.1 s each) before t0, on the
        grid of :meth:`raster` (ego frame at t0, x forward = up); ``raster()``'s agent channel is ``frames_ago`` 0.
        An observation with a shorter past draws its oldest frame. ``margin`` [m] grows every box on each side: a
        cell is set when its centre lies inside the box, so a box narrower than a cell (a bicycle is 0.65 m wide, a
        pedestrian about 0.5 m) can fall between the centres and draw nothing; ``margin = resolution / 2`` sets
        every cell the box overlaps (exactly so for a box aligned with the grid). ``world``: the grid's cell centres
        in the world frame, ``(size * size, 2)``, when the caller has them."""
        if isinstance(frames_ago, bool) or not isinstance(frames_ago, (int, np.integer)) or frames_ago < 0:
            raise ValueError(f"Observation.agent_boxes: frames_ago: expected an integer >= 0, got {frames_ago!r}")
        if isinstance(margin, bool) or not isinstance(margin, (int, float)) or not (np.isfinite(margin) and margin >= 0):
            raise ValueError(f"Observation.agent_boxes: margin: expected a finite number of metres >= 0, got {margin!r}")
        frame = max(self.agents.valid.shape[0] - 1 - int(frames_ago), 0)
        valid = self.agents.valid[frame]
        if not valid.any():
            return np.zeros((size, size), dtype=np.float32)
        if world is None:
            world = self._grid_world(size, resolution)
        a = self.agents
        grow = 2.0 * float(margin)
        corners = box_corners(a.center[frame, valid], a.heading[frame, valid], a.length[valid] + grow, a.width[valid] + grow)
        return PolygonIndex.build(Ragged.from_rows(list(corners))).contains_any(world).reshape(size, size).astype(np.float32)

    def _grid_world(self, size: int, resolution: float) -> np.ndarray:
        """The raster grid's cell centres in the world frame, ``(size * size, 2)``."""
        coords = (size / 2 - np.arange(size) - 0.5) * resolution
        gx, gy = np.meshgrid(coords, coords, indexing="ij")  # ego frame
        pose = self.ego.pose
        c, s = np.cos(pose[2]), np.sin(pose[2])
        return np.stack([pose[0] + c * gx - s * gy, pose[1] + s * gx + c * gy], axis=-1).reshape(-1, 2)


def _rasterise_lines(lines: list[np.ndarray], pose: np.ndarray, size: int, resolution: float) -> np.ndarray:
    grid = np.zeros((size, size), dtype=np.float32)
    for line in lines:
        if len(line) < 2:
            continue
        seg = np.diff(line, axis=0)
        steps = np.maximum(np.ceil(np.linalg.norm(seg, axis=1) / (resolution / 2)).astype(int), 1)
        points = np.concatenate(
            [line[k] + seg[k] * np.linspace(0, 1, n, endpoint=False)[:, None] for k, n in enumerate(steps)] + [line[-1:]]
        )
        local = to_local(np.column_stack([points, np.zeros(len(points))]), pose)
        i = np.floor(size / 2 - local[:, 0] / resolution).astype(int)
        j = np.floor(size / 2 - local[:, 1] / resolution).astype(int)
        ok = (i >= 0) & (i < size) & (j >= 0) & (j < size)
        grid[i[ok], j[ok]] = 1.0
    return grid


def crop_lanes(lanes: Lanes, center: np.ndarray, radius: float) -> tuple[Lanes, np.ndarray]:
    """Lanes with a centreline point or segment within ``radius`` of ``center``; successors re-indexed."""
    keep = lanes.centerlines.within(center, radius)
    new_index = np.full(len(lanes.ids), -1)
    new_index[keep] = np.arange(keep.sum())
    kept = np.flatnonzero(keep)
    successors = [[int(new_index[s]) for s in lanes.successors[i] if new_index[s] >= 0] for i in kept]
    return Lanes(
        ids=tuple(lanes.ids[i] for i in kept),
        centerlines=lanes.centerlines.take(kept),
        polygons=lanes.polygons.take(kept),
        width=lanes.width[keep],
        successors=Ragged.from_rows(successors, width=None, dtype=np.int64),
        on_route=lanes.on_route[keep],
        is_connector=lanes.is_connector[keep],
        speed_limit=lanes.speed_limit[keep],
    ), keep


def crop_areas(areas: Areas, center: np.ndarray, radius: float) -> Areas:
    """Areas with an outline point or edge within ``radius`` of ``center``."""
    near = np.flatnonzero(areas.polygons.within(center, radius, closed=True))
    return Areas(tuple(areas.ids[i] for i in near), areas.kind[near], areas.polygons.take(near))


def highest_speed_limit(lanes: Lanes) -> float:
    """The highest known speed limit [m/s] of ``lanes`` (an observation's cropped lanes), NaN if none is known."""
    limits = lanes.speed_limit[np.isfinite(lanes.speed_limit)]
    return float(limits.max()) if len(limits) else float("nan")


def make_observation(
    scenario_id: str,
    time: float,
    ego: EgoState,
    history: EgoHistory,
    command: NavigationCommand,
    agents: AgentTracks,
    map_: MapGeometry,
    red_lights: RedLights,
) -> Observation:
    """The one way an Observation is made: the map's lanes and areas cropped to :data:`RADIUS` around the ego.

    ``agents`` and ``red_lights`` are already cut to the frames the planner may see (the past, ending now).
    """
    lanes, _ = crop_lanes(map_.lanes, ego.pose[:2], RADIUS)
    return Observation(
        scenario_id=scenario_id,
        time=time,
        ego=ego,
        history=history,
        command=command,
        agents=agents,
        lanes=lanes,
        areas=crop_areas(map_.areas, ego.pose[:2], RADIUS),
        route_centerline=map_.centerline,
        red_lights=red_lights,
        speed_limit=highest_speed_limit(lanes),
    )


def observation_from_scene(scene: Scene) -> Observation:
    """What a planner sees at a cached scene's t0 (its past agents, or frame 0 without them)."""
    past = scene.past_agents
    if past is None:
        a = scene.agents
        past = AgentTracks(a.ids, a.kind, a.length, a.width, a.center[:1], a.heading[:1], a.velocity[:1], a.valid[:1])
    red = scene.red_lights
    return make_observation(
        scene.meta.scenario or scene.meta.scene_id,
        scene.meta.t0,
        scene.ego,
        scene.history,
        scene.command,
        past,
        scene.map,
        RedLights(red.ids, red.polygons, red.active[:1]),
    )
