"""The JSON Scene form (``docs/scene-format.md``): versioned, writable by hand, validated field by field.

Errors name the file, the field path, what was expected and what was given, e.g.
``scene.json: map.lanes[2].width: expected a positive number [m], got -3``.
"""

from __future__ import annotations

import difflib
import json
import os
from pathlib import Path

import numpy as np

from simbench.scene.builder import lane_polygon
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
from simbench.states import PACIFICA, STATE_SIZE, STEP, VehicleParameters
from simbench.states import StateIndex as S
from simbench.trajectory import Trajectory
from simbench.util.atomic_files import write_text_atomic
from simbench.util.jsonfile import JsonValueError, is_finite_number, number_array, read_json, shown

FORMAT = "simbench-scene"
VERSION = 1
#: The most frames an agent table may hold (the scenes' own are 51, or 16 for past agents): bounds the memory a file can ask for.
MAX_FRAMES = 10_000


class SceneFormatError(ValueError):
    """A JSON scene that does not follow the format; the message names the field."""


class _Reader:
    """Typed access to a JSON object that reports ``source: path: expected ..., got ...``."""

    def __init__(self, value, path: str, source: str):
        self.value, self.path, self.source = value, path, source

    def fail(self, expected: str, got=None) -> SceneFormatError:
        where = f"{self.path}: " if self.path else ""  # "" is the document itself
        return SceneFormatError(f"{self.source}: {where}expected {expected}, got {shown(self.value if got is None else got)}")

    def _child(self, value, key) -> "_Reader":
        sep = f"[{key}]" if isinstance(key, int) else ('[""]' if key == "" else f".{key}" if self.path else key)
        return _Reader(value, self.path + sep, self.source)

    def obj(self, allowed: set[str]) -> "_Reader":
        if not isinstance(self.value, dict):
            raise self.fail("an object")
        unknown = sorted(set(self.value) - allowed)
        if unknown:
            close = difflib.get_close_matches(unknown[0], allowed, n=1, cutoff=0.5)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise self._child(None, unknown[0]).fail(f"one of the known keys {sorted(allowed)}{hint}", unknown[0])
        return self

    def get(self, key: str, default=...) -> "_Reader":
        if key not in self.value:
            if default is ...:
                raise self._child(None, key).fail("a value (required field is missing)", "<missing>")
            return self._child(default, key)
        return self._child(self.value[key], key)

    def has(self, key: str) -> bool:
        return key in self.value and self.value[key] is not None

    def items(self) -> list["_Reader"]:
        if not isinstance(self.value, list):
            raise self.fail("a list")
        return [self._child(v, i) for i, v in enumerate(self.value)]

    def number(self, positive: bool = False, unit: str = "") -> float:
        v = self.value
        if not is_finite_number(v) or (positive and v <= 0):
            raise self.fail(("a positive number" if positive else "a finite number") + (f" [{unit}]" if unit else ""))
        return float(v)

    def integer(self, minimum: int | None = None, maximum: int | None = None) -> int:
        v = self.value
        is_int = isinstance(v, int) and not isinstance(v, bool)
        if not is_int or (minimum is not None and v < minimum) or (maximum is not None and v > maximum):
            bounds = [f"{op} {b}" for op, b in ((">=", minimum), ("<=", maximum)) if b is not None]
            raise self.fail(f"an integer {' and '.join(bounds)}".rstrip())
        return v

    def string(self) -> str:
        if not isinstance(self.value, str):
            raise self.fail("a string")
        return self.value

    def boolean(self) -> bool:
        if not isinstance(self.value, bool):
            raise self.fail("true or false")
        return self.value

    def choice(self, options: dict) -> int:
        if not isinstance(self.value, str) or self.value not in options:
            raise self.fail(f"one of {sorted(options)}")
        return options[self.value]

    def array(self, shape: tuple, what: str) -> np.ndarray:
        """Finite numbers of ``shape`` (None, first axis only: any size); a wrong row or number is named by its index."""
        rows = tuple(f"a list of {n} numbers" for n in shape[1:])
        try:
            return number_array(self.value, shape, (what, *rows))
        except JsonValueError as e:
            raise _Reader(e.got, self.path + e.where, self.source).fail(e.expected) from None


def _names(enum) -> dict[str, int]:
    return {e.name.lower(): int(e) for e in enum}


