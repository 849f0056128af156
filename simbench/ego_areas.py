"""Where the simulated ego is, per state: off the drivable area, across lanes, against the route, in an intersection.

These are NAVSIM's "ego areas" (its ``_calculate_ego_area``), evaluated on the four box corners, the
box centre and the rear axle of every state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simbench.geometry import box_corners
from simbench.scene_index import SceneIndex
from simbench.states import StateIndex, VehicleParameters, rear_axle_to_center


@dataclass(frozen=True, slots=True)
class EgoRollout:
    """Simulated ego states ``(G, T, 11)`` with the box geometry and map areas derived from them."""

    states: np.ndarray
    center: np.ndarray  # (G, T, 3) box-centre poses
    corners: np.ndarray  # (G, T, 4, 2) FL, RL, RR, FR
    non_drivable: np.ndarray  # (G, T) bool: a corner lies in no roadblock, intersection or car park
    multiple_lanes: np.ndarray  # (G, T) bool: corners in more than one lane and no lane holds all four
    oncoming: np.ndarray  # (G, T) bool: centre in no on-route lane or connector
    center_in_intersection: np.ndarray  # (G, T) bool
    rear_axle_in_intersection: np.ndarray  # (G, T) bool

    @property
    def speed(self) -> np.ndarray:
        """(G, T) [m/s]"""
        return np.hypot(self.states[..., StateIndex.VELOCITY_X], self.states[..., StateIndex.VELOCITY_Y])

    @staticmethod
    def build(states: np.ndarray, index: SceneIndex) -> "EgoRollout":
        vehicle: VehicleParameters = index.scene.ego.vehicle
        center = rear_axle_to_center(states[..., :3], vehicle)
        corners = box_corners(center[..., :2], center[..., 2], vehicle.length, vehicle.width)
        g, t = states.shape[:2]
        flat_corners = corners.reshape(-1, 2)
        drivable = index.drivable.contains_any(flat_corners).reshape(g * t, 4)
        point, lane = index.lanes.contains(flat_corners)
        state = point // 4
        num_lanes = max(index.lanes.num_polygons, 1)
        key, corner_count = np.unique(state * num_lanes + lane, return_counts=True)
        lane_state = key // num_lanes
        lanes_touched = np.bincount(lane_state, minlength=g * t)
        full_lane = np.zeros(g * t, bool)
        full_lane[lane_state[corner_count == 4]] = True
        centers = center[..., :2].reshape(-1, 2)
        return EgoRollout(
            states=states,
            center=center,
            corners=corners,
            non_drivable=~drivable.all(axis=1).reshape(g, t),
            multiple_lanes=((lanes_touched > 1) & ~full_lane).reshape(g, t),
            oncoming=~index.lanes.contains_any(centers, index.scene.map.lanes.on_route).reshape(g, t),
            center_in_intersection=index.intersections.contains_any(centers).reshape(g, t),
            rear_axle_in_intersection=index.intersections.contains_any(states[..., :2].reshape(-1, 2)).reshape(g, t),
        )
