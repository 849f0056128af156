"""Where the simulated ego is, per state: off the drivable area, across lanes, against the route, in an intersection.

These are NAVSIM's "ego areas" (its ``_calculate_ego_area``), evaluated on the four box corners, the
box centre and the rear axle of every state. The flags every state needs (DAC, DDC, LK) are computed
up front; "multiple lanes" and "rear axle in an intersection" matter only at contacts (NC, TTC)
and are computed for the states asked about.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from simbench.geometry import _project
from simbench.metrics.base import MetricResult
from simbench.metrics.statewise import (
    DDC_COMPLIANT,
    DDC_HORIZON,
    DDC_VIOLATION,
    LANE_KEEPING_LIMIT,
    LANE_KEEPING_STEPS,
    _first_flags,
    driving_direction,
    lane_keeping,
)
from simbench.scene.index import SceneIndex, _red_light_survivors
from simbench.scene.polygon_index import contains_any_compiled
from simbench.states import StateIndex, VehicleParameters

#: The metrics :meth:`EgoRollout.build` can compute in its compiled call (``state_metrics``).
STATE_METRICS = frozenset({"dac", "ddc", "lk", "tlc"})


@dataclass(frozen=True, slots=True)
class EgoRollout:
    """Simulated ego states ``(G, T, 11)`` with the box geometry and map areas derived from them."""

    states: np.ndarray
    index: SceneIndex
    center: np.ndarray  # (G, T, 3) box-centre poses
    corners: np.ndarray  # (G, T, 4, 2) FL, RL, RR, FR
    non_drivable: np.ndarray  # (G, T) bool: a corner lies in no roadblock, intersection or car park
    oncoming: np.ndarray  # (G, T) bool: centre in no on-route lane or connector
    speed: np.ndarray  # (G, T) [m/s]
    cos_heading: np.ndarray  # (G, T) cos and sin of the heading (box and rear axle share it)
    sin_heading: np.ndarray
    #: what only some presets' metrics read, computed on first use and kept (v1.1 reads neither)
    _lazy: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def center_in_intersection(self) -> np.ndarray:
        """(G, T) bool: the box centre in an intersection (v2.2's DDC and LK skip those states)."""
        hit = self._lazy.get("center_in_intersection")
        if hit is None:
            g, t = self.states.shape[:2]
            hit = self._lazy["center_in_intersection"] = self.index.intersections.contains_any(
                self.center[..., :2].reshape(-1, 2)).reshape(g, t)
        return hit

    @property
    def centerline_projection(self) -> tuple[np.ndarray, np.ndarray]:
        """Arc length and distance [m] ``(G, T)`` of each box centre on the reference centreline (LK's input; EP's
        raw progress reads its first and last states)."""
        hit = self._lazy.get("centerline_projection")
        if hit is None:
            hit = self._lazy["centerline_projection"] = self.index.centerline.project(self.center[..., :2])
        return hit

    def multiple_lanes_at(self, g: np.ndarray, t: np.ndarray) -> np.ndarray:
        """(K,) bool at states (g, t): corners in more than one lane or connector, and no lane holds all four."""
        return self.index.lanes.straddles(self.corners[g, t])

    def rear_axle_in_intersection_at(self, g: np.ndarray, t: np.ndarray) -> np.ndarray:
        """(K,) bool at states (g, t)."""
        return self.index.intersections.contains_any(self.states[g, t, :2])

    @property
    def multiple_lanes(self) -> np.ndarray:
        """(G, T) bool for every state (for inspection; metrics use :meth:`multiple_lanes_at`)."""
        g, t = np.indices(self.states.shape[:2]).reshape(2, -1)
        return self.multiple_lanes_at(g, t).reshape(self.states.shape[:2])

    @staticmethod
    def build(
        states: np.ndarray, index: SceneIndex, geometry: tuple[np.ndarray, ...] | None = None, intersections: bool = False,
        projection: bool = False, state_metrics: frozenset[str] = frozenset(), ddc_skip_intersections: bool = False,
    ) -> "EgoRollout":
        """The rollout of ``states`` ``(G, T, 11)`` in ``index``'s scene; ``geometry``: its :func:`box_geometry`, where
        the caller has it (computed for many scenes at once). ``intersections`` and ``projection``: compute
        :attr:`center_in_intersection` and :attr:`centerline_projection` now, in the same compiled call as the map
        tests every rollout needs (what a preset's metrics will read; otherwise each is computed on first use).

        ``state_metrics``: those of ``dac``, ``ddc`` (with ``ddc_skip_intersections``), ``lk`` and ``tlc`` to
        compute in that call too, from the flags it has just made (TLC: its candidates; FCL decides them later). Each
        metric function reads its answer from the rollout; they are what it would compute itself, bit for bit. As one
        call each, their wrappers cost more than their work for small groups."""
        states = np.ascontiguousarray(states, dtype=np.float64)
        if geometry is None:
            geometry = box_geometry(states, index.scene.ego.vehicle)
        center, corners, speed, c, s = geometry
        line_ok = len(index.centerline.polyline) >= 2  # else the property's and raw_progress' own special case
        flags, arc_distance, lazy = ego_areas_and_state_metrics(
            index, corners, center, intersections, projection and line_ok, state_metrics, ddc_skip_intersections)
        if intersections:
            lazy["center_in_intersection"] = flags[2]
        if projection and line_ok:
            lazy["centerline_projection"] = (arc_distance[0], arc_distance[1])
        elif line_ok:
            lazy["centerline_ends"] = arc_distance[0]  # (G, 2): arc length at the first and the last state
        return EgoRollout(
            states=states,
            index=index,
            center=center,
            corners=corners,
            non_drivable=flags[0],
            oncoming=flags[1],
            speed=speed,
            cos_heading=c,
            sin_heading=s,
            _lazy=lazy,
        )


def ego_areas(index: SceneIndex, corners: np.ndarray, center: np.ndarray, intersections: bool, projection: bool
              ) -> tuple[np.ndarray, np.ndarray]:
    """Per state ``(G, T)``: flags ``(3, G, T)`` (a corner off the drivable area; the centre in no on-route lane; the
    centre in an intersection, where ``intersections``, else False) and the centres' arc length and distance on the
    centreline ``(2, G, T)``, or, without ``projection``, those of each row's first and last state ``(2, G, 2)`` (EP's
    raw progress). One compiled call: as one call per query, the
    wrappers and the boxing of each returned array cost more than the queries for small groups."""
    flags, arc_distance, _ = ego_areas_and_state_metrics(index, corners, center, intersections, projection, frozenset(),
                                                         False)
    return flags, arc_distance


def _ego_areas_inputs(index: SceneIndex, corners: np.ndarray, center: np.ndarray, intersections: bool, projection: bool
                      ) -> tuple:
    """What :func:`_ego_areas` takes: the boxes, the polygon indexes' query inputs and the centreline's arrays."""
    line = index.centerline
    nx, ny = line.shape
    return (
        np.ascontiguousarray(corners), np.ascontiguousarray(center), index.drivable.query_inputs(),
        index.lanes.query_inputs(index.scene.map.lanes.on_route), intersections,
        index.intersections.query_inputs() if intersections else index.drivable.query_inputs(), projection,
        (line.polyline, line.cum, line.origin, line.cell, nx, ny, line.cell_start, line.cell_segments),
    )


def ego_areas_and_state_metrics(
    index: SceneIndex, corners: np.ndarray, center: np.ndarray, intersections: bool, projection: bool,
    names: frozenset[str], ddc_skip_intersections: bool,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """:func:`ego_areas` and, in the same compiled call, the state metrics ``names`` can take from its flags (see
    :meth:`EgoRollout.build`): the flags, the arc lengths and distances, and the answers as the rollout keeps them
    (``dac``, ``("ddc", skip)`` and ``lk`` as MetricResults; ``red_light_survivors``, TLC's candidates). The one
    compiled entry point of the map tests, with or without state metrics (one kernel to compile, not two)."""
    dac = "dac" in names
    ddc = "ddc" in names and (intersections or not ddc_skip_intersections)  # skipping reads the intersection flags
    lk = "lk" in names and intersections and projection
    tlc = "tlc" in names and len(index.scene.red_lights.ids) > 0 and center.shape[1] > 0
    flags, arc_distance, value, first, survivors = _ego_areas_and_state_metrics(
        *_ego_areas_inputs(index, corners, center, intersections, projection), (dac, ddc, lk, tlc),
        bool(ddc_skip_intersections), index.red_light_survivor_inputs(center.shape[1]),
    )
    done: dict = {}
    if dac:
        done["dac"] = MetricResult(value[0], first[0])
    if ddc:
        done[("ddc", bool(ddc_skip_intersections))] = MetricResult(value[1], first[1])
    if lk:
        done["lk"] = MetricResult(value[2], first[2])
    if tlc:
        done["red_light_survivors"] = survivors
    return flags, arc_distance, done


@njit(cache=True, error_model="numpy")
def _ego_areas_and_state_metrics(corners, center, drivable, lanes, in_intersections, intersections, projection, line,
                                 wanted, ddc_skip_intersections, red_lights):
    """:func:`_ego_areas`, then DAC, DDC and LK on its flags (rows 0, 1, 2 of value and first ``(3, G)``, where
    ``wanted``) and TLC's candidates (``wanted[3]``; else none): one compiled call."""
    flags, arc_distance = _ego_areas(corners, center, drivable, lanes, in_intersections, intersections, projection, line)
    g_count = center.shape[0]
    value = np.ones((3, g_count))
    first = np.full((3, g_count), -1, np.int64)
    if wanted[0]:
        value[0], first[0] = _first_flags(flags[0], 0.0)
    if wanted[1]:
        value[1], first[1] = driving_direction(center, flags[1], flags[2], ddc_skip_intersections, DDC_HORIZON,
                                               DDC_COMPLIANT, DDC_VIOLATION)
    if wanted[2]:
        value[2], first[2] = lane_keeping(arc_distance[1], flags[2], LANE_KEEPING_LIMIT, LANE_KEEPING_STEPS)
    if wanted[3]:
        survivors = _red_light_survivors(center, *red_lights)
    else:
        survivors = np.zeros((0, 6))
    return flags, arc_distance, value, first, survivors


@njit(cache=True, error_model="numpy")
def _ego_areas(corners, center, drivable, lanes, in_intersections, intersections, projection, line):
    g_count, t_count = center.shape[0], center.shape[1]
    flags = np.zeros((3, g_count, t_count), np.bool_)
    centres = np.empty((g_count * t_count, 2))
    for g in range(g_count):
        for t in range(t_count):
            centres[g * t_count + t, 0], centres[g * t_count + t, 1] = center[g, t, 0], center[g, t, 1]
    inside = contains_any_compiled(corners.reshape((g_count * t_count * 4, 2)), drivable)
    for g in range(g_count):
        for t in range(t_count):
            k = 4 * (g * t_count + t)
            flags[0, g, t] = not (inside[k] and inside[k + 1] and inside[k + 2] and inside[k + 3])
    on_route = contains_any_compiled(centres, lanes)
    for g in range(g_count):
        for t in range(t_count):
            flags[1, g, t] = not on_route[g * t_count + t]
    if in_intersections:
        held = contains_any_compiled(centres, intersections)
        for g in range(g_count):
            for t in range(t_count):
                flags[2, g, t] = held[g * t_count + t]
    if projection:
        points = centres
    else:
        points = np.empty((2 * g_count, 2))
        for g in range(g_count):
            for end in range(2):
                t = end * (t_count - 1)
                points[2 * g + end, 0], points[2 * g + end, 1] = center[g, t, 0], center[g, t, 1]
    arc, distance = _project(points, *line)
    arc_distance = np.empty((2, g_count, len(points) // g_count if g_count else 0))
    arc_distance[0] = arc.reshape(arc_distance.shape[1:])
    arc_distance[1] = distance.reshape(arc_distance.shape[1:])
    return flags, arc_distance


def box_geometry(states: np.ndarray, vehicle: VehicleParameters) -> tuple[np.ndarray, ...]:
    """Box-centre poses ``(..., 3)``, corners ``(..., 4, 2)``, speeds and the heading's cos and sin of rear-axle
    states ``(..., T, 11)`` (any leading axes: several scenes' plans at once, when their egos are alike)."""
    shape = states.shape[:-1]
    flat = np.ascontiguousarray(states, dtype=np.float64).reshape(-1, shape[-1], states.shape[-1])
    heading = flat[..., StateIndex.HEADING]
    c, s = np.cos(heading), np.sin(heading)
    center, corners, speed = _box_geometry(flat, c, s, vehicle.rear_axle_to_center, vehicle.length / 2.0, vehicle.width / 2.0)
    return center.reshape(shape + (3,)), corners.reshape(shape + (4, 2)), speed.reshape(shape), c.reshape(shape), s.reshape(shape)


@njit(cache=True, error_model="numpy")
def _box_geometry(states, c, s, rear_to_center, half_length, half_width):
    """Box-centre poses ``(G, T, 3)``, corners ``(G, T, 4, 2)`` (FL, RL, RR, FR) and speeds ``(G, T)``, with the
    operations of ``rear_axle_to_center``, ``box_corners`` and ``np.hypot`` in the same order (bit-identical)."""
    g_count, t_count = states.shape[0], states.shape[1]
    center = np.empty((g_count, t_count, 3))
    corners = np.empty((g_count, t_count, 4, 2))
    speed = np.empty((g_count, t_count))
    along = (half_length, -half_length, -half_length, half_length)
    across = (half_width, half_width, -half_width, -half_width)
    for g in range(g_count):
        for t in range(t_count):
            cg, sg = c[g, t], s[g, t]
            cx = states[g, t, 0] + rear_to_center * cg
            cy = states[g, t, 1] + rear_to_center * sg
            center[g, t, 0], center[g, t, 1], center[g, t, 2] = cx, cy, states[g, t, 2]
            for k in range(4):
                corners[g, t, k, 0] = cx + cg * along[k] - sg * across[k]
                corners[g, t, k, 1] = cy + sg * along[k] + cg * across[k]
            speed[g, t] = math.hypot(states[g, t, 3], states[g, t, 4])
    return center, corners, speed
