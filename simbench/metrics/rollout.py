"""Where the simulated ego is, per state: off the drivable area, across lanes, against the route, in an intersection.

These are NAVSIM's "ego areas" (its ``_calculate_ego_area``), evaluated on the four box corners, the
box centre and the rear axle of every state. The flags every state needs (DAC, DDC, LK) are computed
up front; "multiple lanes" and "rear axle in an intersection" matter only at contacts (NC, TTC)
and are computed for the states asked about.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simbench.geometry import box_corners
from simbench.scene.index import SceneIndex
from simbench.states import StateIndex, VehicleParameters, rear_axle_to_center


@dataclass(frozen=True, slots=True)
class EgoRollout:
    """Simulated ego states ``(G, T, 11)`` with the box geometry and map areas derived from them."""

    states: np.ndarray
    index: SceneIndex
    center: np.ndarray  # (G, T, 3) box-centre poses
    corners: np.ndarray  # (G, T, 4, 2) FL, RL, RR, FR
    non_drivable: np.ndarray  # (G, T) bool: a corner lies in no roadblock, intersection or car park
    oncoming: np.ndarray  # (G, T) bool: centre in no on-route lane or connector
    center_in_intersection: np.ndarray  # (G, T) bool

    @property
    def speed(self) -> np.ndarray:
        """(G, T) [m/s]"""
        return np.hypot(self.states[..., StateIndex.VELOCITY_X], self.states[..., StateIndex.VELOCITY_Y])

    def multiple_lanes_at(self, g: np.ndarray, t: np.ndarray) -> np.ndarray:
        """(K,) bool at states (g, t): corners in more than one lane or connector, and no lane holds all four."""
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

    def rear_axle_in_intersection_at(self, g: np.ndarray, t: np.ndarray) -> np.ndarray:
        """(K,) bool at states (g, t)."""
        return self.index.intersections.contains_any(self.states[g, t, :2])

    @property
    def multiple_lanes(self) -> np.ndarray:
        """(G, T) bool for every state (for inspection; metrics use :meth:`multiple_lanes_at`)."""
        g, t = np.indices(self.states.shape[:2]).reshape(2, -1)
        return self.multiple_lanes_at(g, t).reshape(self.states.shape[:2])

    @staticmethod
    def build(states: np.ndarray, index: SceneIndex) -> "EgoRollout":
        vehicle: VehicleParameters = index.scene.ego.vehicle
        center = rear_axle_to_center(states[..., :3], vehicle)
        corners = box_corners(center[..., :2], center[..., 2], vehicle.length, vehicle.width)
        g, t = states.shape[:2]
        drivable = index.drivable.contains_any(corners.reshape(-1, 2)).reshape(g * t, 4)
        centers = center[..., :2].reshape(-1, 2)
        return EgoRollout(
            states=states,
            index=index,
            center=center,
            corners=corners,
            non_drivable=~drivable.all(axis=1).reshape(g, t),
            oncoming=~index.lanes.contains_any(centers, index.scene.map.lanes.on_route).reshape(g, t),
            center_in_intersection=index.intersections.contains_any(centers).reshape(g, t),
        )
