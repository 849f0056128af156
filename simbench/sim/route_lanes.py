"""Which lane of each route edge the ego's reference follows, and the reference centreline through them.

The lanes are chosen as a driver would: of the connections through each junction, the one that keeps the car
straight, and a lane change, where the route needs one, made gradually on the edge where it is gentlest.
Each choice is costed by how hard it makes the car steer sideways, a sideways shift ``d`` [m] over a length
``L`` [m] costing ``d / L**2`` (the peak lateral acceleration of the shift at a given speed is proportional to
it), and the cheapest chain of choices over the whole route is found backwards (dynamic programming).

A SUMO network connects a lane to the next edge's lanes through junction-internal lanes, and where lane counts
change or an OpenStreetMap import offsets the lanes, some connections shift sideways: one lane of Braunschweig's
network moves 4.8 m left over a 9 m junction. SUMO moves its vehicles along such a lane without lateral dynamics;
a rear-axle-steered car at 9 m/s cannot follow it, and NAVSIM's tracker overshoots it off the road. A lane change
on an edge is a quintic blend from the lane the car arrives in to the lane it leaves from (zero lateral speed and
acceleration at both ends), over :data:`LANE_CHANGE_TIME` at the lane's speed limit per lane width, or the edge's
length where that is shorter.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

LANE_CHANGE_TIME = 4.0  # [s] a gradual lane change over one lane width at the lane's speed limit
LANE_WIDTH = 3.2  # [m] the lane width LANE_CHANGE_TIME is for (SUMO's default)
LANE_CHANGE_COST = 0.01  # a lane change's own cost, as a 1 m shift over 10 m: no change made only to save a small offset
BLEND_SPACING = 0.5  # [m] between the points of a blended lane change
TURNING = np.radians(30.0)  # [rad] a connection turning more is a turn, whose sideways offset is no shift: cost 0
MIN_LENGTH = 1.0  # [m] the least length a shift is costed over (a zero-length step still has a finite cost)


@dataclass(frozen=True, slots=True)
class RouteLeg:
    """One route edge as the reference drives it: in on ``entry``, out from ``exit`` (sumolib lanes of the edge; the
    same lane where no change is made), then through ``vias`` (internal lane ids) of the connection to the next edge,
    whose SUMO ``direction`` it is ('' on the last edge)."""

    entry: object
    exit: object
    vias: tuple[str, ...] = ()
    direction: str = ""


def plan_route_lanes(net, route_edges: tuple[str, ...], start_lane: int, start_position: float,
                     usable: Callable[[object], bool]) -> tuple[RouteLeg, ...]:
    """The cheapest legs along ``route_edges`` from lane ``start_lane`` of the first, at ``start_position`` [m] on it.

    ``usable(lane)``: whether the reference may use a lane (a car's, within the map). Ties go to changing lanes as
    late as the same cost allows (a change happens where the road needs one), then to SUMO's nearest lane index.
    Raises ValueError where no connection leads from one route edge to the next.
    """
    edges = [net.getEdge(e) for e in route_edges]
    lanes = [[ln for ln in e.getLanes() if usable(ln)] for e in edges]
    first = edges[0].getLanes()[min(start_lane, len(edges[0].getLanes()) - 1)]
    # to_go[lane id]: the least cost from entering the edge on that lane to the route's end
    to_go = {ln.getID(): 0.0 for ln in lanes[-1]}
    best: list[dict[str, tuple]] = [{} for _ in edges]
    for k in range(len(edges) - 2, -1, -1):
        available = edges[k].getLength() - (start_position if k == 0 else 0.0)
        entries = [first] if k == 0 else lanes[k]
        here: dict[str, float] = {}
        for entry in entries:
            options = []
            for exit_ in lanes[k]:
                change = change_cost(entry, exit_, available)
                for c in exit_.getOutgoing():
                    to = c.getToLane()
                    if to.getEdge() is not edges[k + 1] or to.getID() not in to_go:
                        continue
                    total = change + connection_cost(net, c) + to_go[to.getID()]
                    tie = (round(total, 9), exit_ is not entry, abs(to.getIndex() - exit_.getIndex()), exit_.getIndex(),
                           to.getIndex())
                    options.append((tie, total, exit_, c))
            if options:
                tie, total, exit_, c = min(options, key=lambda o: o[0])
                here[entry.getID()] = total
                best[k][entry.getID()] = (exit_, c)
        if not here:
            raise ValueError(f"route: no connection from edge {edges[k].getID()!r} to {edges[k + 1].getID()!r}")
        to_go = here
    legs, entry = [], first
    for k in range(len(edges) - 1):
        exit_, c = best[k][entry.getID()]
        legs.append(RouteLeg(entry, exit_, _vias(net, c), c.getDirection()))
        entry = c.getToLane()
    legs.append(RouteLeg(entry, entry))
    return tuple(legs)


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


def connection_cost(net, connection) -> float:
    """How sideways ``connection`` moves a car: its target lane's start off the line of its source lane's end
    [m], over the internal lanes' length [m] (``d / L**2``); 0 for a turn (more than :data:`TURNING`)."""
    source, target = _line(connection.getFromLane()), _line(connection.getToLane())
    d0 = _direction_at_end(source)
    d1 = -_direction_at_end(target[::-1]) if len(target) >= 2 else None
    if d0 is None or d1 is None:
        return 0.0
    turn = np.arctan2(d0[0] * d1[1] - d0[1] * d1[0], d0 @ d1)
    if abs(turn) > TURNING:
        return 0.0
    step = target[0] - source[-1]
    offset = abs(d0[0] * step[1] - d0[1] * step[0])
    length = sum(net.getLane(v).getLength() for v in _vias(net, connection)) or float(np.hypot(*step))
    return offset / max(length, MIN_LENGTH) ** 2


def change_cost(entry, exit_, available: float) -> float:
    """The cost of changing from lane ``entry`` to ``exit_`` of one edge within ``available`` [m] of it (0 if they are
    the same lane): :data:`LANE_CHANGE_COST` plus the shift over its blend length (:func:`blend_length`)."""
    if entry is exit_:
        return 0.0
    shift = lane_gap(entry, exit_)
    return LANE_CHANGE_COST + shift / max(blend_length(shift, exit_.getSpeed(), available), MIN_LENGTH) ** 2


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
    """The reference centreline ``(C, 2)`` along ``legs``: each edge's lane (or its lane change, begun at the start of
    the edge, or at ``start_position`` [m] on the first) and its connection's internal lanes, joined as
    :meth:`~simbench.scene.record.Lanes.chain_centerline` joins lanes (each piece after the first without its first
    point, then no point within 1 um of the one before)."""
    pieces = []
    for k, leg in enumerate(legs):
        entry, exit_ = _line(leg.entry), _line(leg.exit)
        if leg.entry is leg.exit:
            pieces.append(exit_)
        else:
            start = start_position if k == 0 else 0.0
            available = leg.entry.getLength() - start
            length = blend_length(lane_gap(leg.entry, leg.exit), leg.exit.getSpeed(), available)
            pieces.append(lane_change_line(entry, exit_, start, length))
        pieces += [_line(net.getLane(v)) for v in leg.vias]
    points = np.concatenate([p if n == 0 else p[1:] for n, p in enumerate(pieces)])
    keep = np.ones(len(points), bool)
    keep[1:] = np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-6
    return points[keep]


__all__ = ["RouteLeg", "plan_route_lanes", "route_centerline"]