def scene_from_json(data: dict, source: str = "scene") -> Scene:
    """Parse a JSON scene object; raises :class:`SceneFormatError` naming the field."""
    try:
        return _scene(_Reader(data, "", source))
    except SceneFormatError:
        raise
    except ValueError as e:  # a record-level check (Scene.validate, Trajectory) that the reader did not catch first
        raise SceneFormatError(f"{source}: {e}") from None


def _scene(r: _Reader) -> Scene:
    r.obj(
        {
            "format",
            "version",
            "id",
            "scenario",
            "seed",
            "t0",
            "command",
            "ego",
            "history",
            "agents",
            "past_agents",
            "map",
            "red_lights",
            "reference",
            "human",
        }
    )
    if r.get("format").value != FORMAT:
        raise r.get("format").fail(f"{FORMAT!r}")
    if isinstance(r.get("version").value, bool) or r.get("version").value != VERSION:
        raise r.get("version").fail(f"version {VERSION} (this simbench reads version {VERSION} only)")
    frames = r.get("agents").obj({"num_frames", "tracks"}).get("num_frames", NUM_AGENT_FRAMES).integer(1, MAX_FRAMES)
    map_, lane_ids = _map(r.get("map"))
    return Scene(
        meta=SceneMeta(
            r.get("id").string(), r.get("scenario", "").string(), r.get("seed", 0).integer(), r.get("t0", 0.0).number()
        ),
        ego=_ego(r.get("ego")),
        history=_history(r.get("history", [])),
        agents=_agents(r.get("agents"), frames),
        map=map_,
        red_lights=_red_lights(r.get("red_lights", []), frames, lane_ids, map_.lanes),
        reference=_trajectory(r.get("reference")) if r.has("reference") else None,
        human=_trajectory(r.get("human")) if r.has("human") else None,
        command=NavigationCommand(r.get("command", "straight").choice(_names(NavigationCommand))),
        past_agents=_agents(
            r.get("past_agents"), r.get("past_agents").obj({"num_frames", "tracks"}).get("num_frames", 16).integer(1, MAX_FRAMES)
        )
        if r.has("past_agents")
        else None,
    ).validate()


def _ego(r: _Reader) -> EgoState:
    r.obj({"pose", "velocity", "acceleration", "yaw_rate", "steering_angle", "vehicle"})
    vehicle = PACIFICA
    if r.has("vehicle"):
        v = r.get("vehicle").obj({"width", "front", "rear", "wheel_base"})
        vehicle = VehicleParameters(*(v.get(k).number(positive=True, unit="m") for k in ("width", "front", "rear", "wheel_base")))
    return EgoState(
        pose=r.get("pose").array((3,), "[x, y, heading] in metres and radians"),
        velocity=r.get("velocity", [0.0, 0.0]).array((2,), "[vx, vy] in m/s, ego frame"),
        acceleration=r.get("acceleration", [0.0, 0.0]).array((2,), "[ax, ay] in m/s^2, ego frame"),
        yaw_rate=r.get("yaw_rate", 0.0).number(),
        steering_angle=r.get("steering_angle", 0.0).number(),
        vehicle=vehicle,
    )


def _history(r: _Reader) -> EgoHistory:
    entries = r.items()
    t = np.zeros(len(entries))
    states = np.zeros((len(entries), STATE_SIZE))
    for k, e in enumerate(entries):
        e.obj({"t", "pose", "velocity", "acceleration", "yaw_rate"})
        t[k] = e.get("t").number(unit="s")
        states[k, :3] = e.get("pose").array((3,), "[x, y, heading]")
        states[k, S.VELOCITY_X : S.VELOCITY_Y + 1] = e.get("velocity", [0.0, 0.0]).array((2,), "[vx, vy]")
        states[k, S.ACCELERATION_X : S.ACCELERATION_Y + 1] = e.get("acceleration", [0.0, 0.0]).array((2,), "[ax, ay]")
        states[k, S.ANGULAR_VELOCITY] = e.get("yaw_rate", 0.0).number()
    if len(t) and (np.any(t[1:] <= t[:-1]) or t[-1] > 0):  # compared, not subtracted: no overflow on huge times
        raise r.fail("entries with strictly increasing times t <= 0 s", [float(x) for x in t])
    return EgoHistory(t, states)


