"""Shared benchmark helpers: timing, a machine-speed baseline, and a synthetic urban scene."""

from __future__ import annotations

import time

import numpy as np

from simbench.scene.builder import lane_polygon, make_scene
from simbench.scene.record import (
    NUM_AGENT_FRAMES,
    AgentTracks,
    AreaKind,
    Areas,
    Lanes,
    MapGeometry,
    Ragged,
)
from simbench.states import STEP
from simbench.trajectory import Trajectory


def best_of(fn, repeat: int = 5, number: int = 1) -> float:
    """Best wall time [s] of ``repeat`` runs of ``number`` calls, per call."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def machine_unit() -> float:
    """Time [s] of a fixed numpy workload, measured now: the baseline every ratio is relative to."""
    rng = np.random.default_rng(0)
    a = rng.normal(size=(200_000, 2))

    def work():
        np.sort(np.hypot(a[:, 0], a[:, 1]))

    return best_of(work, repeat=7, number=3)


def grid_scene(num_agents: int, blocks: int = 5, spacing: float = 40.0, seed: int = 0):
    """A Manhattan grid around the origin: two lanes each way per street, split at junctions.

    ``blocks = 5`` gives 6 x 6 streets within +-100 m and about 480 lane polygons. Agents drive
    along lanes at random speeds; the ego sits on the x-axis street heading east at 8 m/s.
    """
    rng = np.random.default_rng(seed)
    half = blocks * spacing / 2
    coords = np.linspace(-half, half, blocks + 1)
    w = 3.5
    rows, polys, ids, route = [], [], [], []
    junction_half = 2 * w
    for axis in (0, 1):
        for c in coords:
            for lane, offset in enumerate((-1.5 * w, -0.5 * w, 0.5 * w, 1.5 * w)):
                forward = offset < 0
                for a0, a1 in zip(coords[:-1], coords[1:]):
                    s0, s1 = a0 + junction_half, a1 - junction_half
                    if not forward:
                        s0, s1 = s1, s0
                    line = (
                        np.array([[s0, c + offset], [s1, c + offset]])
                        if axis == 0
                        else np.array([[c + offset, s0], [c + offset, s1]])
                    )
                    line = np.array([line[0], line.mean(axis=0), line[1]])
                    rows.append(line)
                    polys.append(lane_polygon(line, w))
                    ids.append(f"{axis}_{c:.0f}_{lane}_{a0:.0f}")
                    route.append(axis == 0 and abs(c) < 1e-9 and forward)
    n = len(rows)
    lanes = Lanes(
        tuple(ids),
        Ragged.from_rows(rows),
        Ragged.from_rows(polys),
        np.full(n, w),
        Ragged.from_rows([[] for _ in range(n)], width=None, dtype=np.int64),
        np.array(route),
        np.zeros(n, bool),
        np.full(n, 13.9),
    )
    areas = []
    for axis in (0, 1):
        for c in coords:
            for a0, a1 in zip(coords[:-1], coords[1:]):
                s0, s1 = a0 + junction_half, a1 - junction_half
                box = [[s0, c - 2 * w], [s1, c - 2 * w], [s1, c + 2 * w], [s0, c + 2 * w]]
                areas.append(np.array(box) if axis == 0 else np.array(box)[:, ::-1])
    kinds = [AreaKind.ROADBLOCK] * len(areas)
    for cx in coords:
        for cy in coords:
            areas.append(
                np.array(
                    [
                        [cx - junction_half, cy - junction_half],
                        [cx + junction_half, cy - junction_half],
                        [cx + junction_half, cy + junction_half],
                        [cx - junction_half, cy + junction_half],
                    ]
                )
            )
            kinds.append(AreaKind.INTERSECTION)
    area_table = Areas(tuple(f"area_{k}" for k in range(len(areas))), np.array(kinds, np.int8), Ragged.from_rows(areas))
    centerline = np.array([[-half, -0.5 * w], [half, -0.5 * w]])
    route_idx = np.flatnonzero(lanes.on_route)
    map_ = MapGeometry(lanes, area_table, route_idx, centerline)
    agents = _agents_on_lanes(rows, num_agents, rng)
    scene = make_scene(map_, ego_x=-10.0, ego_y=-0.5 * w, ego_speed=8.0, scene_id=f"grid-{num_agents}")
    return scene.__class__(**{**{f: getattr(scene, f) for f in scene.__dataclass_fields__}, "agents": agents}).validate()


def _agents_on_lanes(rows, num_agents: int, rng) -> AgentTracks:
    """Agents driving along lanes within 60 m of the ego, at least 10 m apart on a lane, none on the
    ego's own lane within 25 m: dense but plausible traffic (random placement would put cars on
    top of the ego and of each other, which real traffic never does)."""
    t = np.arange(NUM_AGENT_FRAMES) * STEP
    center = np.zeros((NUM_AGENT_FRAMES, num_agents, 2))
    heading = np.zeros((NUM_AGENT_FRAMES, num_agents))
    velocity = np.zeros((NUM_AGENT_FRAMES, num_agents, 2))
    ego = np.array([-10.0, -1.75])
    near = [k for k, r in enumerate(rows) if np.min(np.linalg.norm(r - ego, axis=1)) < 60]
    placed: list[tuple[int, float]] = []
    k = 0
    while k < num_agents:
        lane = near[rng.integers(len(near))]
        line = rows[lane]
        d = line[-1] - line[0]
        along = rng.uniform(0, 1) * np.linalg.norm(d)
        u = d / np.linalg.norm(d)
        start = line[0] + along * u
        if any(l == lane and abs(a - along) < 10 for l, a in placed):
            continue
        on_ego_lane = abs(start[1] - ego[1]) < 0.1 and abs(u[1]) < 1e-9 and u[0] > 0
        if on_ego_lane and abs(start[0] - ego[0]) < 25:
            continue
        placed.append((lane, along))
        speed = rng.uniform(2, 10)
        h = np.arctan2(u[1], u[0])
        center[:, k] = start + (speed * t)[:, None] * u
        heading[:, k] = h
        velocity[:, k] = speed * u
        k += 1
    return AgentTracks(
        tuple(f"agent_{k}" for k in range(num_agents)),
        np.zeros(num_agents, np.int8),
        np.full(num_agents, 4.6),
        np.full(num_agents, 1.9),
        center,
        heading,
        velocity,
        np.ones((NUM_AGENT_FRAMES, num_agents), bool),
    )


def random_plans(g: int, seed: int = 1, speed: float = 8.0) -> Trajectory:
    """``g`` smooth plans around going straight at ``speed``: varied speed, lateral offset and curvature."""
    rng = np.random.default_rng(seed)
    t = np.arange(1, 9) * 0.5
    v = rng.uniform(0.3, 1.3, size=(g, 1)) * speed
    kappa = rng.uniform(-0.02, 0.02, size=(g, 1))
    s = v * t
    heading = kappa * s
    x = np.where(np.abs(kappa) > 1e-9, np.sin(heading) / np.where(kappa == 0, 1, kappa), s)
    y = np.where(np.abs(kappa) > 1e-9, (1 - np.cos(heading)) / np.where(kappa == 0, 1, kappa), 0.0)
    y = y + rng.uniform(-0.5, 0.5, size=(g, 1)) * np.minimum(t / 2, 1)
    return Trajectory(np.stack([x, y, heading], axis=-1))
