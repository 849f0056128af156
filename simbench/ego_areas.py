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
        points = np.concatenate([corners, center[..., None, :2], states[..., None, :2]], axis=-2)  # (G, T, 6, 2)
        point, polygon = index.polygons.contains(points.reshape(-1, 2))
        state, slot = np.divmod(point, 6)
        is_corner = slot < 4

        drivable = np.zeros((g * t, 4), bool)
        sel = is_corner & index.is_drivable[polygon]
        drivable[state[sel], slot[sel]] = True

        lane_sel = is_corner & index.is_lane[polygon]
        key, corner_count = np.unique(state[lane_sel] * index.polygons.num_polygons + polygon[lane_sel], return_counts=True)
        lane_state = key // max(index.polygons.num_polygons, 1)
        lanes_touched = np.bincount(lane_state, minlength=g * t)
        full_lane = np.zeros(g * t, bool)
        full_lane[lane_state[corner_count == 4]] = True

        def flag(point_slot: int, mask: np.ndarray) -> np.ndarray:
            out = np.zeros(g * t, bool)
            sel = (slot == point_slot) & mask[polygon]
            out[state[sel]] = True
            return out.reshape(g, t)

        return EgoRollout(
            states=states,
            center=center,
            corners=corners,
            non_drivable=~drivable.all(axis=1).reshape(g, t),
            multiple_lanes=((lanes_touched > 1) & ~full_lane).reshape(g, t),
            oncoming=~flag(4, index.is_route_lane),
            center_in_intersection=flag(4, index.is_intersection),
            rear_axle_in_intersection=flag(5, index.is_intersection),
        )