def _agents(r: _Reader, frames: int) -> AgentTracks:
    tracks = r.get("tracks", []).items()
    n = len(tracks)
    center, heading = np.zeros((frames, n, 2)), np.zeros((frames, n))
    velocity, valid = np.zeros((frames, n, 2)), np.zeros((frames, n), bool)
    ids, kind, length, width = [], np.zeros(n, np.int8), np.zeros(n), np.zeros(n)
    for k, tr in enumerate(tracks):
        tr.obj(
            {
                "id",
                "type",
                "length",
                "width",
                "start_frame",
                "end_frame",
                "center",
                "heading",
                "velocity",
                "valid",
                "constant_velocity",
            }
        )
        ids.append(tr.get("id").string())
        kind[k] = tr.get("type").choice(_names(AgentType))
        length[k] = tr.get("length").number(positive=True, unit="m")
        width[k] = tr.get("width").number(positive=True, unit="m")
        start = tr.get("start_frame", 0).integer(minimum=0)
        if tr.has("constant_velocity"):
            cv = tr.get("constant_velocity").obj({"center", "heading", "velocity"})
            end = tr.get("end_frame", frames).integer(minimum=start + 1)
            c0 = cv.get("center").array((2,), "[x, y] of the box centre at start_frame")
            v0 = cv.get("velocity", [0.0, 0.0]).array((2,), "[vx, vy] in m/s, world frame")
            rows = slice(start, min(end, frames))
            count = max(0, rows.stop - rows.start)
            with np.errstate(over="ignore", invalid="ignore"):  # huge velocities: checked just below
                moved = c0 + np.arange(count)[:, None] * STEP * v0
            if not np.all(np.isfinite(moved)):
                raise cv.get("velocity").fail("a velocity [m/s] that keeps the centre finite over the track's frames")
            center[rows, k], heading[rows, k] = moved, cv.get("heading").number()
            velocity[rows, k], valid[rows, k] = v0, True
            continue
        c = tr.get("center").array((None, 2), "a list of [x, y] box centres, one per frame from start_frame")
        count = len(c)
        if start + count > frames and start >= frames:  # a start past the end: the start is wrong, not the centres
            raise tr.get("start_frame").fail(f"a frame index below num_frames {frames} (the track has {count} centres)")
        if start + count > frames:
            raise tr.get("center").fail(
                f"at most {frames - start} frames (num_frames {frames} minus start_frame {start})", f"{count} frames"
            )
        rows = slice(start, start + count)
        center[rows, k] = c
        heading[rows, k] = tr.get("heading").array((count,), f"{count} headings [rad], one per centre")
        velocity[rows, k] = tr.get("velocity").array((count, 2), f"{count} [vx, vy] velocities, one per centre")
        mask = np.ones(count, bool) if not tr.has("valid") else np.array([v.boolean() for v in tr.get("valid").items()])
        if len(mask) != count:
            raise tr.get("valid").fail(f"{count} flags, one per centre")
        valid[rows, k] = mask
    if len(set(ids)) != len(ids):
        raise r.get("tracks").fail("unique track ids", sorted({i for i in ids if ids.count(i) > 1}))
    return AgentTracks(tuple(ids), kind, length, width, center, heading, velocity, valid)


def _map(r: _Reader) -> tuple[MapGeometry, dict[str, int]]:
    r.obj({"lanes", "areas", "route", "centerline"})
    lanes = r.get("lanes").items()
    lane_ids = {}
    for k, lane in enumerate(lanes):
        lane.obj({"id", "centerline", "width", "polygon", "successors", "on_route", "connector", "speed_limit"})
        lid = lane.get("id").string()
        if lid in lane_ids:
            raise lane.get("id").fail("a lane id not used before")
        lane_ids[lid] = k
    centerlines, polygons, successors, width = [], [], [], np.zeros(len(lanes))
    for k, lane in enumerate(lanes):
        line = lane.get("centerline").array((None, 2), "a list of at least two [x, y] points")
        if len(line) < 2:
            raise lane.get("centerline").fail("a list of at least two [x, y] points")
        width[k] = lane.get("width").number(positive=True, unit="m")
        centerlines.append(line)
        if lane.has("polygon"):
            polygons.append(_ring(lane.get("polygon"), point_lane=True))
        else:
            polygons.append(_outline(lane, line, width[k]))
        successors.append([_lane_ref(s, lane_ids) for s in lane.get("successors", []).items()])
    areas = r.get("areas", []).items()
    area_ids, area_kind, area_rings = [], np.zeros(len(areas), np.int8), []
    for k, area in enumerate(areas):
        area.obj({"id", "kind", "polygon"})
        area_ids.append(area.get("id").string())
        area_kind[k] = area.get("kind").choice(_names(AreaKind))
        area_rings.append(_ring(area.get("polygon")))
    route = np.array([_lane_ref(x, lane_ids) for x in r.get("route", []).items()], dtype=np.int64)
    if r.has("centerline"):
        centerline = r.get("centerline").array((None, 2), "a list of at least two [x, y] points")
        if len(centerline) < 2:
            raise r.get("centerline").fail("a list of at least two [x, y] points")
    elif len(route):
        centerline = np.concatenate([centerlines[i] if j == 0 else centerlines[i][1:] for j, i in enumerate(route)])
    else:
        raise r.get("centerline", None).fail("a centreline, or a non-empty route to derive it from")
    table = Lanes(
        ids=tuple(lane_ids),
        centerlines=Ragged.from_rows(centerlines),
        polygons=Ragged.from_rows(polygons),
        width=width,
        successors=Ragged.from_rows(successors, width=None, dtype=np.int64),
        on_route=np.array([lane.get("on_route", False).boolean() for lane in lanes], dtype=bool),
        is_connector=np.array([lane.get("connector", False).boolean() for lane in lanes], dtype=bool),
        speed_limit=np.array(
            [lane.get("speed_limit").number(positive=True, unit="m/s") if lane.has("speed_limit") else np.nan for lane in lanes]
        ),
    )
    return MapGeometry(table, Areas(tuple(area_ids), area_kind, Ragged.from_rows(area_rings)), route, centerline), lane_ids


