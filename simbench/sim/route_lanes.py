"""Which lane of each route edge the ego's reference follows, and the reference centreline through them.

The lanes are chosen as a driver would: of the connections through each junction, the one that keeps the car
straight, and a lane change, where the route needs one, made gradually on the edge where it is gentlest.
Each choice is costed by how hard it makes the car steer sideways, a sideways shift ``d`` [m] over a length
``L`` [m] costing ``d / L**2`` (the peak lateral acceleration of the shift at a given speed is proportional to
it) beyond the first :data:`SHIFT_TOLERANCE`, and a lane change also :data:`LANE_CHANGE_COST` per lane; the
cheapest chain of choices over the whole route is found backwards (dynamic programming). The route is cut into
stretches of edges that continue each other's lanes one for one (an OpenStreetMap import splits a road at every
node), and a lane change may span a whole stretch.

A SUMO network connects a lane to the next edge's lanes through junction-internal lanes, and where lane counts
change or an OpenStreetMap import offsets the lanes, some connections shift sideways: one lane of Braunschweig's
network moves 4.8 m left over a 9 m junction. SUMO moves its vehicles along such a lane without lateral dynamics;
a rear-axle-steered car at 9 m/s cannot follow it, and NAVSIM's tracker overshoots it off the road. A lane change
on a stretch is a quintic blend from the lane the car arrives in to the lane it leaves from (zero lateral speed and
acceleration at both ends), over :data:`LANE_CHANGE_TIME` at the lane's speed limit per lane width, or the
stretch's length where that is shorter.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from simbench.geometry import join_polylines
from simbench.sim.route_draw import lanes_through

LANE_CHANGE_TIME = 4.0  # [s] a gradual lane change over one lane width at the lane's speed limit
LANE_WIDTH = 3.2  # [m] the lane width LANE_CHANGE_TIME is for (SUMO's default)
LANE_CHANGE_COST = 0.01  # a lane change's own cost per lane, as a 1 m shift over 10 m: none made to save a small offset
SHIFT_TOLERANCE = 0.5  # [m] of a sideways shift that costs nothing: lanes of different widths meet a few dm apart
BLEND_SPACING = 0.5  # [m] between the points of a blended lane change
TURNING = np.radians(30.0)  # [rad] a connection turning more is a turn, whose sideways offset is no shift: cost 0
MIN_LENGTH = 1.0  # [m] the least length a shift is costed over (a zero-length step still has a finite cost)


@dataclass(frozen=True, slots=True)
class LanePath:
    """A lane followed through consecutive route edges that continue each other's lanes one for one: its lane on each
    edge (sumolib lanes) and the internal lane ids between each two."""

    lanes: tuple
    vias: tuple[tuple[str, ...], ...]  # len(lanes) - 1

    def pieces(self, net) -> list[np.ndarray]:
        """The centrelines of its lanes and internal lanes, in driving order."""
        out = [_line(self.lanes[0])]
        for vias, lane in zip(self.vias, self.lanes[1:]):
            out += [_line(net.getLane(v)) for v in vias] + [_line(lane)]
        return out

    def length(self, net) -> float:
        return sum(ln.getLength() for ln in self.lanes) + sum(net.getLane(v).getLength() for vs in self.vias for v in vs)


@dataclass(frozen=True, slots=True)
class RouteLeg:
    """A stretch of the route (one edge, or several that continue each other's lanes) as the reference drives it: in
    on ``entry``, out on ``exit`` (the same path where it changes no lane), then through ``vias`` (internal lane ids)
    of the connection to the next stretch, whose SUMO ``direction`` it is ('' on the last)."""

    entry: LanePath
    exit: LanePath
    vias: tuple[str, ...] = ()
    direction: str = ""


def plan_route_lanes(net, route_edges: tuple[str, ...], start_lane: int, start_position: float,
                     usable: Callable[[object], bool]) -> tuple[RouteLeg, ...]:
    """The cheapest legs along ``route_edges`` from lane ``start_lane`` of the first, at ``start_position`` [m] on it.

    The route is cut into stretches of edges that continue each other's lanes one for one (:func:`stretches`), so
    that a lane change may span all of one. ``usable(lane)``: whether the reference may use a lane (a car's, within
    the map). Ties go to changing lanes as late as the same cost allows (a change happens where the road needs one),
    then to SUMO's nearest lane index. Raises ValueError where no connection leads from one route edge to the next.
    """
    edges = [net.getEdge(e) for e in route_edges]
    lanes = [[ln for ln in e.getLanes() if usable(ln)] for e in edges]
    first = edges[0].getLanes()[min(start_lane, len(edges[0].getLanes()) - 1)]
    if first not in lanes[0]:
        raise ValueError(f"route: the start lane {first.getID()!r} is not a car lane of the map")
    spans = stretches(net, lanes)
    paths = [_paths(net, lanes, a, b) for a, b in spans]
    # to_go[lane id]: the least cost from entering a stretch on that lane (of its first edge) to the route's end
    last = paths[-1]
    to_go = {p.lanes[0].getID(): _inner_cost(net, p) for p in last}
    best: list[dict[str, tuple]] = [{} for _ in spans]
    for j in range(len(spans) - 2, -1, -1):
        nxt_edge = edges[spans[j + 1][0]]
        entries = [p for p in paths[j] if p.lanes[0] is first] if j == 0 else paths[j]
        here: dict[str, float] = {}
        for entry in entries:
            available = entry.length(net) - (start_position if j == 0 else 0.0)
            options = []
            for exit_ in paths[j]:
                change = change_cost(entry.lanes[0], exit_.lanes[0], available) + _inner_cost(net, exit_)
                tail = exit_.lanes[-1]
                for c in tail.getOutgoing():
                    to = c.getToLane()
                    if to.getEdge() is not nxt_edge or to.getID() not in to_go:
                        continue
                    total = change + connection_cost(net, c) + to_go[to.getID()]
                    tie = (round(total, 9), exit_ is not entry, abs(to.getIndex() - tail.getIndex()), tail.getIndex(),
                           to.getIndex())
                    options.append((tie, total, exit_, c))
            if options:
                tie, total, exit_, c = min(options, key=lambda o: o[0])
                here[entry.lanes[0].getID()] = total
                best[j][entry.lanes[0].getID()] = (entry, exit_, c)
        if not here:
            a, b = edges[spans[j + 1][0] - 1].getID(), nxt_edge.getID()
            raise ValueError(f"route: no connection from edge {a!r} to {b!r}")
        to_go = here
    legs, entry_lane = [], first
    for j in range(len(spans) - 1):
        entry, exit_, c = best[j][entry_lane.getID()]
        legs.append(RouteLeg(entry, exit_, _vias(net, c), c.getDirection()))
        entry_lane = c.getToLane()
    final = next(p for p in paths[-1] if p.lanes[0] is entry_lane)
    legs.append(RouteLeg(final, final))
    return tuple(legs)


def stretches(net, lanes: list[list]) -> list[tuple[int, int]]:
    """``[start, stop)`` ranges of route edges (their usable ``lanes``, rightmost first) where each edge continues the
    one before lane for lane: as many lanes, and the i-th connecting to the i-th without a turn or a sideways offset
    of half a lane (an OpenStreetMap import splits a road at every node; SUMO's lanes run on through them)."""
    out, start = [], 0
    for k in range(len(lanes) - 1):
        if not (len(lanes[k]) == len(lanes[k + 1]) and all(
                _continuation(net, a, b) is not None for a, b in zip(lanes[k], lanes[k + 1]))):
            out.append((start, k + 1))
            start = k + 1
    out.append((start, len(lanes)))
    return out


def _continuation(net, a, b):
    """The connection from lane ``a`` to ``b`` if it runs straight on (within :data:`TURNING`, offset within half
    a lane), else None."""
    for c in a.getOutgoing():
        if c.getToLane() is b:
            turn, offset = _turn_and_offset(c)
            if turn is not None and abs(turn) <= TURNING and offset <= min(a.getWidth(), b.getWidth()) / 2:
                return c
    return None


def _paths(net, lanes: list[list], start: int, stop: int) -> list[LanePath]:
    """The lane paths of the stretch ``[start, stop)``: the i-th lane of each edge, for each i."""
    out = []
    for i in range(len(lanes[start])):
        chain = tuple(lanes[k][i] for k in range(start, stop))
        vias = tuple(_vias(net, _continuation(net, a, b)) for a, b in zip(chain[:-1], chain[1:]))
        out.append(LanePath(chain, vias))
    return out


def _inner_cost(net, path: LanePath) -> float:
    """The sideways cost of the connections within a lane path."""
    return sum(connection_cost(net, _continuation(net, a, b)) for a, b in zip(path.lanes[:-1], path.lanes[1:]))


def _vias(net, connection) -> tuple[str, ...]:
    """The internal lanes of ``connection`` in order (SUMO may split one in several pieces)."""
    out, via = [], connection.getViaLaneID()
    while via:
        out.append(via)
        nexts = net.getLane(via).getOutgoing()
        via = nexts[0].getViaLaneID() if nexts and nexts[0].getViaLaneID() else ""
    return tuple(out)


def _line(lane) -> np.ndarray:
    return np.asarray(lane.getShape(), dtype=np.float64)[:, :2]


def _direction_at_end(line: np.ndarray) -> np.ndarray | None:
    step = line[-1] - line[-2] if len(line) >= 2 else np.zeros(2)
    norm = np.hypot(*step)
    return step / norm if norm > 0 else None


def _turn_and_offset(connection) -> tuple[float | None, float]:
    """The heading change [rad] from ``connection``'s source lane's end to its target lane's start, and how far [m] the
    target's start lies off the line of the source's end (None, 0 where a lane has no direction)."""
    source, target = _line(connection.getFromLane()), _line(connection.getToLane())
    d0 = _direction_at_end(source)
    d1 = -_direction_at_end(target[::-1]) if len(target) >= 2 else None
    if d0 is None or d1 is None:
        return None, 0.0
    step = target[0] - source[-1]
    return float(np.arctan2(d0[0] * d1[1] - d0[1] * d1[0], d0 @ d1)), float(abs(d0[0] * step[1] - d0[1] * step[0]))


def connection_cost(net, connection) -> float:
    """How sideways ``connection`` moves a car: its target lane's start off the line of its source lane's end
    [m], over the internal lanes' length [m] (``d / L**2``); 0 for a turn (more than :data:`TURNING`)."""
    turn, offset = _turn_and_offset(connection)
    if turn is None or abs(turn) > TURNING:
        return 0.0
    step = np.subtract(connection.getToLane().getShape()[0][:2], connection.getFromLane().getShape()[-1][:2])
    length = sum(net.getLane(v).getLength() for v in _vias(net, connection)) or float(np.hypot(*step))
    return shift_cost(offset, length)


def shift_cost(shift: float, length: float) -> float:
    """The cost of moving ``shift`` [m] sideways over ``length`` [m]: ``d / L**2`` of the shift beyond
    :data:`SHIFT_TOLERANCE`."""
    return max(shift - SHIFT_TOLERANCE, 0.0) / max(length, MIN_LENGTH) ** 2


def change_cost(entry, exit_, available: float) -> float:
    """The cost of changing from lane ``entry`` to ``exit_`` of one edge within ``available`` [m] of it (0 if they are
    the same lane): :data:`LANE_CHANGE_COST` per lane width crossed plus the shift over its blend length
    (:func:`blend_length`)."""
    if entry is exit_:
        return 0.0
    shift = lane_gap(entry, exit_)
    lanes = max(round(shift / LANE_WIDTH), 1)
    return LANE_CHANGE_COST * lanes + shift_cost(shift, blend_length(shift, exit_.getSpeed(), available))


def lane_gap(a, b) -> float:
    """[m] between two lanes of one edge, at the middle of their lengths."""
    return float(np.hypot(*(_at_fraction(_line(a), np.array([0.5])) - _at_fraction(_line(b), np.array([0.5])))[0]))


def blend_length(shift: float, speed_limit: float, available: float) -> float:
    """[m] over which a lane change moves ``shift`` [m] sideways: :data:`LANE_CHANGE_TIME` at ``speed_limit`` [m/s]
    per :data:`LANE_WIDTH`, at most ``available`` [m]."""
    ideal = LANE_CHANGE_TIME * speed_limit * max(shift / LANE_WIDTH, 1.0)
    return float(max(min(ideal, available), 0.0))


def _arc_fractions(line: np.ndarray) -> np.ndarray:
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(line, axis=0).T))])
    return cum / cum[-1] if cum[-1] > 0 else np.linspace(0.0, 1.0, len(line))


