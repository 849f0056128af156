"""Cutting NAVSIM-style scenes out of an expert episode log (the "human log").

A scene at step k holds the ego at k with its 1.5 s history, the other agents' recorded next 5 s
(the non-reactive log), their last 1.5 s, the red lights per frame, and the human future (the
expert's own next 4 s, 8 poses at 0.5 s). By default actors are sampled at 2 Hz and linearly
interpolated back to 10 Hz as NAVSIM's cache does (a track exists between its first and last 2 Hz
sighting; one seen once is held in every frame) and light states are held 0.5 s; ``native_10hz``
keeps SUMO's 0.1 s states instead (a documented divergence).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from simbench.geometry import polyline_poses, polyline_project, polyline_project_rows, to_local, unwrap_angles, wrap_angle
from simbench.scene.observation import observation_from_scene
from simbench.scene.record import (
    HISTORY_FRAMES,
    NUM_AGENT_FRAMES,
    AgentTracks,
    EgoHistory,
    EgoState,
    MapGeometry,
    NavigationCommand,
    RedLights,
    Scene,
    SceneMeta,
)
from simbench.sim.episode import EpisodeLog
from simbench.states import PACIFICA, STEP
from simbench.trajectory import Trajectory
from simbench.util.identity_memo import IdentityMemo

HUMAN_POSES = 8
HUMAN_INTERVAL = 0.5  # [s]
HISTORY_STEPS = HISTORY_FRAMES - 1  # steps back to t0 - 1.5 s
SUBSAMPLE = 5  # 10 Hz -> 2 Hz


def window(agents: AgentTracks, start: int, count: int) -> AgentTracks:
    """Frames ``start .. start+count`` of ``agents`` (absent past the end)."""
    t = np.arange(start, start + count)
    inside = (t >= 0) & (t < agents.num_frames)
    tc = np.clip(t, 0, agents.num_frames - 1)
    valid = agents.valid[tc] & inside[:, None]
    return AgentTracks(agents.ids, agents.kind, agents.length, agents.width, np.where(valid[..., None], agents.center[tc], 0.0),
                       np.where(valid, agents.heading[tc], 0.0), np.where(valid[..., None], agents.velocity[tc], 0.0), valid)


def interpolate_2hz(agents: AgentTracks) -> AgentTracks:
    """NAVSIM's actor model: keep every 5th frame, then interpolate linearly (heading unwrapped) back to 10 Hz."""
    frames = agents.num_frames
    keys = np.arange(0, frames, SUBSAMPLE)
    center, heading = np.zeros_like(agents.center), np.zeros_like(agents.heading)
    velocity, valid = np.zeros_like(agents.velocity), np.zeros_like(agents.valid)
    t = np.arange(frames)
    for n in range(agents.num_agents):
        seen = keys[agents.valid[keys, n]]
        if len(seen) == 0:
            continue
        if len(seen) == 1:  # NAVSIM inserts a track seen once at that pose in every frame
            center[:, n], heading[:, n], velocity[:, n] = (
                agents.center[seen[0], n],
                agents.heading[seen[0], n],
                agents.velocity[seen[0], n],
            )
            valid[:, n] = True
            continue
        span = (t >= seen[0]) & (t <= seen[-1])
        h = unwrap_angles(agents.heading[seen, n])
        center[span, n, 0] = np.interp(t[span], seen, agents.center[seen, n, 0])
        center[span, n, 1] = np.interp(t[span], seen, agents.center[seen, n, 1])
        heading[span, n] = wrap_angle(np.interp(t[span], seen, h))
        velocity[span, n, 0] = np.interp(t[span], seen, agents.velocity[seen, n, 0])
        velocity[span, n, 1] = np.interp(t[span], seen, agents.velocity[seen, n, 1])
        valid[span, n] = True
    return AgentTracks(agents.ids, agents.kind, agents.length, agents.width, center, heading, velocity, valid)


