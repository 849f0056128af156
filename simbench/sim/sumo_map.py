"""Map geometry for the metrics from a SUMO network (sumolib), in NAVSIM's layers.

- lanes: every lane a passenger car may use, junction-internal lanes as connectors; polygons are
  the centreline offset by +-width/2;
- roadblocks: one polygon per normal edge (its drivable lanes together); intersections: junction
  shapes; SUMO has no car parks here;
- route: the ego's lane chain along its route edges through the connecting internal lanes; the
  reference centreline (EP, LK) is that chain's centre polyline.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import sumolib

from simbench.scene.builder import lane_polygon
from simbench.scene.record import AreaKind, Areas, Lanes, MapGeometry, Ragged


@dataclass(frozen=True, slots=True)
class SumoMap:
    """The static map of one network, with the lookups the world needs."""

    geometry: MapGeometry
    lane_index: dict[str, int]
    turn_at: dict[str, str]  # route lane id -> SUMO direction of the connection leaving it ('s', 'l', 'r', ...)


def _drivable(lane) -> bool:
    return lane.allows("passenger") and lane.getEdge().getFunction() not in ("crossing", "walkingarea")


def load_net(net_file: Path):
    return sumolib.net.readNet(str(net_file), withInternal=True, withPrograms=True)


def extract_map(net, route_edges: tuple[str, ...], start_lane: int) -> SumoMap:
    """Lanes, areas, route and centreline of ``net`` for an ego driving ``route_edges`` from lane ``start_lane``."""
    lanes = [ln for e in net.getEdges(withInternal=True) for ln in e.getLanes() if _drivable(ln)]
    index = {ln.getID(): k for k, ln in enumerate(lanes)}
    successors = [[] for _ in lanes]
    for k, ln in enumerate(lanes):
        for c in ln.getOutgoing():
            via = c.getViaLaneID()
            target = via if via and via in index else c.getToLane().getID()
            if target in index:
                successors[k].append(index[target])
        if ln.getEdge().getFunction() == "internal":
            for c in ln.getOutgoing():  # internal lanes chain to the next internal or normal lane
                if c.getToLane().getID() in index and index[c.getToLane().getID()] not in successors[k]:
                    successors[k].append(index[c.getToLane().getID()])
    chain, turn_at = _route_chain(net, route_edges, start_lane, index)
    on_route_edges = set(route_edges) | {lanes[i].getEdge().getID() for i in chain}
    centerlines = [np.asarray(ln.getShape(), dtype=np.float64)[:, :2] for ln in lanes]
    table = Lanes(
        ids=tuple(index),
        centerlines=Ragged.from_rows(centerlines),
        polygons=Ragged.from_rows([lane_polygon(c, ln.getWidth()) for c, ln in zip(centerlines, lanes)]),
        width=np.array([ln.getWidth() for ln in lanes], dtype=np.float64),
        successors=Ragged.from_rows(successors, width=None, dtype=np.int64),
        on_route=np.array([ln.getEdge().getID() in on_route_edges for ln in lanes]),
        is_connector=np.array([ln.getEdge().getFunction() == "internal" for ln in lanes]),
        speed_limit=np.array([ln.getSpeed() for ln in lanes], dtype=np.float64),
    )
    geometry = MapGeometry(table, _areas(net), np.array(chain, dtype=np.int64), table.chain_centerline(chain))
    return SumoMap(geometry, index, turn_at)


def _route_chain(net, route_edges, start_lane: int, index: dict[str, int]) -> tuple[list[int], dict[str, str]]:
    """Lane indices along the route (normal lanes and the internal lanes between them), and turn directions."""
    edge = net.getEdge(route_edges[0])
    lane = edge.getLanes()[min(start_lane, len(edge.getLanes()) - 1)]
    chain, turns = [index[lane.getID()]], {}
    for nxt in route_edges[1:]:
        options = [c for c in lane.getOutgoing() if c.getToLane().getEdge().getID() == nxt]
        if not options:  # change lanes on this edge to one that connects
            for other in lane.getEdge().getLanes():
                options = [c for c in other.getOutgoing() if c.getToLane().getEdge().getID() == nxt]
                if options:
                    break
        if not options:
            raise ValueError(f"route: no connection from edge {lane.getEdge().getID()!r} to {nxt!r}")
        conn = min(options, key=lambda c: abs(c.getToLane().getIndex() - lane.getIndex()))
        turns[lane.getID()] = conn.getDirection()
        via = conn.getViaLaneID()
        while via and via in index:  # an internal lane may be split in several pieces
            chain.append(index[via])
            via_lane = net.getLane(via)
            nexts = [c for c in via_lane.getOutgoing()]
            via = nexts[0].getViaLaneID() if nexts and nexts[0].getViaLaneID() else ""
        lane = conn.getToLane()
        chain.append(index[lane.getID()])
    return chain, turns


def _areas(net) -> Areas:
    ids, kinds, rings = [], [], []
    for edge in net.getEdges(withInternal=False):
        drivable = [ln for ln in edge.getLanes() if _drivable(ln)]
        if not drivable:
            continue
        right, left = drivable[0], drivable[-1]  # SUMO lane 0 is the rightmost
        right_border = lane_polygon(np.asarray(right.getShape())[:, :2], right.getWidth())
        left_border = lane_polygon(np.asarray(left.getShape())[:, :2], left.getWidth())
        n_r, n_l = len(right_border) // 2, len(left_border) // 2
        ring = np.concatenate([right_border[:n_r], left_border[n_l:]])  # right border forward, left border back
        ids.append(edge.getID())
        kinds.append(AreaKind.ROADBLOCK)
        rings.append(ring)
    for node in net.getNodes():
        shape = np.asarray(node.getShape(), dtype=np.float64)
        if node.getType() == "dead_end" or len(shape) < 3:
            continue
        ids.append(f"junction:{node.getID()}")
        kinds.append(AreaKind.INTERSECTION)
        rings.append(shape[:, :2])
    # SUMO's junction shapes do not meet curved edges exactly (slivers up to ~0.65 m); the internal
    # lanes, which lie inside the junction, are counted as intersection area too to close them.
    for edge in net.getEdges(withInternal=True):
        if edge.getFunction() != "internal":
            continue
        for lane in edge.getLanes():
            if _drivable(lane) and len(lane.getShape()) >= 2:
                ids.append(f"internal:{lane.getID()}")
                kinds.append(AreaKind.INTERSECTION)
                rings.append(lane_polygon(np.asarray(lane.getShape(), dtype=np.float64)[:, :2], lane.getWidth()))
    return Areas(tuple(ids), np.array(kinds, dtype=np.int8), Ragged.from_rows(rings))
