"""PDM-Closed against literal transcriptions of NAVSIM's own functions (autonomousvision/navsim,
``navsim/planning/simulation/planner/pdm_planner/``), one per behaviour of the fidelity issue:

- ``BatchIDMPolicy.propagate`` (forward Euler, the 1 m gap clamp);
- ``PDMPath`` (interpolated vertex headings) and ``parallel_discrete_path`` (offsets along vertex headings);
- ``PDMGenerator.generate_proposals`` with ``_update_leading_agents`` (the unfilled first row, the stopped
  leader at the path's end, searches at even steps against that step's forecast, the row shared across a
  path's proposals, centroids passing the rear axle, ego-box-to-polygon distances, red lights at 0 inside),
  fed by ``PDMObservation.update`` and ``PDMObjectManager`` (0.2 s samples, heading-aligned motion).

The transcriptions keep NAVSIM's control flow line by line, in plain Python over lists, with their own scalar
geometry (no shapely: the project has none) standing in for shapely's ``distance``, ``intersects``, ``project``
and ``centroid``. Scenes are random, so every branch is taken; each test also asserts that its branch was.
"""

from __future__ import annotations

import functools
import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.interpolate import interp1d

from policies.pdm_closed.forecast import forecast_scene
from policies.pdm_closed.path import PDMPath, resample
from policies.pdm_closed.proposals import CORRECTED, NAVSIM, idm_step, proposals
from simbench import PACIFICA, Ragged, RedLights, observation_from_scene
from simbench.scene.builder import agent, make_scene, straight_road

# --- scalar geometry standing in for shapely ---------------------------------------------------------------


def _pt_seg(p, a, b) -> float:
    abx, aby = b[0] - a[0], b[1] - a[1]
    den = abx * abx + aby * aby
    t = 0.0 if den == 0 else max(0.0, min(1.0, ((p[0] - a[0]) * abx + (p[1] - a[1]) * aby) / den))
    return math.hypot(a[0] + t * abx - p[0], a[1] + t * aby - p[1])


def _orient(a, b, c) -> float:
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])


def _seg_seg(a, b, c, d) -> float:
    if _orient(a, b, c) * _orient(a, b, d) < 0 and _orient(c, d, a) * _orient(c, d, b) < 0:
        return 0.0
    return min(_pt_seg(a, c, d), _pt_seg(b, c, d), _pt_seg(c, a, b), _pt_seg(d, a, b))


def _inside(p, ring) -> bool:
    hit = False
    for k in range(len(ring)):
        a, b = ring[k], ring[(k + 1) % len(ring)]
        if (a[1] > p[1]) != (b[1] > p[1]) and p[0] < a[0] + (p[1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1]):
            hit = not hit
    return hit


def _edges(ring):
    return [(ring[k], ring[(k + 1) % len(ring)]) for k in range(len(ring))]


def polygon_distance(p, q) -> float:
    """shapely's ``Polygon.distance``: 0 when they overlap."""
    if _inside(p[0], q) or _inside(q[0], p):
        return 0.0
    return min(_seg_seg(a, b, c, d) for a, b in _edges(p) for c, d in _edges(q))


def line_distance(ring, line) -> float:
    if _inside(line[0], ring):
        return 0.0
    return min(_seg_seg(a, b, line[k], line[k + 1]) for a, b in _edges(ring) for k in range(len(line) - 1))


def buffer_intersects(ring, line, half_width) -> bool:
    """``ring`` intersects ``LineString(line).buffer(half_width, cap_style=square)``."""
    if line_distance(ring, line) <= half_width:
        return True
    for end, before in ((line[0], line[1]), (line[-1], line[-2])):
        dx, dy = end[0] - before[0], end[1] - before[1]
        n = math.hypot(dx, dy)
        dx, dy = dx / n * half_width, dy / n * half_width
        left, right = (end[0] - dy, end[1] + dx), (end[0] + dy, end[1] - dx)
        cap = [left, right, (right[0] + dx, right[1] + dy), (left[0] + dx, left[1] + dy)]
        if polygon_distance(ring, cap) == 0.0:
            return True
    return False


