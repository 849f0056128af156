"""The SUMO world: one libsumo simulation per process, with the ego driven from outside.

This module is the only place that talks to SUMO and the only place where SUMO's conventions are
converted: SUMO reports a vehicle's front-bumper centre and an angle in degrees clockwise from
north; simbench uses box centres (agents) or the rear axle (ego) and radians counter-clockwise
from +x. Per step the world records every other road user into an :class:`EpisodeRecorder`.

The ego is inserted by the routes file on a route through the whole scenario (so junction foes
yield to it), then SUMO's control of it is switched off and it is moved every step with
``moveToXY(keepRoute=2)`` to the tracker's state (keepRoute=1 while SUMO has it on a junction's internal lane:
:meth:`SumoWorld._move_ego`), with ``setPreviousSpeed`` after the step.

SUMO registers a vehicle moved by ``moveToXY`` on one lane only (its own lane changes, continuous
with ``--lanechange.duration``, do occupy both lanes; SUMO issue #7496), so an ego straddling two
lanes is invisible to the second lane's traffic. While the ego's box reaches into a lane other than
its own, the world keeps a *shadow* vehicle (the ego's size, never recorded or scored) on that lane,
level with the ego, so that followers there brake for it as they would for the ego.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import libsumo
import numpy as np

from simbench.geometry import PolylineIndex
from simbench.scene.record import AgentTracks, AgentType, NavigationCommand, Ragged, RedLights
from simbench.sim.expert_speed import DECELERATION, curve_speeds, speed_cap
from simbench.sim.jaywalkers import JaywalkerControl
from simbench.sim.scenario import ScenarioSpec
from simbench.sim.sumo_build import EGO_ID, EGO_MAX_SPEED, SUMO_OPTIONS, BuiltScenario, route_files
from simbench.sim.sumo_map import SumoMap, scenario_map
from simbench.states import PACIFICA, STATE_SIZE, STEP, rear_axle_to_center
from simbench.states import StateIndex as S

SHADOW_ID = "ego.shadow"
LATERAL_SPEED_FACTOR = 0.2  # the expert's sideways speed over its speed: a lane-change path angle of at most 11 deg
LATERAL_ACCELERATION = 0.6  # [m/s^2] the expert's sideways speed ramps up and down at most this fast
LANE_CHANGE_SPEED = 3.2 / float(SUMO_OPTIONS["lanechange.duration"])  # [m/s] SUMO's own: a 3.2 m lane in the duration
INSERTION_WAIT = 100  # [steps] after a warm-up, how long the ego may wait for a gap to enter the network


def heading_from_sumo(angle_deg: float) -> float:
    """SUMO angle (degrees clockwise from north) to heading (radians counter-clockwise from +x)."""
    return math.atan2(math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg)))


def heading_to_sumo(heading: float) -> float:
    return (90.0 - math.degrees(heading)) % 360.0


@dataclass
class EpisodeRecorder:
    """Per-step records of the other road users and the lights, turned into arrays at the end."""

    columns: dict[str, int] = field(default_factory=dict)
    kinds: list[int] = field(default_factory=list)
    sizes: list[tuple[float, float]] = field(default_factory=list)
    frames: list[dict[int, tuple[float, float, float, float, float]]] = field(default_factory=list)
    red: list[np.ndarray] = field(default_factory=list)

    def add_frame(self, agents: dict[str, tuple], red: np.ndarray) -> None:
        frame = {}
        for agent_id, (kind, length, width, x, y, heading, vx, vy) in agents.items():
            col = self.columns.get(agent_id)
            if col is None:
                col = self.columns[agent_id] = len(self.kinds)
                self.kinds.append(kind)
                self.sizes.append((length, width))
            frame[col] = (x, y, heading, vx, vy)
        self.frames.append(frame)
        self.red.append(red)

    def agent_tracks(self, start: int = 0, stop: int | None = None, num_frames: int | None = None) -> AgentTracks:
        """Frames ``start .. stop`` as an :class:`AgentTracks`, padded with absent frames to ``num_frames``."""
        frames = self.frames[start:stop]
        t = num_frames or len(frames)
        n = len(self.kinds)
        data = np.zeros((t, n, 5))
        valid = np.zeros((t, n), bool)
        for k, frame in enumerate(frames[:t]):
            if frame:
                cols = np.fromiter(frame.keys(), dtype=np.int64, count=len(frame))
                data[k, cols] = np.array(list(frame.values()))
                valid[k, cols] = True
        sizes = np.array(self.sizes, dtype=np.float64).reshape(n, 2)
        return AgentTracks(
            ids=tuple(self.columns),
            kind=np.array(self.kinds, dtype=np.int8),
            length=sizes[:, 0].copy(),
            width=sizes[:, 1].copy(),
            center=data[..., :2].copy(),
            heading=data[..., 2].copy(),
            velocity=data[..., 3:5].copy(),
            valid=valid,
        )

    def red_lights(
        self, ids: tuple[str, ...], polygons: Ragged, start: int = 0, stop: int | None = None, num_frames: int | None = None
    ) -> RedLights:
        frames = self.red[start:stop]
        t = num_frames or len(frames)
        active = np.zeros((t, len(ids)), bool)
        if frames:
            active[: len(frames)] = np.stack(frames)[:t]
        return RedLights(ids, polygons, active)


class SumoWorld:
    """A running SUMO simulation of one built scenario. Use as a context manager."""

    def __init__(self, built: BuiltScenario, expert: bool = False, shadow: bool = True):
        self.sumo = libsumo
        self.built = built
        self.spec: ScenarioSpec = built.spec
        self.expert = expert
        self.shadow = shadow  # keep the straddling ego visible to the second lane (see the module docstring)
        self.recorder = EpisodeRecorder()
        self.step_index = 0
        self.map: SumoMap = scenario_map(built.net_file, self.spec.ego.route, self.spec.ego.lane, self.spec.ego.position)
        self._events_done: set[tuple[str, int]] = set()
        self._collisions: list[dict] = []
        self._shadow_lane: str | None = None
        self._red_links: list[tuple[str, int, str]] = []
        self._jaywalkers: JaywalkerControl | None = None
        self._lane_lines: dict[int, PolylineIndex] = {}  # lane index -> its centreline's PolylineIndex
        # vehicle id -> (kind, length, width): fixed for a vehicle's life, so asked of SUMO once (three of the six
        # calls a vehicle cost each recorded step); dropped when it arrives, in case its id comes back
        self._vehicle_shapes: dict[str, tuple] = {}
        self._route_line = PolylineIndex.build(self.map.geometry.centerline)  # progress, every step
        # The expert's curve speeds, along the lanes SUMO's own driver takes (see expert_speed, route_lanes.driver_lanes)
        self._curve_speeds = curve_speeds(self.map.driver_centerline) if expert else None
        self._driver_line = PolylineIndex.build(self.map.driver_centerline) if expert else None
        self._lateral = 0.0  # the expert's offset from its lane's centre [m], SUMO's, at the last step
        self._lateral_speed = 0.0  # [m/s] the sideways speed limit set for the last step

    # -- lifecycle -------------------------------------------------------------------------------

    def __enter__(self) -> "SumoWorld":
        cmd = ["sumo", "-n", str(self.built.net_file), "-r", ",".join(str(p) for p in route_files(self.built))]
        for key, value in SUMO_OPTIONS.items():
            cmd += [f"--{key}", value]
        cmd += ["--seed", str(self.spec.seed)]
        self.sumo.start(cmd)
        self._red_links = self._red_light_links()
        jaywalkers = {a.id for a in self.spec.actors if a.kind == "pedestrian" and a.events}
        self._jaywalkers = JaywalkerControl(self.sumo, jaywalkers, heading_to_sumo, self._lane_of)
        warmup = self.spec.background.warmup
        self.sumo.simulationStep(warmup if warmup > 0 else 0.0)  # inserts the ego and the t = 0 actors
        for _ in range(INSERTION_WAIT if warmup > 0 else 0):  # after a warm-up, traffic may hold the ego back
            if EGO_ID in self.sumo.vehicle.getIDList():
                break
            self.sumo.simulationStep()
        self._jaywalkers.register_new()
        if EGO_ID not in self.sumo.vehicle.getIDList():
            raise RuntimeError(
                f"{self.spec.scenario_id}: SUMO could not insert the ego "
                f"(route {self.spec.ego.route}, lane {self.spec.ego.lane}, "
                f"position {self.spec.ego.position}); check ego.position against the edge length"
            )
        present = set(self.sumo.vehicle.getIDList())
        missing = [a.id for a in self.spec.actors if a.kind != "pedestrian" and a.depart <= 0.0 and a.id not in present]
        if missing:
            raise RuntimeError(
                f"{self.spec.scenario_id}: SUMO could not insert the actors {missing} at t = 0 "
                "(too close to a vehicle ahead or behind, or past the edge's end); move them"
            )
        if not self.expert:
            self.sumo.vehicle.setSpeedMode(EGO_ID, 0)
            self.sumo.vehicle.setLaneChangeMode(EGO_ID, 0)
        self._ego = self._read_ego()
        self._record()
        return self

    def __exit__(self, *exc) -> None:
        self.sumo.close()

    # -- the ego ---------------------------------------------------------------------------------

    @property
    def time(self) -> float:
        """Seconds since the first recorded frame."""
        return self.step_index * STEP

    @property
    def ego_state(self) -> np.ndarray:
        """The ego's state ``(11,)``: rear axle, world frame."""
        return self._ego.copy()

    def step(self, ego_next: np.ndarray | None = None) -> None:
        """Advance 0.1 s. ``ego_next``: the ego's state after the step (rear axle); None in expert mode."""
        if self.expert:
            self._limit_lateral_speed()
            self._slow_for_curves()
            self._jaywalkers.move(self.time + STEP)
            self.sumo.simulationStep()
            self._ego = self._read_ego()
        else:
            x, y, heading = ego_next[S.X], ego_next[S.Y], ego_next[S.HEADING]
            fx, fy = x + PACIFICA.front * math.cos(heading), y + PACIFICA.front * math.sin(heading)
            self._move_ego(fx, fy, heading_to_sumo(heading))
            if self.shadow:
                self._place_shadow(ego_next)
            self._jaywalkers.move(self.time + STEP)
            self.sumo.simulationStep()
            self.sumo.vehicle.setPreviousSpeed(EGO_ID, float(max(ego_next[S.VELOCITY_X], 0.0)), float(ego_next[S.ACCELERATION_X]))
            self._ego = np.array(ego_next, dtype=np.float64)
        self.step_index += 1
        self._jaywalkers.register_new()
        self._collisions += self._ego_collisions()
        self._fire_events()
        self._record()

    def _move_ego(self, front_x: float, front_y: float, angle: float) -> None:
        """moveToXY the ego's front to (front_x, front_y): keepRoute=2 (anywhere, x and y win), but while SUMO has the ego
        on a junction's internal lane keepRoute=1 (on its route), unless its route is out of moveToXY's reach there (an
        ego leaving the road), where it is 2 again. Moved off the network from an internal lane, SUMO 1.28 crashed on the
        next step (real_braunschweig-1004's reference run segfaulted at t = 27 s: the ego left ``:6_0_4`` for no lane),
        and re-mapping it after that came too late."""
        v = self.sumo.vehicle
        if v.getLaneID(EGO_ID).startswith(":"):
            try:
                v.moveToXY(EGO_ID, "", -1, front_x, front_y, angle, keepRoute=1)
                return
            except libsumo.TraCIException:  # "Could not map vehicle 'ego'": no edge of its route within reach
                pass
        v.moveToXY(EGO_ID, "", -1, front_x, front_y, angle, keepRoute=2)

    def _read_ego(self) -> np.ndarray:
        """The ego's rear-axle pose, speed and acceleration as SUMO has it (the expert's, or the inserted ego's at t = 0).
        Its yaw rate, yaw acceleration and steering stay 0: an episode derives the expert's from its whole heading
        record (:func:`simbench.sim.episode.with_smoothed_yaw`), which step differences here would only jitter."""
        v = self.sumo.vehicle
        fx, fy = v.getPosition(EGO_ID)
        heading = heading_from_sumo(v.getAngle(EGO_ID))
        state = np.zeros(STATE_SIZE)
        state[S.X] = fx - PACIFICA.front * math.cos(heading)
        state[S.Y] = fy - PACIFICA.front * math.sin(heading)
        state[S.HEADING] = heading
        state[S.VELOCITY_X] = v.getSpeed(EGO_ID)
        state[S.ACCELERATION_X] = v.getAcceleration(EGO_ID)
        return state

    def _slow_for_curves(self) -> None:
        """Cap the expert's speed ahead of a curve (:mod:`simbench.sim.expert_speed`) with SUMO's per-vehicle
        maxSpeed, lowered by at most DECELERATION a step (SUMO clamps a car above its maxSpeed at once, at up to the
        emergency deceleration, where a scenario starts too fast before a curve)."""
        center = rear_axle_to_center(self._ego[:3], PACIFICA)
        cap = speed_cap(*self._curve_speeds, float(self._driver_line.project(center[:2])[0]))
        speed = float(self._ego[S.VELOCITY_X])
        self.sumo.vehicle.setMaxSpeed(EGO_ID, min(max(cap, speed - DECELERATION * STEP), EGO_MAX_SPEED))

    def _limit_lateral_speed(self) -> None:
        """Shape the expert's next sideways step as a person's lane change.

        SUMO's continuous lane change moves sideways at a constant lane width / duration from the first step to the
        last, whatever the speed: a path angle that jumps on and off (5 deg at 12 m/s, 45 deg at 1 m/s). Here the
        sideways speed is at most LATERAL_SPEED_FACTOR times the speed, and it ramps up and down at
        LATERAL_ACCELERATION (a trapezoid: about 5 s for a 3.2 m lane at 12 m/s, as people take 4-6 s)."""
        lateral = float(self.sumo.vehicle.getLateralLanePosition(EGO_ID))
        previous, self._lateral = self._lateral, lateral
        if abs(lateral) < 1e-6 and abs(previous) < 1e-6:
            self._lateral_speed = 0.0  # in lane: a lane change starts from rest
        ramp = LATERAL_ACCELERATION * STEP
        limit = min(LANE_CHANGE_SPEED, LATERAL_SPEED_FACTOR * float(self._ego[S.VELOCITY_X]), self._lateral_speed + ramp)
        if abs(lateral) < abs(previous):  # on the new lane, closing in on its centre: brake the sideways motion
            limit = min(limit, max(math.sqrt(2.0 * LATERAL_ACCELERATION * abs(lateral)), ramp))
        self._lateral_speed = limit
        self.sumo.vehicle.setMaxSpeedLat(EGO_ID, max(limit, 1e-3))

    def _place_shadow(self, ego_next: np.ndarray) -> None:
        """Keep a shadow on the second lane the ego's box covers, or remove it (see the module docstring)."""
        v = self.sumo.vehicle
        lane_ids = self.map.geometry.lanes.ids
        center = rear_axle_to_center(ego_next[:3], PACIFICA)
        own, _, _ = self._lane_of(center[0], center[1])
        other = None
        c, s = math.cos(ego_next[S.HEADING]), math.sin(ego_next[S.HEADING])
        for side in (1.0, -1.0):  # left and right edges of the box, at its centre
            px = center[0] - side * s * PACIFICA.width / 2
            py = center[1] + side * c * PACIFICA.width / 2
            lane, pos, dist = self._lane_of(px, py)
            if lane and lane != own and not lane.startswith(":") and dist < 1e-6 + 10:
                other = (lane, pos)
                break
        if other is None:
            if self._shadow_lane is not None and SHADOW_ID in v.getIDList():
                v.remove(SHADOW_ID)
            self._shadow_lane = None
            return
        lane, pos = other
        if lane not in lane_ids:
            return
        edge = lane.rsplit("_", 1)[0]
        front = min(pos + PACIFICA.length / 2, self.sumo.lane.getLength(lane))
        if SHADOW_ID not in v.getIDList():
            self.sumo.route.add(f"{SHADOW_ID}.route.{self.step_index}", [edge])
            # A policy may drive the ego faster than its type or the lane allows (moveToXY does not care); SUMO refuses
            # such a departure speed, and the shadow's own speed is never used (it is moved, not driven).
            type_id = v.getTypeID(EGO_ID)
            limit = min(self.sumo.vehicletype.getMaxSpeed(type_id), self.sumo.lane.getMaxSpeed(lane))
            v.add(
                SHADOW_ID,
                f"{SHADOW_ID}.route.{self.step_index}",
                typeID=type_id,
                departLane=lane.rsplit("_", 1)[1],
                departPos=f"{front:.2f}",
                departSpeed=f"{min(max(ego_next[S.VELOCITY_X], 0.0), limit):.2f}",
            )
            v.setSpeedMode(SHADOW_ID, 0)
            v.setLaneChangeMode(SHADOW_ID, 0)
        x, y = self.sumo.simulation.convert2D(edge, front, int(lane.rsplit("_", 1)[1]))
        v.moveToXY(SHADOW_ID, edge, int(lane.rsplit("_", 1)[1]), x, y, heading_to_sumo(ego_next[S.HEADING]), keepRoute=1)
        self._shadow_lane = lane

    def _lane_of(self, x: float, y: float) -> tuple[str, float, float]:
        """(lane id, SUMO's position along it, distance to its centreline) of the car lane whose polygon holds the
        point (the nearest centreline where several do); ("", 0, inf) on none. From the map's own lane polygons:
        SUMO's ``convertRoad`` searches the whole network, 4 ms a call on a city (as long as a simulation step)."""
        point = np.array([x, y])
        _, hits = self.map.lane_polygons.contains(point[None])
        if len(hits) == 0:
            return "", 0.0, math.inf
        projected = [(*self._lane_line(int(k)).project(point), int(k)) for k in hits]  # (arc, distance, lane)
        arc, dist, k = min(projected, key=lambda a: (float(a[1]), a[2]))
        line = self._lane_line(k)
        shape_length = float(line.cum[-1])
        lane_id = self.map.geometry.lanes.ids[k]
        scale = self.sumo.lane.getLength(lane_id) / shape_length if shape_length > 0 else 0.0  # SUMO's lane length
        return lane_id, float(arc) * scale, float(dist)

    def _lane_line(self, k: int) -> PolylineIndex:
        """Lane ``k``'s centreline index, built on first use (a step asks for the same few lanes again and again)."""
        line = self._lane_lines.get(k)
        if line is None:
            line = self._lane_lines[k] = PolylineIndex.build(self.map.geometry.lanes.centerlines[k])
        return line

    # -- scripted actors ---------------------------------------------------------------------------

    def _fire_events(self) -> None:
        present = set(self.sumo.vehicle.getIDList()) | set(self._jaywalkers.walkers)
        for actor in self.spec.actors:
            if actor.id not in present:
                continue
            for k, event in enumerate(actor.events):
                if (actor.id, k) in self._events_done or not self._triggered(actor.id, event.when):
                    continue
                self._events_done.add((actor.id, k))
                self._act(actor.id, event.do)

    def _triggered(self, actor_id: str, when) -> bool:
        if when.time is not None:
            return self.time >= when.time - 1e-9
        walker = self._jaywalkers.walkers.get(actor_id)
        if walker is not None:
            (ax, ay), speed = walker.position(self.time), float(np.hypot(*walker.velocity(self.time, STEP)))
        else:
            (ax, ay), speed = self.sumo.vehicle.getPosition(actor_id), self.sumo.vehicle.getSpeed(actor_id)
        ego = self._ego
        center = rear_axle_to_center(ego[:3], PACIFICA)
        distance = math.hypot(ax - center[0], ay - center[1])
        if when.distance is not None:
            return distance <= when.distance
        closing = ego[S.VELOCITY_X] - speed
        return closing > 0 and distance / closing <= when.ttc

    def _act(self, actor_id: str, action) -> None:
        v = self.sumo.vehicle
        if action.kind == "brake":  # decelerate at `decel` to `speed`, then hold it
            v.setEmergencyDecel(actor_id, max(action.decel, v.getEmergencyDecel(actor_id)))
            v.setDecel(actor_id, action.decel)
            v.setSpeed(actor_id, action.speed)
        elif action.kind == "cut_in":  # sideways at a constant speed, lane centre to lane centre in `duration`
            v.setLaneChangeMode(actor_id, 0)
            v.setMaxSpeedLat(actor_id, max(self._lane_offset(actor_id, action.lane), 0.1) / action.duration)
            v.changeLane(actor_id, action.lane, action.duration)  # SUMO's duration: how long the request stands
        elif action.kind == "set_speed":
            v.setSpeed(actor_id, action.speed)
        elif action.kind == "run_red_light":
            v.setSpeedMode(actor_id, 7)  # keep safe speed and accel limits; ignore lights and right of way
        elif action.kind == "jaywalk":
            self._jaywalkers.step_out(actor_id, action.speed, action.duration, self.time)

    def _lane_offset(self, vehicle_id: str, lane: int) -> float:
        """Lateral distance [m] from a vehicle's lane centre to the centre of lane index ``lane`` of its edge
        (0 if that lane does not exist: SUMO then ignores the change)."""
        edge, own = self.sumo.vehicle.getRoadID(vehicle_id), self.sumo.vehicle.getLaneIndex(vehicle_id)
        if not 0 <= lane < self.sumo.edge.getLaneNumber(edge):
            return 0.0
        low, high = sorted((own, lane))
        widths = [self.sumo.lane.getWidth(f"{edge}_{k}") for k in range(low, high + 1)]
        return sum(widths) - (widths[0] + widths[-1]) / 2

    # -- recording -------------------------------------------------------------------------------

    def _record(self) -> None:
        v, p = self.sumo.vehicle, self.sumo.person
        shapes = self._vehicle_shapes
        for vid in self.sumo.simulation.getArrivedIDList():
            shapes.pop(vid, None)
        agents = {}
        for vid in v.getIDList():
            if vid in (EGO_ID, SHADOW_ID) or self._jaywalkers.is_shadow(vid):
                continue
            fx, fy = v.getPosition(vid)
            heading = heading_from_sumo(v.getAngle(vid))
            speed = v.getSpeed(vid)
            shape = shapes.get(vid)
            if shape is None:
                kind = AgentType.BICYCLE if v.getVehicleClass(vid) == "bicycle" else AgentType.VEHICLE
                shape = shapes[vid] = (kind, v.getLength(vid), v.getWidth(vid))
            kind, length, width = shape
            c, s = math.cos(heading), math.sin(heading)
            agents[vid] = (kind, length, width, fx - length / 2 * c, fy - length / 2 * s, heading, speed * c, speed * s)
        for pid in p.getIDList():
            x, y = p.getPosition(pid)
            heading = heading_from_sumo(p.getAngle(pid))
            speed = p.getSpeed(pid)
            vx, vy = speed * math.cos(heading), speed * math.sin(heading)
            if pid in self._jaywalkers.walkers:  # SUMO reports speed 0 for a person it does not move
                vx, vy = self._jaywalkers.walkers[pid].velocity(self.time, STEP)
            agents[pid] = (AgentType.PEDESTRIAN, p.getLength(pid), p.getWidth(pid), x, y, heading, vx, vy)
        self.recorder.add_frame(agents, self._red_now())

    def _red_light_links(self) -> list[tuple[str, int, str]]:
        """(traffic light, link index, internal lane) of each on-route signalised connection."""
        lanes = self.map.geometry.lanes
        on_route = {lanes.ids[i] for i in self.map.geometry.route} | set(self.map.driver_route)  # SUMO's driver's too
        links = []
        for tls in self.sumo.trafficlight.getIDList():
            for i, controlled in enumerate(self.sumo.trafficlight.getControlledLinks(tls)):
                for _, _, via in controlled:
                    if via in on_route:
                        links.append((tls, i, via))
        return links

    @property
    def red_light_ids(self) -> tuple[str, ...]:
        return tuple(via for _, _, via in self._red_links)

    @property
    def red_light_polygons(self) -> Ragged:
        lanes = self.map.geometry.lanes
        index = self.map.lane_index
        return Ragged.from_rows([lanes.polygons[index[via]] for via in self.red_light_ids])

    def _red_now(self) -> np.ndarray:
        states = {}
        red = np.zeros(len(self._red_links), bool)
        for k, (tls, i, _) in enumerate(self._red_links):
            if tls not in states:
                states[tls] = self.sumo.trafficlight.getRedYellowGreenState(tls)
            red[k] = states[tls][i] in "rR"
        return red

    def _ego_collisions(self) -> list[dict]:
        out = []
        for c in self.sumo.simulation.getCollisions():
            shadow = SHADOW_ID in (c.collider, c.victim) or any(map(self._jaywalkers.is_shadow, (c.collider, c.victim)))
            if EGO_ID in (c.collider, c.victim) and not shadow:
                out.append({"step": self.step_index, "collider": c.collider, "victim": c.victim, "type": c.type})
        return out

    @property
    def collisions(self) -> list[dict]:
        """SUMO's own collision reports involving the ego (it re-reports an overlap every step)."""
        return list(self._collisions)

    def navigation_command(self) -> NavigationCommand:
        """The turn at the next junction of the route, from SUMO's direction of the connection leaving the ego's lane."""
        lane = self.sumo.vehicle.getLaneID(EGO_ID) if EGO_ID in self.sumo.vehicle.getIDList() else ""
        direction = self.map.turn_at.get(lane, "s")
        if direction in "lL":
            return NavigationCommand.LEFT
        return NavigationCommand.RIGHT if direction in "rR" else NavigationCommand.STRAIGHT

    def ego_route_progress(self) -> float:
        """Arc length [m] of the ego's box centre along the route centreline."""
        ego = self._ego
        center = rear_axle_to_center(ego[:3], PACIFICA)
        arc, _ = self._route_line.project(center[:2])
        return float(arc)
