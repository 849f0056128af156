"""The ego's route on a real network, drawn per seed, and the facts ``simbench scenarios show`` reports.

A route runs from an edge where passenger traffic enters the network to one where it leaves, along the
shortest path between them (the route a navigation system would give), never through a node twice nor, as over a
bridge, within a lane's width of itself elsewhere (either would make its centreline cross itself). It
qualifies when it crosses enough junctions (nodes where three or more roads meet; an OpenStreetMap import
splits roads at many two-road nodes, which are not junctions) and, where asked, turns left or right at one
of them.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from simbench.sim.scenario import RouteDraw, seeded_rng
from simbench.states import PACIFICA

TURNS = {"l": "left", "r": "right"}  # SUMO's link directions that are real turns ('L'/'R' are slight ones)
VEHICLE_CLASS = "passenger"
#: A route whose centreline comes within NEAR_ITSELF metres of itself between points more than APART metres apart along
#: it (a bridge over its own earlier part) is drawn again: projecting onto it could land on the other pass.
NEAR_ITSELF, APART = 3.5, 40.0


class RouteDrawError(ValueError):
    """No route of the network meets the family's ``ego.draw_route``."""


@dataclass(frozen=True, slots=True)
class RouteFacts:
    """What the ego's route crosses: ``length`` [m] from its start to its goal, the junctions (node ids)
    in order, and the turns as ``(node id, 'left' | 'right')``."""

    length: float
    junctions: tuple[str, ...]
    turns: tuple[tuple[str, str], ...]


def _successors(edge) -> list:
    """Normal edges a passenger car may take from ``edge`` (U-turns left out)."""
    out = []
    for target, connections in edge.getOutgoing().items():
        if target.getFunction() or not target.allows(VEHICLE_CLASS):
            continue
        if any(c.getDirection() != "t" and c.getFromLane().allows(VEHICLE_CLASS) and c.getToLane().allows(VEHICLE_CLASS)
               for c in connections):
            out.append(target)
    return sorted(out, key=lambda e: e.getID())


def _direction(edge, target) -> str:
    """SUMO's direction of the connection from ``edge`` to ``target`` (the first lane's that has one)."""
    return min(c.getDirection() for c in edge.getOutgoing()[target])


def lanes_through(net, route: tuple[str, ...], drivable) -> list[set[int]]:
    """Per route edge, the indices of its lanes from which a car drives the rest of the route without changing lanes
    (found backwards from the last edge); where no lane does, those that reach the next edge. ``drivable(lane)``
    says which lanes count (a car's, not a bike lane or a sidewalk)."""
    edges = [net.getEdge(e) for e in route]
    through = [set() for _ in edges]
    through[-1] = {ln.getIndex() for ln in edges[-1].getLanes() if drivable(ln)}
    for k in range(len(edges) - 2, -1, -1):
        nxt = edges[k + 1]

        def reaches(lane, targets) -> bool:
            return any(c.getToLane().getEdge() == nxt and drivable(c.getToLane()) and c.getToLane().getIndex() in targets
                       for c in lane.getOutgoing())

        lanes = [ln for ln in edges[k].getLanes() if drivable(ln)]
        through[k] = {ln.getIndex() for ln in lanes if reaches(ln, through[k + 1])}
        if not through[k]:
            every = {ln.getIndex() for ln in nxt.getLanes()}
            through[k] = {ln.getIndex() for ln in lanes if reaches(ln, every)}
    return through


def junction_nodes(net) -> set[str]:
    """Ids of the nodes where three or more roads (distinct neighbouring nodes) meet."""
    neighbours: dict[str, set[str]] = {}
    for edge in net.getEdges():
        if edge.getFunction() or not edge.allows(VEHICLE_CLASS):
            continue
        a, b = edge.getFromNode().getID(), edge.getToNode().getID()
        if a != b:
            neighbours.setdefault(a, set()).add(b)
            neighbours.setdefault(b, set()).add(a)
    return {node for node, near in neighbours.items() if len(near) >= 3}


def route_facts(net, route: tuple[str, ...], position: float = 0.0, goal: float | None = None,
                junctions: set[str] | None = None) -> RouteFacts:
    """The facts of ``route`` driven from ``position`` on its first edge to ``goal`` on its last (None: its end)."""
    junctions = junction_nodes(net) if junctions is None else junctions
    edges = [net.getEdge(e) for e in route]
    length = sum(e.getLength() for e in edges) - position
    if goal is not None:
        length -= max(edges[-1].getLength() - goal, 0.0)
    crossed, turns = [], []
    for edge, target in zip(edges[:-1], edges[1:]):
        node = edge.getToNode().getID()
        connections = edge.getOutgoing().get(target, [])
        via = [c.getViaLaneID() for c in connections if c.getViaLaneID()]
        if via:
            length += net.getLane(via[0]).getLength()
        if node in junctions:
            crossed.append(node)
            direction = _direction(edge, target) if connections else "s"
            if direction in TURNS:
                turns.append((node, TURNS[direction]))
    return RouteFacts(round(float(length), 3), tuple(crossed), tuple(turns))