def project(line, p) -> float:
    """shapely's ``LineString.project``: the arc length of the first nearest point."""
    best, arc, total = math.inf, 0.0, 0.0
    for k in range(len(line) - 1):
        a, b = line[k], line[k + 1]
        length = math.hypot(b[0] - a[0], b[1] - a[1])
        dot = (p[0] - a[0]) * (b[0] - a[0]) + (p[1] - a[1]) * (b[1] - a[1])
        t = 0.0 if length == 0 else max(0.0, min(1.0, dot / length**2))
        d = math.hypot(a[0] + t * (b[0] - a[0]) - p[0], a[1] + t * (b[1] - a[1]) - p[1])
        if d < best - 1e-12:
            best, arc = d, total + t * length
        total += length
    return arc


def centroid(ring):
    area = cx = cy = 0.0
    for a, b in _edges(ring):
        cross = a[0] * b[1] - b[0] * a[1]
        area, cx, cy = area + cross, cx + (a[0] + b[0]) * cross, cy + (a[1] + b[1]) * cross
    return (cx / (3 * area), cy / (3 * area))


def box(x, y, heading, length, width):
    c, s = math.cos(heading), math.sin(heading)
    return [(x + c * dx - s * dy, y + s * dx + c * dy) for dx, dy in
            ((length / 2, width / 2), (length / 2, -width / 2), (-length / 2, -width / 2), (-length / 2, width / 2))]


def ego_polygon(x, y, heading):
    """``CarFootprint.build_from_rear_axle``: the box centre lies rear_axle_to_center ahead of the rear axle."""
    d = PACIFICA.rear_axle_to_center
    return box(x + d * math.cos(heading), y + d * math.sin(heading), heading, PACIFICA.length, PACIFICA.width)


def normalize_angle(a):
    return np.arctan2(np.sin(a), np.cos(a))


# --- NAVSIM transcriptions ---------------------------------------------------------------------------------


def navsim_propagate(previous, leading, target, dt=0.1, g0=1.0, headway=1.5, a_max=1.5, b_max=3.0):
    """``BatchIDMPolicy.propagate`` for one policy: states ``(J, 2)`` [progress, velocity], leaders ``(J, 3)``."""
    x_agent, v_agent = previous[:, 0], previous[:, 1]
    x_lead, v_lead, l_r_lead = leading[:, 0], leading[:, 1], leading[:, 2]
    s_star = g0 + v_agent * headway + (v_agent * (v_agent - v_lead)) / (2 * np.sqrt(a_max * b_max))
    s_alpha = np.maximum(x_lead - x_agent - l_r_lead, g0)
    v_agent_dot = a_max * (1 - (v_agent / target) ** 10 - (s_star / s_alpha) ** 2)
    v_agent_dot = np.clip(v_agent_dot, -b_max, a_max)
    return np.stack([x_agent + dt * v_agent, v_agent + dt * v_agent_dot], axis=1)


class NavsimPath:
    """``PDMPath`` over a discrete path [(x, y, heading), ...]."""

    def __init__(self, discrete_path):
        self.states = np.array(discrete_path, dtype=np.float64)
        self.states[:, 2] = np.unwrap(self.states[:, 2], axis=0)
        steps = np.linalg.norm(np.diff(self.states[:, :2], axis=0), axis=1)
        self.progress = np.concatenate([[0.0], np.cumsum(steps)])  # calculate_progress
        self.interpolator = interp1d(self.progress, self.states, axis=0)
        self.line = _straight_runs_joined([tuple(p) for p in self.states[:, :2]])  # for project: the same line

    @property
    def length(self):
        return self.progress[-1]

    def interpolate(self, distances):
        clipped = np.clip(distances, 1e-5, self.length)
        out = self.interpolator(clipped)
        out[..., 2] = normalize_angle(out[..., 2])
        out[np.isnan(out)] = 0.0
        return out

    def substring(self, start, end):
        """shapely.ops.substring (NAVSIM's exact fallback; simbench always cuts exactly, see policies/pdm_closed/path.py)."""
        start, end = np.clip([start, end], 0.0, self.length)
        inner = [tuple(p) for p, s in zip(self.states[:, :2], self.progress) if start < s < end]
        return _straight_runs_joined([tuple(self.interpolate(start)[:2])] + inner + [tuple(self.interpolate(end)[:2])])