def _at_fraction(line: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Points ``(U, 2)`` at fractions ``u`` of ``line``'s length."""
    if len(line) < 2:
        return np.repeat(line[:1], len(u), axis=0)
    f = _arc_fractions(line)
    return np.stack([np.interp(u, f, line[:, 0]), np.interp(u, f, line[:, 1])], axis=-1)


def smootherstep(x: np.ndarray) -> np.ndarray:
    """The quintic 0 -> 1 on [0, 1] with zero first and second derivatives at both ends."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


def lane_change_line(entry: np.ndarray, exit_: np.ndarray, start: float, length: float) -> np.ndarray:
    """The centreline ``(P, 2)`` of a change from lane ``entry`` to ``exit_`` (centrelines of one edge) that begins
    ``start`` [m] along ``entry`` and takes ``length`` [m]: ``entry``'s points before, ``exit_``'s after, and between
    them, every :data:`BLEND_SPACING`, the two lanes' points at the same fraction of their lengths blended by
    :func:`smootherstep`."""
    total = float(np.sum(np.hypot(*np.diff(entry, axis=0).T))) if len(entry) >= 2 else 0.0
    if total <= 0.0 or length <= 0.0:
        return exit_
    u0, u1 = min(start / total, 1.0), min((start + length) / total, 1.0)
    samples = np.linspace(u0, u1, max(int(np.ceil(length / BLEND_SPACING)), 1) + 1)
    w = smootherstep((samples - u0) / (u1 - u0))[:, None] if u1 > u0 else np.ones((len(samples), 1))
    blend = (1.0 - w) * _at_fraction(entry, samples) + w * _at_fraction(exit_, samples)
    before = entry[_arc_fractions(entry) < u0]
    after = exit_[_arc_fractions(exit_) > u1]
    return np.concatenate([before, blend, after])


def route_centerline(legs: tuple[RouteLeg, ...], net, start_position: float) -> np.ndarray:
    """The reference centreline ``(C, 2)`` along ``legs``: each stretch's lane path (or its lane change, begun at the
    start of the stretch, or at ``start_position`` [m] on the first) and its connection's internal lanes, joined as
    :meth:`~simbench.scene.record.Lanes.chain_centerline` joins lanes (:func:`~simbench.geometry.join_polylines`)."""
    pieces = []
    for k, leg in enumerate(legs):
        if leg.entry is leg.exit:
            pieces += leg.exit.pieces(net)
        else:
            start = start_position if k == 0 else 0.0
            available = leg.entry.length(net) - start
            length = blend_length(lane_gap(leg.entry.lanes[0], leg.exit.lanes[0]), leg.exit.lanes[0].getSpeed(), available)
            entry, exit_ = join_polylines(leg.entry.pieces(net)), join_polylines(leg.exit.pieces(net))
            pieces.append(lane_change_line(entry, exit_, start, length))
        pieces += [_line(net.getLane(v)) for v in leg.vias]
    return join_polylines(pieces)


def driver_lanes(net, route_edges: tuple[str, ...], start_lane: int, usable: Callable[[object], bool]) -> list[str]:
    """Lane ids (normal and internal, in order) that SUMO's own driver takes along ``route_edges``, as its strategic
    lane choice does: at each junction, of the connections onto the next edge, the one into a lane from which the
    rest of the route needs no change (:func:`~simbench.sim.route_draw.lanes_through`), nearest in lane index; where
    the lane it is on has none, the nearest lane of its edge that has one (SUMO changes lanes somewhere on the edge;
    this chain steps at the edge's start). The expert's speed ahead of curves reads this path, not the reference's
    (:func:`plan_route_lanes`), whose gentler connections and lane changes SUMO does not drive."""
    through = lanes_through(net, tuple(route_edges), usable)
    edge = net.getEdge(route_edges[0])
    lane = edge.getLanes()[min(start_lane, len(edge.getLanes()) - 1)]
    chain = [lane.getID()]
    for k, nxt in enumerate(route_edges[1:], start=1):
        def onto(source, good=True):  # connections from ``source`` onto usable lanes of ``nxt`` (good: that drive on)
            return [c for c in source.getOutgoing() if c.getToLane().getEdge().getID() == nxt and usable(c.getToLane())
                    and (not good or c.getToLane().getIndex() in through[k])]

        options = onto(lane) or onto(lane, good=False)
        if not options:
            others = sorted((ln for ln in lane.getEdge().getLanes() if usable(ln) and onto(ln)),
                            key=lambda ln: abs(ln.getIndex() - lane.getIndex()))
            if others:
                lane = others[0]
                chain[-1] = lane.getID()
                options = onto(lane)
        if not options:
            raise ValueError(f"route: no connection from edge {lane.getEdge().getID()!r} to {nxt!r}")
        conn = min(options, key=lambda c: abs(c.getToLane().getIndex() - lane.getIndex()))
        chain += list(_vias(net, conn))
        lane = conn.getToLane()
        chain.append(lane.getID())
    return chain


__all__ = ["LanePath", "RouteLeg", "driver_lanes", "plan_route_lanes", "route_centerline", "stretches"]