def revisits_a_node(net, route: tuple[str, ...]) -> bool:
    """Whether ``route`` passes a node twice: around a block where a turn is banned (a navigation system's route, but
    one whose centreline crosses itself, so that projecting onto it, as progress, EP, LK and PDM-Closed's path do,
    can land on the other pass; NAVSIM's centrelines, a few hundred metres of nuPlan's map, never cross)."""
    nodes = [net.getEdge(e).getFromNode().getID() for e in route] + [net.getEdge(route[-1]).getToNode().getID()]
    return len(set(nodes)) < len(nodes)


def comes_near_itself(net, route: tuple[str, ...], near: float = NEAR_ITSELF, apart: float = APART) -> bool:
    """Whether the edge shapes of ``route``, sampled every metre at most, hold two points within ``near`` metres of each
    other that lie more than ``apart`` metres apart along the route: a pass over or beside its own earlier part with
    no node in common (a bridge or a tunnel; :func:`revisits_a_node` catches the ones through a node)."""
    points, arcs, start = [], [], 0.0
    for edge in route:
        shape = np.asarray(net.getEdge(edge).getShape(), dtype=np.float64)[:, :2]
        step = np.hypot(*np.diff(shape, axis=0).T)
        cuts = np.maximum(np.ceil(step), 1).astype(np.int64)
        for a, b, length, n in zip(shape[:-1], shape[1:], step, cuts):
            f = np.arange(n) / n
            points.append(a + f[:, None] * (b - a))
            arcs.append(start + f * length)
            start += length
    points.append(shape[-1:])
    arcs.append(np.array([start]))
    xy, arc = np.concatenate(points), np.concatenate(arcs)
    pairs = cKDTree(xy).query_pairs(near, output_type="ndarray")
    return bool(len(pairs)) and bool((np.abs(arc[pairs[:, 0]] - arc[pairs[:, 1]]) > apart).any())


def _entering_and_leaving(net) -> tuple[list, set[str]]:
    edges = [e for e in net.getEdges() if not e.getFunction() and e.allows(VEHICLE_CLASS)]
    has_predecessor = {t.getID() for e in edges for t in _successors(e)}
    entering = sorted((e for e in edges if e.getID() not in has_predecessor), key=lambda e: e.getID())
    leaving = {e.getID() for e in edges if not _successors(e)}
    return entering, leaving


def _shortest_paths(start) -> dict[str, tuple[str, ...]]:
    """Edge id -> the shortest edge path from ``start`` to it (Dijkstra over edge lengths; ties by id)."""
    best = {start.getID(): 0.0}
    parent: dict[str, str | None] = {start.getID(): None}
    edges = {start.getID(): start}
    heap = [(0.0, start.getID())]
    while heap:
        cost, eid = heapq.heappop(heap)
        if cost > best[eid]:
            continue
        for target in _successors(edges[eid]):
            tid = target.getID()
            new = cost + target.getLength()
            if new < best.get(tid, float("inf")):
                best[tid], parent[tid], edges[tid] = new, eid, target
                heapq.heappush(heap, (new, tid))
    paths = {}
    for eid in parent:
        path, node = [], eid
        while node is not None:
            path.append(node)
            node = parent[node]
        paths[eid] = tuple(reversed(path))
    return paths


def draw_route(net, draw: RouteDraw, rng: np.random.Generator, position: float) -> tuple[str, ...]:
    """A route for an ego starting ``position`` metres along its first edge, drawn with ``rng``: a random
    entering edge (in a random order until one has a qualifying route), then a random qualifying route."""
    junctions = junction_nodes(net)
    entering, leaving = _entering_and_leaving(net)
    room = position + PACIFICA.length + 5.0  # SUMO inserts the ego only where it fits on the first edge
    for k in rng.permutation(len(entering)):
        start = entering[int(k)]
        if start.getLength() < room:
            continue
        candidates = []
        for end, path in sorted(_shortest_paths(start).items()):
            if end not in leaving or len(path) < 2:
                continue
            facts = route_facts(net, path, position, junctions=junctions)
            if (draw.junctions[0] <= len(facts.junctions) <= draw.junctions[1]
                    and draw.length[0] <= facts.length <= draw.length[1] and (facts.turns or not draw.turn)):
                candidates.append(path)
        while candidates:  # a route that comes back to itself is drawn again (same draws where the first pick stands)
            route = candidates.pop(int(rng.integers(len(candidates))))
            if not revisits_a_node(net, route) and not comes_near_itself(net, route):
                return route
    raise RouteDrawError(
        f"no route of the network from an entering to a leaving edge crosses {draw.junctions[0]}-{draw.junctions[1]} "
        f"junctions over {draw.length[0]:g}-{draw.length[1]:g} m{' with a turn' if draw.turn else ''} "
        f"without passing a node twice or coming within {NEAR_ITSELF:g} m of itself ({len(entering)} entering edges tried)"
    )


def route_rng(family: str, seed: int) -> np.random.Generator:
    """The generator of ``family-SEED``'s route: independent of its parameter draws, the same in any process."""
    return seeded_rng(f"{family}/route", seed)
