"""Jaywalkers: pedestrians that the world moves itself (``person.moveToXY``), because SUMO's walking model keeps
people on sidewalks, crossings and walking areas.

A pedestrian actor with a ``jaywalk`` event stands where SUMO inserted it (on its sidewalk, facing the carriageway)
until the event fires, then walks at right angles to its edge, towards the edge's left (the carriageway: a sidewalk
is an edge's rightmost lane) at the action's speed for its duration, and stands again.

SUMO vehicles do not see a person off a crossing (they drive through one placed on their lane), so on each vehicle
lane a jaywalker stands on or walks into within ANTICIPATION seconds the world keeps a *shadow*, a short stopped
vehicle level with it (never recorded or scored), for which SUMO traffic, the expert ego included, brakes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from simbench.geometry import polyline_poses, polyline_project, wrap_angle

SHADOW_SUFFIX = ".shadow"
SHADOW_TYPE = "simbench_jaywalker_shadow"
SHADOW_LENGTH = 0.5  # [m] the shadow vehicle (a pedestrian's depth, with a margin)
ANTICIPATION = 2.0  # [s] SUMO drivers see a jaywalker this long before it walks into their lane


@dataclass
class Jaywalker:
    """One scripted pedestrian: world frame, metres, seconds, radians CCW from +x."""

    start: tuple[float, float]  # [m] where it stands until it steps out
    heading: float  # [rad] its walking direction: its edge's direction + pi/2
    speed: float = 0.0  # [m/s] while walking
    duration: float = 0.0  # [s] of walking
    stepped_out: float | None = None  # [s] world time of the step-out; None: still waiting

    def walked(self, time: float) -> float:
        """[s] of walking done by ``time``."""
        if self.stepped_out is None:
            return 0.0
        return float(np.clip(time - self.stepped_out, 0.0, self.duration))

    def position(self, time: float) -> tuple[float, float]:
        d = self.speed * self.walked(time)
        return self.start[0] + d * math.cos(self.heading), self.start[1] + d * math.sin(self.heading)

    def velocity(self, time: float, step: float) -> tuple[float, float]:
        """[m/s] mean velocity over the step that ends at ``time``."""
        v = (self.walked(time) - self.walked(time - step)) / step * self.speed
        return v * math.cos(self.heading), v * math.sin(self.heading)


def lane_heading(shape: list[tuple[float, float]], point: tuple[float, float]) -> float:
    """[rad] direction of a lane ``shape`` where ``point`` projects onto it."""
    line = np.asarray(shape, dtype=np.float64)[:, :2]
    arc, _ = polyline_project(np.asarray(point, dtype=np.float64), line)
    return float(wrap_angle(polyline_poses(line, arc)[2]))


class JaywalkerControl:
    """The jaywalkers of one SUMO run and their shadows; ``sumo`` is the libsumo module."""

    def __init__(self, sumo, person_ids: set[str], heading_to_sumo, lane_of):
        self.sumo = sumo
        self.ids = person_ids  # the pedestrian actors with a jaywalk event
        self.walkers: dict[str, Jaywalker] = {}
        self.shadows: set[str] = set()  # shadow vehicle ids present
        self._heading_to_sumo = heading_to_sumo
        self._lane_of = lane_of  # (x, y) -> (vehicle lane id or "", position along it, lateral distance)
        self._routes = 0
        if person_ids:
            sumo.vehicletype.copy("DEFAULT_VEHTYPE", SHADOW_TYPE)
            sumo.vehicletype.setLength(SHADOW_TYPE, SHADOW_LENGTH)
            sumo.vehicletype.setWidth(SHADOW_TYPE, 0.5)
            sumo.vehicletype.setMinGap(SHADOW_TYPE, 0.0)

    def register_new(self) -> None:
        """Take over the jaywalkers SUMO inserted in the last step, where they stand."""
        if not self.ids:
            return
        p = self.sumo.person
        for pid in self.ids & set(p.getIDList()) - self.walkers.keys():
            x, y = p.getPosition(pid)
            heading = lane_heading(self.sumo.lane.getShape(p.getLaneID(pid)), (x, y)) + math.pi / 2
            self.walkers[pid] = Jaywalker((x, y), heading)

    def step_out(self, pid: str, speed: float, duration: float, time: float) -> None:
        walker = self.walkers[pid]
        walker.speed, walker.duration, walker.stepped_out = speed, duration, time

    def move(self, time: float) -> None:
        """Place every jaywalker (and its shadows) where it is at ``time``, before SUMO's step to it."""
        present = set(self.sumo.person.getIDList())
        for pid, walker in self.walkers.items():
            if pid not in present:
                continue
            x, y = walker.position(time)
            self.sumo.person.moveToXY(pid, "", x, y, self._heading_to_sumo(walker.heading), keepRoute=2)
            self._place_shadows(pid, walker, time)

    def _place_shadows(self, pid: str, walker: Jaywalker, time: float) -> None:
        """A shadow on each vehicle lane the walker is on or walks into within ANTICIPATION seconds, level with it."""
        lanes: dict[str, float] = {}
        for ahead in np.arange(0.0, ANTICIPATION + 1e-9, 0.25):
            lane, pos, _ = self._lane_of(*walker.position(time + ahead))
            if lane and not lane.startswith(":"):
                lanes.setdefault(lane, pos)
        prefix = pid + SHADOW_SUFFIX + "."
        for sid in sorted(s for s in self.shadows if s.startswith(prefix) and s[len(prefix):] not in lanes):
            self.sumo.vehicle.remove(sid)
            self.shadows.discard(sid)
        for lane, pos in lanes.items():
            self._place_shadow(prefix + lane, lane, pos)

    def _place_shadow(self, sid: str, lane: str, pos: float) -> None:
        v = self.sumo.vehicle
        edge, index = lane.rsplit("_", 1)
        front = min(pos + SHADOW_LENGTH / 2, self.sumo.lane.getLength(lane))
        if sid not in self.shadows:
            route = f"{sid}.route.{self._routes}"
            self._routes += 1
            self.sumo.route.add(route, [edge])
            v.add(sid, route, typeID=SHADOW_TYPE, departLane=index, departPos=f"{front:.2f}", departSpeed="0")
            v.setSpeedMode(sid, 0)
            v.setLaneChangeMode(sid, 0)
            v.setSpeed(sid, 0.0)
            self.shadows.add(sid)
        fx, fy = self.sumo.simulation.convert2D(edge, front, int(index))
        v.moveToXY(sid, edge, int(index), fx, fy, keepRoute=1)

    def is_shadow(self, vehicle_id: str) -> bool:
        return vehicle_id in self.shadows
