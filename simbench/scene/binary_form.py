"""The binary Scene form: one :mod:`simbench.util.arrayfile` file, memory-mapped on load."""

from __future__ import annotations

import os

import numpy as np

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
    SceneMeta,
)
from simbench.states import VehicleParameters
from simbench.trajectory import Trajectory
from simbench.util.arrayfile import read_arrays, write_arrays

FORMAT = "simbench-scene-binary"
VERSION = 1
_RAGGED = ("lanes.centerlines", "lanes.polygons", "lanes.successors", "areas.polygons", "red_lights.polygons")


def scene_to_arrays(scene: Scene) -> tuple[dict[str, np.ndarray], dict]:
    """Flat named arrays and a JSON-serialisable meta dict for ``scene``."""
    a, lanes, m = scene.agents, scene.map.lanes, scene.map
    arrays = {
        "ego.pose": scene.ego.pose, "ego.velocity": scene.ego.velocity, "ego.acceleration": scene.ego.acceleration,
        "history.t": scene.history.t, "history.states": scene.history.states,
        "agents.kind": a.kind, "agents.length": a.length, "agents.width": a.width, "agents.center": a.center,
        "agents.heading": a.heading, "agents.velocity": a.velocity, "agents.valid": a.valid,
        "lanes.width": lanes.width, "lanes.on_route": lanes.on_route, "lanes.is_connector": lanes.is_connector,
        "lanes.speed_limit": lanes.speed_limit, "areas.kind": m.areas.kind, "map.route": m.route,
        "map.centerline": m.centerline, "red_lights.active": scene.red_lights.active,
    }
    ragged = {
        "lanes.centerlines": lanes.centerlines, "lanes.polygons": lanes.polygons, "lanes.successors": lanes.successors,
        "areas.polygons": m.areas.polygons, "red_lights.polygons": scene.red_lights.polygons,
    }
    for name, r in ragged.items():
        arrays[name + ".values"], arrays[name + ".offsets"] = r.values, r.offsets
    for name, traj in (("reference", scene.reference), ("human", scene.human)):
        if traj is not None:
            arrays[name + ".poses"] = traj.poses
            if traj.start is not None:
                arrays[name + ".start"] = traj.start
    past = scene.past_agents
    if past is not None:
        for name in ("kind", "length", "width", "center", "heading", "velocity", "valid"):
            arrays[f"past_agents.{name}"] = getattr(past, name)
    v = scene.ego.vehicle
    meta = {
        "format": FORMAT,
        "version": VERSION,
        "scene": {"id": scene.meta.scene_id, "scenario": scene.meta.scenario, "seed": scene.meta.seed, "t0": scene.meta.t0},
        "ego": {
            "yaw_rate": scene.ego.yaw_rate,
            "steering_angle": scene.ego.steering_angle,
            "vehicle": [v.width, v.front, v.rear, v.wheel_base],
        },
        "ids": {
            "agents": list(a.ids),
            "lanes": list(lanes.ids),
            "areas": list(m.areas.ids),
            "red_lights": list(scene.red_lights.ids),
            **({"past_agents": list(scene.past_agents.ids)} if scene.past_agents is not None else {}),
        },
        "intervals": {n: t.interval for n, t in (("reference", scene.reference), ("human", scene.human)) if t is not None},
        "command": int(scene.command),
    }
    return arrays, meta


def scene_from_arrays(arr: dict[str, np.ndarray], meta: dict, source: str = "scene") -> Scene:
    """Rebuild a Scene from :func:`scene_to_arrays` output; a foreign or newer format raises ``ValueError``."""
    if meta.get("format") != FORMAT:
        raise ValueError(f"{source}: expected format {FORMAT!r}, got {meta.get('format')!r}")
    if meta.get("version") != VERSION:
        raise ValueError(
            f"{source}: expected format version {VERSION}, got {meta.get('version')!r}; rebuild it with this simbench"
        )
    try:
        rag = {n: Ragged(arr[n + ".values"], arr[n + ".offsets"]) for n in _RAGGED}
        ids = meta["ids"]
        trajectories = {
            n: Trajectory(arr[n + ".poses"], meta["intervals"][n], arr.get(n + ".start")) if n + ".poses" in arr else None
            for n in ("reference", "human")
        }
        return Scene(
            meta=SceneMeta(meta["scene"]["id"], meta["scene"]["scenario"], meta["scene"]["seed"], meta["scene"]["t0"]),
            ego=EgoState(
                arr["ego.pose"],
                arr["ego.velocity"],
                arr["ego.acceleration"],
                meta["ego"]["yaw_rate"],
                meta["ego"]["steering_angle"],
                VehicleParameters(*meta["ego"]["vehicle"]),
            ),
            history=EgoHistory(arr["history.t"], arr["history.states"]),
            agents=AgentTracks(
                tuple(ids["agents"]),
                arr["agents.kind"],
                arr["agents.length"],
                arr["agents.width"],
                arr["agents.center"],
                arr["agents.heading"],
                arr["agents.velocity"],
                arr["agents.valid"],
            ),
            map=MapGeometry(
                Lanes(
                    tuple(ids["lanes"]),
                    rag["lanes.centerlines"],
                    rag["lanes.polygons"],
                    arr["lanes.width"],
                    rag["lanes.successors"],
                    arr["lanes.on_route"],
                    arr["lanes.is_connector"],
                    arr["lanes.speed_limit"],
                ),
                Areas(tuple(ids["areas"]), arr["areas.kind"], rag["areas.polygons"]),
                arr["map.route"],
                arr["map.centerline"],
            ),
            red_lights=RedLights(tuple(ids["red_lights"]), rag["red_lights.polygons"], arr["red_lights.active"]),
            reference=trajectories["reference"],
            human=trajectories["human"],
            command=NavigationCommand(meta["command"]),
            past_agents=_past_agents(arr, ids),
        )
    except KeyError as e:
        raise ValueError(f"{source}: missing field {e.args[0]!r}") from None


def _past_agents(arr: dict, ids: dict) -> AgentTracks | None:
    if "past_agents" not in ids:
        return None
    p = {name: arr[f"past_agents.{name}"] for name in ("kind", "length", "width", "center", "heading", "velocity", "valid")}
    return AgentTracks(tuple(ids["past_agents"]), **p)


def save_scene_binary(scene: Scene, path: str | os.PathLike) -> None:
    """Write ``scene`` in the binary form, atomically."""
    arrays, meta = scene_to_arrays(scene)
    write_arrays(path, arrays, meta)


def load_scene_binary(path: str | os.PathLike, validate: bool = True) -> Scene:
    """Memory-map a binary scene. Arrays are read-only views; ``validate`` checks shapes and values."""
    arrays, meta = read_arrays(path)
    scene = scene_from_arrays(arrays, meta, str(path))
    return scene.validate() if validate else scene