def _outline(lane: _Reader, line: np.ndarray, width: float) -> np.ndarray:
    """The default lane polygon: the centreline offset by +-width/2; it needs a direction at every point."""
    if not np.any(line[1:] != line[:-1]):
        raise lane.get("centerline").fail("at least two distinct [x, y] points (the outline is derived from them)")
    with np.errstate(all="ignore"):  # huge coordinates or a path that doubles back: checked just below
        ring = lane_polygon(line, width)
    if not np.all(np.isfinite(ring)):
        raise lane.get("centerline").fail(
            "points with a direction everywhere and coordinates of a finite outline (or give the lane a polygon)"
        )
    return ring


def _ring(r: _Reader, point_lane: bool = False) -> np.ndarray:
    """A polygon of at least three vertices; with ``point_lane``, also a zero-length lane's one point twice (as
    :func:`~simbench.scene.builder.lane_polygon` outlines SUMO's zero-length junction lanes)."""
    expected = "a polygon: a list of at least three [x, y] vertices" + (
        " (or a zero-length lane's one point twice)" if point_lane else "")
    ring = r.array((None, 2), expected)
    if len(ring) < 3 and not (point_lane and len(ring) == 2 and np.array_equal(ring[0], ring[1])):
        raise r.fail(expected)
    return ring


def _lane_ref(r: _Reader, lane_ids: dict[str, int]) -> int:
    name = r.string()
    if name not in lane_ids:
        raise r.fail(f"a lane id defined in map.lanes ({len(lane_ids)} lanes)")
    return lane_ids[name]


def _red_lights(r: _Reader, frames: int, lane_ids: dict[str, int], lanes: Lanes) -> RedLights:
    lights = r.items()
    active = np.zeros((frames, len(lights)), bool)
    ids, rings = [], []
    for k, light in enumerate(lights):
        light.obj({"id", "polygon", "lane", "red_frames"})
        ids.append(light.get("id").string())
        if light.has("polygon"):
            rings.append(_ring(light.get("polygon")))
        elif light.has("lane"):
            rings.append(lanes.polygons[_lane_ref(light.get("lane"), lane_ids)])
        else:
            raise light.get("polygon", None).fail("a polygon, or a lane whose polygon the light covers")
        if not light.has("red_frames"):
            active[:, k] = True
        for span in light.get("red_frames", []).items():
            bounds = span.items()
            if len(bounds) != 2 or bounds[1].integer(minimum=0) <= bounds[0].integer(minimum=0):
                raise span.fail("[start, stop] frame indices with start < stop (stop exclusive)")
            active[bounds[0].value : bounds[1].value, k] = True
    return RedLights(tuple(ids), Ragged.from_rows(rings), active)


def _trajectory(r: _Reader) -> Trajectory:
    r.obj({"interval", "poses", "start"})
    poses = r.get("poses").array((None, 3), "a list of [x, y, heading] rear-axle poses in the ego frame")
    if len(poses) == 0:
        raise r.get("poses").fail("at least one pose")
    start = None
    if r.has("start"):
        start = r.get("start").array((3,), "an [x, y, heading] rear-axle pose at t0 in the ego frame")[None]
    return Trajectory(poses, r.get("interval", 0.5).number(positive=True, unit="s"), start)