def _straight_runs_joined(line):
    """The same polyline without vertices inside straight runs (a resampled path has thousands): far fewer segments
    for the scalar geometry, the same distances and arc lengths."""
    out = [line[0]]
    for k in range(1, len(line) - 1):
        (ax, ay), (bx, by), (cx, cy) = out[-1], line[k], line[k + 1]
        ux, uy, wx, wy = bx - ax, by - ay, cx - bx, cy - by
        if abs(ux * wy - uy * wx) > 1e-9 * math.hypot(ux, uy) * math.hypot(wx, wy) or ux * wx + uy * wy <= 0:
            out.append(line[k])
    return out + [line[-1]]


def parallel_discrete_path(discrete_path, offset):
    out = []
    for x, y, heading in discrete_path:
        theta = heading + np.pi / 2
        out.append((x + np.cos(theta) * offset, y + np.sin(theta) * offset, heading))
    return out


def navsim_centerline(points):
    """The discrete centreline nuPlan would hand PDM-Closed: vertices with headings towards their successor."""
    points = resample(np.asarray(points, dtype=np.float64))
    heading = np.arctan2(np.diff(points[:, 1]), np.diff(points[:, 0]))
    heading = np.append(heading, heading[-1])
    return [(float(x), float(y), float(h)) for (x, y), h in zip(points, heading)]


def navsim_observation(obs, num_samples=50, res=2):
    """``PDMObservation.update``: occupancy maps (tokens -> polygons) every ``res`` steps, collided tokens,
    and the unique objects (t0 speed, heading, whether an agent)."""
    a = obs.agents
    dynamic, statics, unique = [], [], {}
    for i in np.flatnonzero(a.valid[-1]):
        x, y = a.center[-1, i]
        heading, vx, vy = a.heading[-1, i], a.velocity[-1, i, 0], a.velocity[-1, i, 1]
        corners = box(x, y, heading, a.length[i], a.width[i])
        is_agent = int(a.kind[i]) != 3  # AgentType.STATIC
        unique[a.ids[i]] = {"speed": math.hypot(vx, vy), "heading": heading, "agent": is_agent}
        if is_agent:
            forward = abs(normalize_angle(heading - math.atan2(vy, vx))) < np.pi / 2
            track = heading if forward else normalize_angle(heading + np.pi)
            dxy = (math.cos(track) * math.hypot(vx, vy), math.sin(track) * math.hypot(vx, vy))
            dynamic.append((a.ids[i], corners, dxy))
        else:
            statics.append((a.ids[i], corners))
    red = np.flatnonzero(obs.red_lights.active[-1])
    lights = [(f"red_light_{k}", [tuple(p) for p in obs.red_lights.polygons[k]]) for k in red]
    maps = []
    for sample in range(0, num_samples + res, res):
        dt = sample * 0.1
        m = {t: c for t, c in statics}
        m.update({t: [(px + dt * d[0], py + dt * d[1]) for px, py in c] for t, c, d in dynamic})
        m.update(dict(lights))
        maps.append(m)
    ego = ego_polygon(*obs.ego.pose)
    collided = []
    for token, polygon in maps[0].items():
        if polygon_distance(ego, polygon) == 0.0:
            if "red_light" in token and not all(_inside(p, polygon) for p in ego):
                continue
            collided.append(token)
    return maps, collided, unique, [t for t, _ in statics] + [t for t, _, _ in dynamic] + [t for t, _ in lights]