def hold_2hz(active: np.ndarray) -> np.ndarray:
    """Light states sampled every 0.5 s and held for the next 5 frames (NAVSIM's traffic-light status)."""
    keys = (np.arange(len(active)) // SUBSAMPLE) * SUBSAMPLE
    return active[keys]


def scene_steps(log: EpisodeLog, warmup: float = 2.0, interval: float = 0.5) -> list[int]:
    """Steps at which scenes are cut: every ``interval`` after ``warmup`` while 4 s of human future remain."""
    first = max(int(round(warmup / STEP)), HISTORY_STEPS)
    last = len(log.ego_states) - 1 - HUMAN_POSES * SUBSAMPLE
    return list(range(first, last + 1, int(round(interval / STEP))))


def scene_from_log(log: EpisodeLog, step: int, native_10hz: bool = False) -> Scene:
    """The scene at ``step`` of an expert log (without a reference plan; see :func:`with_reference`).

    ``human`` is None where the log ends less than 4 s after ``step``.
    """
    agents = window(log.agents, step, NUM_AGENT_FRAMES)
    lights = log.red_lights
    t = np.clip(np.arange(step, step + NUM_AGENT_FRAMES), 0, max(len(lights.active) - 1, 0))
    active = lights.active[t] if len(lights.active) else np.zeros((NUM_AGENT_FRAMES, len(lights.ids)), bool)
    if not native_10hz:
        agents = interpolate_2hz(agents)
        active = hold_2hz(active)
    ego = log.ego_states[step]
    past = log.ego_states[max(step - HISTORY_STEPS, 0) : step + 1]
    future = log.ego_states[step + SUBSAMPLE : step + SUBSAMPLE * HUMAN_POSES + 1 : SUBSAMPLE]
    human = Trajectory(to_local(future[:, :3], ego[:3]), HUMAN_INTERVAL) if len(future) == HUMAN_POSES else None
    return Scene(
        meta=SceneMeta(f"{log.scenario_id}@{step:04d}", log.scenario_id, log.seed, step * STEP),
        ego=EgoState.from_state(ego, PACIFICA),
        history=EgoHistory((np.arange(len(past)) - (len(past) - 1)) * STEP, past.copy()),
        agents=agents,
        map=route_from_current_lane(log.map, ego[:3]),
        red_lights=RedLights(lights.ids, lights.polygons, active),
        human=human,
        command=NavigationCommand(int(log.commands[step])),
        past_agents=window(log.agents, step - HISTORY_STEPS, HISTORY_STEPS + 1),
    )


def _edge(lane_id: str) -> str:
    return lane_id.rsplit("_", 1)[0]


def _route_edge_lanes(lanes, edges: tuple[str, ...]) -> tuple[np.ndarray, list[int]]:
    """The indices of ``lanes`` on ``edges``, those whose centreline has at least two points and the others, kept for
    the last few (lanes, edges): an episode asks at every plan."""

    def make() -> tuple[np.ndarray, list[int]]:
        wanted = set(edges)
        on_edges = [i for i in range(len(lanes.ids)) if _edge(lanes.ids[i]) in wanted]
        points = lanes.centerlines.lengths()
        return np.array([i for i in on_edges if points[i] >= 2], dtype=np.int64), [i for i in on_edges if points[i] < 2]

    return _EDGE_LANES.get((lanes,), edges, make)


_EDGE_LANES = IdentityMemo(16)


def route_from_current_lane(map_: MapGeometry, pose: np.ndarray) -> MapGeometry:
    """``map_`` with its route and centreline re-chained from the route lane the ego is on now.

    The episode's route follows the lane the ego started in; after a lane change NAVSIM's
    centreline (PDM-Closed's, the EP and LK reference) starts from the lane the ego occupies, so each
    scene re-chains along the same route edges from there (back onto the original chain where the
    new lane has no connection to the next route edge).
    """
    lanes, route = map_.lanes, [int(i) for i in map_.route]
    edges = [_edge(lanes.ids[i]) for i in route]
    # The nearest lane of the route's edges whose direction at the ego's projection is within 90 degrees of the ego's
    # heading (ties: the lowest index): the lanes in order of distance, headings computed until one is aligned.
    lines = lanes.centerlines
    long, short = _route_edge_lanes(lanes, tuple(edges))  # lines of at least two points, and the others
    arcs, distances = polyline_project_rows(pose[:2], lines.values, lines.offsets, long)
    projected = [(float(d), int(i), a) for i, a, d in zip(long, arcs, distances)]
    projected += [(float(d), i, a) for i in short for a, d in [polyline_project(pose[:2], lines[i])]]
    best = None
    for _, i, arc in sorted(projected, key=lambda x: (x[0], x[1])):
        if np.cos(polyline_poses(lanes.centerlines[i], arc)[2] - pose[2]) > 0:
            best = i
            break
    if best is None or best in route:
        return map_
    order = list(dict.fromkeys(edges))  # the route's edges (where the reference changes lanes it lists two of each)
    position = order.index(_edge(lanes.ids[best]))
    chain = [best]
    for step in range(position + 1, len(order)):
        successors = [int(j) for j in lanes.successors[chain[-1]] if _edge(lanes.ids[j]) == order[step]]
        if not successors:
            chain += _one_lane_per_edge(lanes, route[edges.index(order[step]):])
            break
        chain.append(successors[0])
    return dataclasses.replace(map_, route=np.array(chain, dtype=np.int64), centerline=lanes.chain_centerline(chain))


def _one_lane_per_edge(lanes, rest: list[int]) -> list[int]:
    """The lane indices ``rest`` of a route, in order, with one lane per edge: of the two lanes a stretch where the
    reference changes lanes lists for each edge, the one it leaves by (listed last), and of the internal lanes, those
    that lead to a kept lane (not the lane-change path's other connections)."""
    last = {_edge(lanes.ids[i]): i for i in rest}
    kept: list[int] = []
    for i in reversed(rest):
        if lanes.is_connector[i]:
            if any(int(j) in kept for j in lanes.successors[i]):
                kept.append(i)
        elif last[_edge(lanes.ids[i])] == i:
            kept.append(i)
    return kept[::-1]


def with_reference(scene: Scene, policy) -> Scene:
    """``scene`` with ``policy``'s plan (normally PDM-Closed) from its own observation as the reference."""
    plan = policy.plan(observation_from_scene(scene))
    return dataclasses.replace(scene, reference=plan)
