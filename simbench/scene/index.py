"""What the scorer derives from a Scene once and reuses for every call: polygon and centreline indexes, FCL models, agents."""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import fcl
import numpy as np
from numba import njit

from simbench.collision import BoxCollider, PolygonCollider, candidate_pairs
from simbench.collision.broadphase import SEPARATION_MARGIN
from simbench.collision.narrowphase import BOX_HEIGHT, _box_may_touch_polygon, pose_box
from simbench.geometry import PolylineIndex
from simbench.scene.polygon_index import PolygonIndex
from simbench.scene.record import AgentType, AreaKind, Ragged, Scene
from simbench.states import rear_axle_to_center


@dataclass(frozen=True, slots=True)
class SceneIndex:
    """Derived, read-only view of a :class:`Scene` for scoring."""

    scene: Scene
    lanes: PolygonIndex  # lanes and lane connectors, polygon id = lane index
    drivable: PolygonIndex  # roadblocks, intersections and car parks
    intersections: PolygonIndex
    centerline: PolylineIndex  # the reference centreline (EP and LK), its segments in a grid
    red_lights: PolygonCollider
    boxes: BoxCollider
    agent_half: np.ndarray  # (N, 2) half length, half width [m]
    agent_first_speed: np.ndarray  # (N,) [m/s] at the agent's first valid frame (NAVSIM's unique_objects)
    agent_static: np.ndarray  # (N,) bool: a static object
    agent_cos: np.ndarray  # (T, N) cos and sin of every agent heading (np.cos, np.sin: what FCL's poses use)
    agent_sin: np.ndarray
    initial_overlap: np.ndarray  # (N,) bool: box overlaps the ego box at frame 0
    #: per-scene inputs of the broad phase, keyed by the slots' frames and the agent mask, of the red-light test and of
    #: the contact sweep (scene-only work, done once)
    _frames_memo: dict = field(default_factory=dict, repr=False, compare=False)

    @staticmethod
    def build(scene: Scene, cell: float = 2.0, same_map: "SceneIndex | None" = None) -> "SceneIndex":
        """Index ``scene``. ``same_map``: the index of a scene with the very same lane and area records (the
        scenes cut from one episode), whose map polygon indexes are reused instead of triangulated again (and its
        red-light meshes and centreline index, where the scene's red-light polygons and centreline are equal)."""
        lanes, areas = scene.map.lanes, scene.map.areas
        if same_map is not None:
            if same_map.scene.map.lanes is not lanes or same_map.scene.map.areas is not areas:
                raise ValueError("SceneIndex.build: same_map indexes another map (its lanes or areas are other records)")
            lane_index, drivable_index, intersection_index = same_map.lanes, same_map.drivable, same_map.intersections
        else:
            drivable = np.isin(areas.kind, [AreaKind.ROADBLOCK, AreaKind.INTERSECTION, AreaKind.CARPARK])
            lane_index = PolygonIndex.if_kept(lanes.polygons, cell) or PolygonIndex.build(lanes.polygons, cell)
            drivable_index = PolygonIndex.build(_subset(areas.polygons, drivable), cell)
            intersection_index = PolygonIndex.build(_subset(areas.polygons, areas.kind == AreaKind.INTERSECTION), cell)
        if same_map is not None and _same_ragged(same_map.scene.red_lights.polygons, scene.red_lights.polygons):
            red_lights = same_map.red_lights  # built from equal polygons: the same triangles and FCL meshes
        else:
            red = PolygonIndex.build(scene.red_lights.polygons, cell)
            red_lights = PolygonCollider(red.triangles, red.polygon, len(scene.red_lights.ids))
        centerline = same_map.centerline if same_map is not None and np.array_equal(
            same_map.scene.map.centerline, scene.map.centerline) else PolylineIndex.build(scene.map.centerline)
        boxes = BoxCollider()
        agents = scene.agents
        first = np.argmax(agents.valid, axis=0)  # (N,) first valid frame (0 if never valid)
        speed = np.hypot(*agents.velocity[first, np.arange(agents.num_agents)].T) if agents.num_agents else np.zeros(0)
        index = SceneIndex(
            scene=scene,
            lanes=lane_index,
            drivable=drivable_index,
            intersections=intersection_index,
            centerline=centerline,
            red_lights=red_lights,
            boxes=boxes,
            agent_half=np.column_stack([agents.length, agents.width]) / 2.0,
            agent_first_speed=speed,
            agent_static=agents.kind == AgentType.STATIC,
            agent_cos=np.cos(agents.heading),
            agent_sin=np.sin(agents.heading),
            initial_overlap=np.zeros(agents.num_agents, bool),
        )
        object.__setattr__(index, "initial_overlap", index._initial_overlap())
        return index

    @property
    def fcl_ego(self) -> tuple:
        """What the contact sweep poses the ego through: this thread's FCL box of the ego's size, the collision request
        and this thread's pose buffers (:class:`~simbench.collision.BoxCollider`)."""
        length, width = self.ego_size
        return self.boxes._object(0, float(length), float(width)), self.boxes._request, self.boxes.pose_buffers

    def posed_agent(self, agent: int, frame: int) -> fcl.CollisionObject:
        """FCL's box of ``agent`` posed in ``frame`` (made on first use and kept: agent poses are the scene's, and the
        contact sweep meets the same ones call after call). Never re-posed, so threads may share it. Only the pairs a
        sweep tests are made: at most agents x frames per scene, about 0.5 KB each."""
        posed = self._frames_memo.get("posed")
        if posed is None:
            posed = self._frames_memo["posed"] = {}
        obj = posed.get((agent, frame))
        if obj is None:
            agents = self.scene.agents
            box = fcl.Box(float(agents.length[agent]), float(agents.width[agent]), BOX_HEIGHT)
            obj = fcl.CollisionObject(box, fcl.Transform())
            x, y = agents.center[frame, agent]
            pose_box(obj, np.eye(3), np.zeros(3), self.agent_cos[frame, agent], self.agent_sin[frame, agent], x, y)
            posed[(agent, frame)] = obj
        return obj

    @property
    def agents_kept_at_t0(self) -> np.ndarray:
        """(N,) bool, read-only: the agents not overlapping the ego at t0 (v2.2's log replay drops the others)."""
        hit = self._frames_memo.get("kept_at_t0")
        if hit is None:
            hit = self._frames_memo["kept_at_t0"] = ~self.initial_overlap
            hit.setflags(write=False)
        return hit

    @property
    def ego_size(self) -> tuple[float, float]:
        v = self.scene.ego.vehicle
        return (v.length, v.width)

    def candidates(
        self,
        ego_center: np.ndarray,
        ego_heading: np.ndarray,
        frames: np.ndarray,
        agent_mask: np.ndarray | None = None,
        ego_trig: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Broad-phase ``(g, s, n)`` triples that can touch, sorted by g, then s, then n.

        ``ego_center`` (G, S, 2) and ``ego_heading`` (G, S) are ego boxes (``ego_trig``: the cos and sin of the
        headings, where the caller has them); slot s reads agent frame ``frames[s]``. Slots past the last agent
        frame see no agents. ``agent_mask`` (N,) drops agents.
        """
        length, width = self.ego_size
        center, heading, valid, box, cos, sin = self.agents_at(frames, agent_mask)
        return candidate_pairs(ego_center, ego_heading, (length / 2, width / 2), center, heading, self.agent_half, valid, box,
                               ego_trig, (cos, sin))

    def agent_slots(self, frames: np.ndarray, agent_mask: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For slots reading agent frames ``frames`` ``(S,)``: the frame row each reads (clipped to the last frame;
        ``(S,)`` int64), the agents valid in it ``(S, N)`` (none past the last frame; those of ``agent_mask``) and each
        agent's box around its valid centres ``(N, 4)``: :meth:`agents_at` without its per-slot copies of the agents'
        poses (the compiled broad phase reads the scene's own per frame), made once per (frames, agent_mask) and kept."""
        frames = np.asarray(frames, dtype=np.int64)
        key = ("slots", frames.tobytes(), None if agent_mask is None else np.asarray(agent_mask, dtype=bool).tobytes())
        hit = self._frames_memo.get(key)
        if hit is not None:
            return hit
        agents = self.scene.agents
        f = np.ascontiguousarray(np.minimum(frames, agents.num_frames - 1))
        mask = np.ones(agents.num_agents, bool) if agent_mask is None else np.ascontiguousarray(agent_mask, dtype=bool)
        valid, box = _slot_validity_and_boxes(agents.center, agents.valid, f, frames < agents.num_frames, mask)
        for a in (f, valid, box):
            a.setflags(write=False)
        hit = (f, valid, box)
        if len(self._frames_memo) < 32:
            self._frames_memo[key] = hit
        return hit

    def agents_at(self, frames: np.ndarray, agent_mask: np.ndarray | None) -> tuple[np.ndarray, ...]:
        """Agent centres ``(S, N, 2)``, headings ``(S, N)`` and validity ``(S, N)`` in the frame each slot reads,
        each agent's box around its valid centres ``(N, 4)``, and the cos and sin of the headings (read-only,
        contiguous), computed once per (frames, agent_mask) and kept."""
        frames = np.asarray(frames, dtype=np.int64)
        key = (frames.tobytes(), None if agent_mask is None else np.asarray(agent_mask, dtype=bool).tobytes())
        hit = self._frames_memo.get(key)
        if hit is not None:
            return hit
        agents = self.scene.agents
        f, valid, box = self.agent_slots(frames, agent_mask)  # the one validity and box rule
        hit = (np.ascontiguousarray(agents.center[f]), np.ascontiguousarray(agents.heading[f]), valid, box,
               self.agent_cos[f], self.agent_sin[f])
        for a in hit:
            a.setflags(write=False)
        if len(self._frames_memo) < 16:  # a handful of slot layouts per preset; bounded all the same
            self._frames_memo[key] = hit
        return hit

    def overlaps(
        self, ego_center: np.ndarray, ego_heading: np.ndarray, frames: np.ndarray, agent_mask: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact ego-agent overlaps (FCL) among :meth:`candidates`, same layout and order."""
        g, s, n = self.candidates(ego_center, ego_heading, frames, agent_mask)
        if len(g) == 0:
            return g, s, n
        agents = self.scene.agents
        f = np.minimum(np.asarray(frames, dtype=np.int64), agents.num_frames - 1)
        hit = self.boxes.overlaps(
            ego_center[g, s], ego_heading[g, s], np.broadcast_to(self.ego_size, (len(g), 2)),
            agents.center[f[s], n], agents.heading[f[s], n], 2 * self.agent_half[n],
        )
        return g[hit], s[hit], n[hit]

    def red_light_hits(
        self, ego_center: np.ndarray, ego_heading: np.ndarray, frames: np.ndarray, first_only: bool = False
    ) -> np.ndarray:
        """Whether each ego box (G, S) touches a polygon that is red in frame ``frames[s]``: (G, S) bool.
        ``first_only``: only each row's first such slot is set (what TLC reads), which spares the exact tests after it."""
        lights = self.scene.red_lights
        out = np.zeros(ego_heading.shape, dtype=bool)
        if len(lights.ids) == 0:
            return out
        f = np.minimum(np.asarray(frames, dtype=np.int64), lights.active.shape[0] - 1)
        active, reach2 = self._red_light_inputs()
        g, s, r = _near_red_lights(np.ascontiguousarray(ego_center[..., :2], dtype=np.float64), f, active,
                                   self.red_lights.center, reach2)
        if len(g) == 0:
            return out
        hit = self.red_lights.overlaps(ego_center[g, s], ego_heading[g, s], self.ego_size, r, g if first_only else None)
        out[g[hit], s[hit]] = True
        return out

    def first_red_light_slots(self, ego_center: np.ndarray, survivors: np.ndarray | None = None) -> np.ndarray:
        """Per row of ego boxes ``ego_center`` ``(G, S, 3)`` (box-centre poses; slot s reads frame s), the first slot
        whose box touches a polygon red in that frame, or -1: ``(G,)`` int64, what :meth:`red_light_hits` with
        ``first_only`` sets. The candidates and their separating-axis filter are one compiled call (``survivors``:
        its answer, where the caller's own compiled call made it, :meth:`red_light_survivor_inputs`); FCL decides the
        survivors in order, one confirmed hit ending a row."""
        first = np.full(ego_center.shape[0], -1, np.int64)
        if len(self.scene.red_lights.ids) == 0 or ego_center.shape[1] == 0:
            return first
        if survivors is None:
            survivors = _red_light_survivors(np.ascontiguousarray(ego_center, dtype=np.float64),
                                             *self.red_light_survivor_inputs(ego_center.shape[1]))
        if len(survivors):
            self.red_lights.first_touch_of_rows(survivors, self.ego_size, first)
        return first

    def red_light_survivor_inputs(self, num_slots: int) -> tuple:
        """What :func:`_red_light_survivors` takes after the ego boxes, for ``num_slots`` slots (slot s reads frame
        s): the slots' frames, the lights' activity, centres and squared reach, the ego's half length and width, the
        lights' triangle lists and the separating margin."""
        key = ("red_light_survivor_inputs", num_slots)
        hit = self._frames_memo.get(key)
        if hit is None:
            active, reach2 = self._red_light_inputs()
            length, width = self.ego_size
            hit = self._frames_memo[key] = (_clipped_frames(num_slots, active.shape[0]), active, self.red_lights.center,
                                            reach2, length / 2.0, width / 2.0, *self.red_lights.triangle_lists,
                                            SEPARATION_MARGIN)
        return hit

    def _red_light_inputs(self) -> tuple[np.ndarray, np.ndarray]:
        """The red lights' activity ``(T, R)`` (contiguous) and each light's squared reach from an ego box centre
        ``(R,)``: scene-only inputs of :meth:`red_light_hits`, made once and kept."""
        hit = self._frames_memo.get("red_lights")
        if hit is None:
            reach = float(np.hypot(*self.ego_size)) / 2 + self.red_lights.radius
            hit = self._frames_memo["red_lights"] = (np.ascontiguousarray(self.scene.red_lights.active), reach * reach)
        return hit

    def _initial_overlap(self) -> np.ndarray:
        ego = self.scene.ego
        center = rear_axle_to_center(ego.pose, ego.vehicle)
        _, _, n = self.overlaps(center[None, None, :2], center[None, None, 2], np.zeros(1, np.int64))
        mask = np.zeros(self.scene.agents.num_agents, bool)
        mask[n] = True
        return mask


def _same_ragged(a: Ragged, b: Ragged) -> bool:
    return a is b or (np.array_equal(a.offsets, b.offsets) and np.array_equal(a.values, b.values))


def _subset(rings: Ragged, keep: np.ndarray) -> Ragged:
    """The rings where ``keep`` ``(rows,)`` is True, in order (one gather: a city map has ten thousand areas)."""
    return rings.take(np.flatnonzero(keep))


@functools.lru_cache(maxsize=16)
def _clipped_frames(num_slots: int, num_frames: int) -> np.ndarray:
    """Slot s reads frame ``min(s, num_frames - 1)`` (read-only, shared)."""
    frames = np.minimum(np.arange(num_slots), num_frames - 1)
    frames.setflags(write=False)
    return frames


@njit(cache=True, error_model="numpy")
def _slot_validity_and_boxes(center, valid, frames, in_range, mask):
    """:meth:`SceneIndex.agent_slots`' validity ``(S, N)`` (the frame's, none past the last frame, only ``mask``'s
    agents) and each agent's box around its valid centres ``(N, 4)`` (as broadphase's ``agent_boxes``), read from the
    scene's own per-frame arrays ``center`` ``(F, N, 2)`` and ``valid`` ``(F, N)`` without copying them per slot."""
    s_count, n_count = frames.shape[0], valid.shape[1]
    out = np.zeros((s_count, n_count), np.bool_)
    box = np.empty((n_count, 4))
    box[:, :2], box[:, 2:] = np.inf, -np.inf
    for s in range(s_count):
        if not in_range[s]:
            continue
        f = frames[s]
        for n in range(n_count):
            if valid[f, n] and mask[n]:
                out[s, n] = True
                x, y = center[f, n, 0], center[f, n, 1]
                box[n, 0], box[n, 1] = min(box[n, 0], x), min(box[n, 1], y)
                box[n, 2], box[n, 3] = max(box[n, 2], x), max(box[n, 3], y)
    return out, box


@njit(cache=True, error_model="numpy")
def _red_light_survivors(center, frames, active, light_center, reach2, half_length, half_width, triangles, start, margin):
    """:func:`_near_red_lights`' candidates that the separating-axis test does not rule out (the boxes are the poses
    ``center`` ``(G, S, 3)``), in the same order, as rows (g, s, r, box x, box y, box heading) ``(K, 6)``: one returned
    array, not six."""
    g, s, r = _near_red_lights(center, frames, active, light_center, reach2)
    count = len(g)
    xy = np.empty((count, 2))
    heading = np.empty(count)
    for k in range(count):
        xy[k, 0], xy[k, 1], heading[k] = center[g[k], s[k], 0], center[g[k], s[k], 1], center[g[k], s[k], 2]
    keep = np.flatnonzero(_box_may_touch_polygon(xy, heading, half_length, half_width, r, triangles, start, margin))
    out = np.empty((len(keep), 6))
    for i in range(len(keep)):
        k = keep[i]
        out[i, 0], out[i, 1], out[i, 2] = g[k], s[k], r[k]
        out[i, 3], out[i, 4], out[i, 5] = xy[k, 0], xy[k, 1], heading[k]
    return out


@njit(cache=True, error_model="numpy")
def _near_red_lights(center, frames, active, light_center, reach2):
    """``(g, s, r)`` where light r is red in frame ``frames[s]`` and ego box (g, s)'s centre ``center`` (G, S, 2)
    is within ``sqrt(reach2[r])`` of the light's centre: the candidates of the exact test."""
    out_g, out_s, out_r = [], [], []
    for g in range(center.shape[0]):
        for s in range(center.shape[1]):
            for r in range(light_center.shape[0]):
                if not active[frames[s], r]:
                    continue
                dx, dy = center[g, s, 0] - light_center[r, 0], center[g, s, 1] - light_center[r, 1]
                if dx * dx + dy * dy <= reach2[r]:
                    out_g.append(g)
                    out_s.append(s)
                    out_r.append(r)
    return np.array(out_g, np.int64), np.array(out_s, np.int64), np.array(out_r, np.int64)
