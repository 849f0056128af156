"""PDM-Closed's world model (NAVSIM's ``PDMObservation.update``): the t0 agents extrapolated at constant velocity
and held for 0.2 s at a time, and the t0 red lights held.

An agent moves at its t0 speed along its box heading, or the opposite way when its velocity points backwards
(``PDMObjectManager.add_object``); its box keeps its t0 heading. The forecast is sampled every 0.2 s
(``observation_sample_res=2``) and a 0.1 s frame shows the sample at or before it, as ``PDMObservation``'s
``__getitem__`` does for both the proposals' leader search and their scoring.
"""

from __future__ import annotations

import numpy as np

from simbench import (
    NUM_AGENT_FRAMES,
    STEP,
    AgentTracks,
    AgentType,
    EgoHistory,
    MapGeometry,
    Observation,
    RedLights,
    Scene,
    SceneMeta,
)

SAMPLE_FRAMES = 2  # frames per forecast sample (0.2 s)
#: Nearest objects kept per type within the radius (NAVSIM's PDMObjectManager).
KEEP = {AgentType.VEHICLE: 50, AgentType.PEDESTRIAN: 25, AgentType.BICYCLE: 10, AgentType.STATIC: 50}
RADIUS = 100.0  # [m]


def constant_velocity_agents(obs: Observation, num_frames: int = NUM_AGENT_FRAMES) -> AgentTracks:
    """The agents valid at t0 within RADIUS (the nearest KEEP of each kind), moving at their t0 speed along their
    heading (or against it when moving backwards); static objects stay put. Frames hold each 0.2 s sample."""
    a = obs.agents
    now = a.valid[-1].copy()
    center0 = a.center[-1]
    distance = np.linalg.norm(center0 - obs.ego.pose[:2], axis=1)
    now &= distance <= RADIUS
    for kind, count in KEEP.items():
        of_kind = np.flatnonzero(now & (a.kind == kind))
        if len(of_kind) > count:
            now[of_kind[np.argsort(distance[of_kind])[count:]]] = False
    idx = np.flatnonzero(now)
    t = (np.arange(num_frames) // SAMPLE_FRAMES) * SAMPLE_FRAMES * STEP
    heading = a.heading[-1, idx]
    velocity = a.velocity[-1, idx]
    forward = np.cos(heading) * velocity[:, 0] + np.sin(heading) * velocity[:, 1] >= 0
    direction = np.where(forward, heading, heading + np.pi)
    dxy = np.linalg.norm(velocity, axis=1)[:, None] * np.stack([np.cos(direction), np.sin(direction)], axis=1)
    dxy[a.kind[idx] == AgentType.STATIC] = 0.0
    center = center0[idx][None] + t[:, None, None] * dxy[None]
    return AgentTracks(
        ids=tuple(a.ids[i] for i in idx), kind=a.kind[idx], length=a.length[idx], width=a.width[idx],
        center=center, heading=np.broadcast_to(heading, (num_frames, len(idx))).copy(),
        velocity=np.broadcast_to(dxy, (num_frames, len(idx), 2)).copy(), valid=np.ones((num_frames, len(idx)), bool),
    )


def forecast_scene(obs: Observation, num_frames: int = NUM_AGENT_FRAMES) -> Scene:
    """The scene PDM-Closed scores its proposals in: forecast agents, lights held from t0, no history (HC = 1)."""
    lanes = obs.lanes
    route = np.flatnonzero(lanes.on_route)
    red = obs.red_lights
    active = (
        np.broadcast_to(red.active[-1:], (num_frames, len(red.ids))).copy()
        if red.active.size
        else np.zeros((num_frames, len(red.ids)), bool)
    )
    return Scene(
        meta=SceneMeta(f"{obs.scenario_id}@{obs.time:.1f}:pdm-forecast"),
        ego=obs.ego,
        history=EgoHistory.empty(),
        agents=constant_velocity_agents(obs, num_frames),
        map=MapGeometry(lanes, obs.areas, route, obs.route_centerline),
        red_lights=RedLights(red.ids, red.polygons, active),
    )