def _tracks_to_json(a: AgentTracks) -> dict:
    tracks = []
    for k, agent_id in enumerate(a.ids):
        frames = np.flatnonzero(a.valid[:, k])
        if len(frames) == 0:
            continue
        lo, hi = int(frames[0]), int(frames[-1]) + 1
        track = {
            "id": agent_id,
            "type": AgentType(int(a.kind[k])).name.lower(),
            "length": float(a.length[k]),
            "width": float(a.width[k]),
            "start_frame": lo,
            "center": a.center[lo:hi, k].tolist(),
            "heading": a.heading[lo:hi, k].tolist(),
            "velocity": a.velocity[lo:hi, k].tolist(),
        }
        if not a.valid[lo:hi, k].all():
            track["valid"] = a.valid[lo:hi, k].tolist()
        tracks.append(track)
    return {"num_frames": a.num_frames, "tracks": tracks}


def scene_to_json(scene: Scene) -> dict:
    """The JSON form of ``scene`` (explicit per-frame arrays; values at invalid frames are not kept)."""
    a, m = scene.agents, scene.map
    lanes = m.lanes
    v = scene.ego.vehicle
    h = scene.history
    out = {
        "format": FORMAT,
        "version": VERSION,
        "id": scene.meta.scene_id,
        "scenario": scene.meta.scenario,
        "seed": scene.meta.seed,
        "t0": scene.meta.t0,
        "command": scene.command.name.lower(),
        "ego": {
            "pose": scene.ego.pose.tolist(),
            "velocity": scene.ego.velocity.tolist(),
            "acceleration": scene.ego.acceleration.tolist(),
            "yaw_rate": scene.ego.yaw_rate,
            "steering_angle": scene.ego.steering_angle,
            "vehicle": {"width": v.width, "front": v.front, "rear": v.rear, "wheel_base": v.wheel_base},
        },
        "history": [
            {
                "t": float(h.t[k]),
                "pose": h.states[k, :3].tolist(),
                "velocity": h.states[k, 3:5].tolist(),
                "acceleration": h.states[k, 5:7].tolist(),
                "yaw_rate": float(h.states[k, S.ANGULAR_VELOCITY]),
            }
            for k in range(len(h.t))
        ],
        "agents": _tracks_to_json(a),
        "map": {
            "lanes": [
                {
                    "id": lid,
                    "centerline": lanes.centerlines[k].tolist(),
                    "width": float(lanes.width[k]),
                    "polygon": lanes.polygons[k].tolist(),
                    "successors": [lanes.ids[s] for s in lanes.successors[k]],
                    "on_route": bool(lanes.on_route[k]),
                    "connector": bool(lanes.is_connector[k]),
                    **({"speed_limit": float(lanes.speed_limit[k])} if np.isfinite(lanes.speed_limit[k]) else {}),
                }
                for k, lid in enumerate(lanes.ids)
            ],
            "areas": [
                {"id": aid, "kind": AreaKind(int(m.areas.kind[k])).name.lower(), "polygon": m.areas.polygons[k].tolist()}
                for k, aid in enumerate(m.areas.ids)
            ],
            "route": [lanes.ids[i] for i in m.route],
            "centerline": m.centerline.tolist(),
        },
        "red_lights": [
            {"id": rid, "polygon": scene.red_lights.polygons[k].tolist(), "red_frames": _spans(scene.red_lights.active[:, k])}
            for k, rid in enumerate(scene.red_lights.ids)
        ],
    }
    for name, traj in (("reference", scene.reference), ("human", scene.human)):
        if traj is not None:
            out[name] = {"interval": traj.interval, "poses": traj.poses[0].tolist()}
            if traj.start is not None:
                out[name]["start"] = traj.start[0].tolist()
    if scene.past_agents is not None:
        out["past_agents"] = _tracks_to_json(scene.past_agents)
    return out


def _spans(mask: np.ndarray) -> list[list[int]]:
    padded = np.concatenate([[False], mask, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return [[int(lo), int(hi)] for lo, hi in zip(edges[::2], edges[1::2])]


def load_scene_json(path: str | os.PathLike) -> Scene:
    """Read and validate a JSON scene file."""
    return scene_from_json(read_json(path, SceneFormatError), str(path))


def save_scene_json(scene: Scene, path: str | os.PathLike) -> None:
    """Write the JSON form of ``scene`` atomically."""
    write_text_atomic(Path(path), json.dumps(scene_to_json(scene), indent=1))