def navsim_generate(obs, speed_limit, num_poses=40, update_rate=2, lateral_offsets=(-1.0, 1.0),
                    fractions=(0.2, 0.4, 0.6, 0.8, 1.0)):
    """``PDMGenerator.generate_proposals``: proposal states ``(15, num_poses + 1, 3)`` and how often each branch ran."""
    maps, collided, unique, order = navsim_observation(obs)
    centre = navsim_centerline(obs.route_centerline)
    paths = [NavsimPath(centre)] + [NavsimPath(parallel_discrete_path(centre, o)) for o in lateral_offsets]
    targets = np.array(fractions) * speed_limit
    n = len(paths) * len(targets)
    state = np.zeros((n, 50 + 1, 3))
    idm = np.zeros((n, 50 + 1, 2))
    lead = np.zeros((n, 50 + 1, 3))
    branches = {"ahead": 0, "free": 0, "red light": 0, "leaked speed": 0, "leaked rear": 0, "held": 0, "passed rear axle": 0}
    behind: dict[int, set] = {}
    for lateral, path in enumerate(paths):
        batch = list(range(lateral * len(targets), (lateral + 1) * len(targets)))
        ego_progress = project(path.line, tuple(obs.ego.pose[:2]))
        idm[batch, 0] = (ego_progress, obs.ego.velocity[0])
        state[batch, 0] = path.interpolate([ego_progress])[0]
        corridor = None
        for t in range(1, num_poses + 1):
            if t % update_rate != 0:
                lead[batch, t] = lead[batch, t - 1]
                branches["held"] += 1
            else:
                if corridor is None:  # _get_driving_corridor, cached per path
                    start = idm[batch[0], 0, 0]
                    corridor = path.substring(start, start + abs(targets.max()) * 50 * 0.1)
                occupancy = maps[t // 2]
                intersecting = [k for k in order if buffer_intersects(occupancy[k], corridor, PACIFICA.width / 2)]
                row = np.zeros(3)
                progress = {k: project(path.line, centroid(occupancy[k])) for k in intersecting if k not in collided}
                for j in batch:
                    x = idm[j, t - 1, 0]
                    ahead = {k: p for k, p in progress.items() if p > x}
                    branches["passed rear axle"] += len(behind.get(j, set()) & set(ahead))
                    behind[j] = set(progress) - set(ahead)
                    if ahead:
                        ego = ego_polygon(*state[j, t - 1])
                        distances = [polygon_distance(ego, occupancy[k]) for k in ahead]
                        k = list(ahead)[int(np.argmin(distances))]
                        if row[2] != 0:
                            branches["leaked rear"] += 1
                        row[0] = x + min(distances)
                        if "red_light" not in k:
                            obj = unique[k]
                            relative = normalize_angle(obj["heading"] - state[j, t - 1, 2])
                            row[1] = obj["speed"] * math.cos(relative) if obj["agent"] else 0.0
                            branches["ahead"] += 1
                        else:
                            branches["red light"] += 1
                            branches["leaked speed"] += row[1] != 0
                    else:
                        row[0], row[2] = path.length, PACIFICA.length / 2
                        branches["free"] += 1
                        branches["leaked speed"] += row[1] != 0
                    lead[j, t] = row
            idm[batch, t] = navsim_propagate(idm[batch, t - 1], lead[batch, t], targets)
            state[batch, t] = path.interpolate(idm[batch, t, 0])
    return state[:, : num_poses + 1], branches


SEEDS = range(16)


# --- the tests ---------------------------------------------------------------------------------------------


def test_idm_step_is_navsims_propagate():
    rng = np.random.default_rng(0)
    x, v = rng.uniform(0, 50, 200), rng.uniform(-1, 20, 200)
    leader = np.column_stack([x + rng.uniform(-5, 60, 200), rng.uniform(-2, 15, 200), rng.choice([0.0, 2.588], 200)])
    target = rng.choice([3.0, 6.0, 9.0, 12.0, 15.0], 200)
    expected = navsim_propagate(np.column_stack([x, v]), leader, target)
    got = np.column_stack(idm_step(x, v, leader, target))
    np.testing.assert_array_equal(got, expected)
    close = leader[:, 0] - x - leader[:, 2] < 1.0
    assert close.any() and (~close).any()  # the 1 m clamp is exercised, and free gaps too
    np.testing.assert_array_equal(got[:, 0], x + 0.1 * v)  # forward Euler: no 1/2 a dt^2


def _curved_centreline():
    s = np.linspace(0, 160, 17)
    return np.column_stack([s, 12 * np.sin(s / 40)])  # sparse vertices on an S-bend


def test_path_interpolation_and_offsets_are_navsims():
    centre = navsim_centerline(_curved_centreline())
    ours = PDMPath.from_points(_curved_centreline())
    distances = np.linspace(-3, 170, 997)
    np.testing.assert_allclose(ours.interpolate(distances), NavsimPath(centre).interpolate(distances), atol=1e-9)
    for offset in (-1.0, 1.0):
        theirs = NavsimPath(parallel_discrete_path(centre, offset))
        np.testing.assert_allclose(ours.parallel(offset).interpolate(distances), theirs.interpolate(distances), atol=1e-9)
    # Headings are interpolated between vertices, not held per segment: mid-segment they lie strictly between.
    raw = PDMPath.from_points(_curved_centreline(), spacing=None)
    mid = (raw.progress[5] + raw.progress[6]) / 2
    h = raw.interpolate([raw.progress[5], mid, raw.progress[6]])[:, 2]
    assert min(h[0], h[2]) < h[1] < max(h[0], h[2])


def _random_scene(seed: int):
    """A two-lane road, straight route, with 0 to 6 random vehicles (ahead, beside, behind and faster, some reversing),
    a static object, and 0 to 2 red lights (the first may hold the ego's nose)."""
    rng = np.random.default_rng(seed)
    agents = []
    for k in range(int(rng.integers(0, 7))):
        agents.append(agent(f"car{k}", x=float(rng.uniform(-25, 80)), y=float(rng.choice([0.0, 0.0, 1.2, 3.5])),
                            heading=float(rng.choice([0.0, 0.0, 0.0, np.pi]) + rng.normal(0, 0.05)),
                            speed=float(rng.uniform(0, 18)), length=4.5, width=1.9))
    if seed % 3 == 0:  # a faster car from behind in the ego's lane: its centre passes the ego's rear axle
        agents.append(agent("overtaker", x=-12.0, y=0.0, speed=22.0))
    if rng.random() < 0.5:
        agents.append(agent("cone", x=float(rng.uniform(15, 60)), y=float(rng.uniform(-0.5, 0.5)), kind=3, length=0.5, width=0.5))
    polygons = []
    for k in range(int(rng.integers(0, 3))):
        x0 = float(rng.uniform(-2, 70)) if k == 0 else float(rng.uniform(30, 90))
        polygons.append(np.array([[x0, -1.75], [x0 + 4, -1.75], [x0 + 4, 1.75], [x0 + 2, 2.0], [x0, 1.75]]))
    red = RedLights(tuple(f"tl{k}" for k in range(len(polygons))), Ragged.from_rows(polygons), np.ones((51, len(polygons)), bool))
    return make_scene(straight_road(length=300, lanes=2), ego_speed=float(rng.uniform(3, 14)), agents=agents, red_lights=red)


@functools.cache
def _transcribed(seed: int):
    obs, _ = _ours(_random_scene(seed))
    return navsim_generate(obs, obs.speed_limit)


def _ours(scene, quirks=NAVSIM):
    obs = observation_from_scene(scene)
    forecast = forecast_scene(obs)
    return obs, proposals(forecast, obs.speed_limit, 40, quirks).poses


@pytest.mark.parametrize("seed", SEEDS)
def test_proposals_are_navsims_generate_proposals(seed):
    _, ours = _ours(_random_scene(seed))
    theirs, branches = _transcribed(seed)
    np.testing.assert_allclose(ours[..., :2], theirs[..., :2], atol=1e-6)
    np.testing.assert_allclose(np.cos(ours[..., 2] - theirs[..., 2]), 1.0, atol=1e-9)
    assert branches["held"] > 0 and branches["free"] + branches["ahead"] + branches["red light"] > 0


def test_the_random_scenes_reach_every_branch_of_the_leader_search():
    total = {}
    for seed in SEEDS:
        _, branches = _transcribed(seed)
        total = {k: total.get(k, 0) + v for k, v in branches.items()}
    # A leaked rear length needs a proposal with nothing ahead followed by a faster one with something ahead:
    # faster proposals are further along, so it does not occur (the counter stays as a check of that reading).
    assert all(total[k] > 0 for k in ("ahead", "free", "red light", "held", "leaked speed", "passed rear axle")), total


def test_a_stopped_ego_inside_a_red_light_polygon_stays_stopped_and_one_before_it_stops_at_it():
    lights = RedLights(("tl",), Ragged.from_rows([np.array([[0.0, -1.75], [6, -1.75], [6, 1.75], [0, 1.75]])]),
                       np.ones((51, 1), bool))
    inside = make_scene(straight_road(length=300, lanes=1), ego_x=1.0, ego_speed=0.0, red_lights=lights)  # front in it, not all
    _, poses = _ours(inside)
    assert np.abs(poses[:, -1, 0] - poses[:, 0, 0]).max() < 0.05  # polygon distance 0: it does not move off
    ahead = make_scene(straight_road(length=300, lanes=1), ego_x=-30.0, ego_speed=10.0, red_lights=lights)
    obs, poses = _ours(ahead)
    front = poses[:, -1, 0] + PACIFICA.front
    assert front.max() < 0.0 + 1e-6  # the nose stops short of the light's polygon


def test_the_corrected_planner_drops_the_three_quirks():
    scene = make_scene(straight_road(length=300, lanes=1), ego_speed=12.0)
    _, navsim = _ours(scene)
    _, corrected = _ours(scene, CORRECTED)
    speed = lambda poses: np.linalg.norm(np.diff(poses[..., :2], axis=1), axis=-1) / 0.1  # noqa: E731
    np.testing.assert_allclose(speed(navsim)[:, 1], 12.0 - 0.3, atol=1e-9)  # item 1: -3 m/s^2 at the first step
    assert speed(corrected)[4, 1] > 12.0  # corrected: the fastest profile speeds up at once


def test_the_transcription_tells_the_shared_row_from_a_fresh_one():
    """Seed 4 leaks a leader's speed into a red light's row: a fresh row per proposal plans differently."""
    scene = _random_scene(4)
    obs, navsim = _ours(scene)
    _, fresh = _ours(scene, replace(NAVSIM, shared_leader_row=False))
    theirs, branches = _transcribed(4)
    assert branches["leaked speed"] > 0
    np.testing.assert_allclose(navsim[..., :2], theirs[..., :2], atol=1e-6)
    assert np.abs(fresh[..., :2] - theirs[..., :2]).max() > 0.02


def test_each_proposal_starts_at_its_paths_point_beside_the_ego_and_is_simulated_from_there():
    """NAVSIM's tracker reference starts at the path's point beside the ego (up to 1 m off it, on the offset paths),
    while the simulation starts at the ego: ``Trajectory.start`` carries that first reference pose."""
    from policies.pdm_closed import PDMClosed
    from simbench.trajectory import resample_plan

    scene = make_scene(straight_road(length=300, lanes=2), ego_y=0.3, ego_speed=8.0)
    obs = observation_from_scene(scene)
    candidates = PDMClosed().candidates(obs)
    np.testing.assert_allclose(candidates.start[:, 1], np.repeat([-0.3, -1.3, 0.7], 5), atol=1e-9)  # ego frame: beside it
    np.testing.assert_allclose(candidates.start[:, 0], 0.0, atol=1e-9)
    first = resample_plan(candidates, scene.ego.pose)[:, 0]
    np.testing.assert_allclose(first[:, 1], np.repeat([0.0, -1.0, 1.0], 5), atol=1e-9)  # world frame: on the paths
