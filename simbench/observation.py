"""What a sensor-less planner sees at t0: the Observation, and its bird's-eye raster.

World frame, metres, radians, as the Scene; the planner answers with a Trajectory in the ego frame
at t0 (rear axle). ``agents`` holds the last :data:`HISTORY_FRAMES` frames (1.5 s at 0.1 s), the
last one being t0. Lanes are those within :data:`RADIUS` of the ego.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simbench.geometry import to_local
from simbench.map_index import PolygonIndex
from simbench.scene import AgentTracks, Areas, EgoHistory, EgoState, Lanes, NavigationCommand, Ragged, RedLights

HISTORY_FRAMES = 16  # t0 - 1.5 s ... t0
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
    speed_limit: float  # [m/s] of the ego's current lane (NaN if unknown)

    def raster(self, size: int = 200, resolution: float = 0.5) -> np.ndarray:
        """Ego-centred bird's-eye view ``(5, size, size)`` float32 in {0, 1}, ego frame, x forward = up.

        Channels: drivable area, lane centrelines, route centreline, agent boxes (now), red lights.
        Cell (i, j) covers ego-frame x = (size/2 - i - 0.5) * resolution, y = (size/2 - j - 0.5) * resolution.
        """
        half = size / 2
        coords = (half - np.arange(size) - 0.5) * resolution
        gx, gy = np.meshgrid(coords, coords, indexing="ij")  # ego frame
        pose = self.ego.pose
        c, s = np.cos(pose[2]), np.sin(pose[2])
        world = np.stack([pose[0] + c * gx - s * gy, pose[1] + s * gx + c * gy], axis=-1).reshape(-1, 2)
        out = np.zeros((len(RASTER_CHANNELS), size, size), dtype=np.float32)
        out[0] = PolygonIndex.build(self.areas.polygons).contains_any(world).reshape(size, size)
        out[1] = _rasterise_lines([self.lanes.centerlines[i] for i in range(len(self.lanes.ids))], pose, size, resolution)
        out[2] = _rasterise_lines([self.route_centerline], pose, size, resolution)
        now = self.agents.valid[-1]
        if now.any():
            from simbench.geometry import box_corners

            corners = box_corners(self.agents.center[-1, now], self.agents.heading[-1, now], self.agents.length[now], self.agents.width[now])
            out[3] = PolygonIndex.build(Ragged.from_rows(list(corners))).contains_any(world).reshape(size, size)
        red = [self.red_lights.polygons[k] for k in np.flatnonzero(self.red_lights.active[-1])] if self.red_lights.active.size else []
        if red:
            out[4] = PolygonIndex.build(Ragged.from_rows(red)).contains_any(world).reshape(size, size)
        return out


def _rasterise_lines(lines: list[np.ndarray], pose: np.ndarray, size: int, resolution: float) -> np.ndarray:
    grid = np.zeros((size, size), dtype=np.float32)
    for line in lines:
        if len(line) < 2:
            continue
        seg = np.diff(line, axis=0)
        steps = np.maximum(np.ceil(np.linalg.norm(seg, axis=1) / (resolution / 2)).astype(int), 1)
        points = np.concatenate([line[k] + seg[k] * np.linspace(0, 1, n, endpoint=False)[:, None] for k, n in enumerate(steps)] + [line[-1:]])
        local = to_local(np.column_stack([points, np.zeros(len(points))]), pose)
        i = np.floor(size / 2 - local[:, 0] / resolution).astype(int)
        j = np.floor(size / 2 - local[:, 1] / resolution).astype(int)
        ok = (i >= 0) & (i < size) & (j >= 0) & (j < size)
        grid[i[ok], j[ok]] = 1.0
    return grid
