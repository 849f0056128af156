"""Map geometry for the metrics from a SUMO network (sumolib), in NAVSIM's layers.

- lanes: every lane a passenger car may use, junction-internal lanes as connectors; polygons are
  the centreline offset by +-width/2;
- roadblocks: one polygon per normal edge (its drivable lanes together); intersections: junction
  shapes, the internal lanes and the joints between lanes; SUMO has no car parks here. Lane polygons end square
  to their last segment, and netconvert cuts junction shapes obliquely, so where a path bends at a joint (a curved
  ring edge meeting its junction lane, 5 degrees and more) the two caps open a wedge on the outside of the bend
  that no polygon covered: slivers up to ~0.3 m deep, where even SUMO's own driver left the drivable area. Each
  joint is closed by the hull of the two lanes' half-width discs about it (``_joints``), so every point within
  half a lane width of a centreline is drivable (tests/test_drivable_area.py). Every lane that turns (2 degrees and
  more) also gets the swept path of a Pacifica whose rear axle follows its centreline (``_swept_pieces``): SUMO lays
  a vehicle along its lane as a chord between its bumpers, so its lanes and junctions are a car's width about that
  chord, and a rear-axle-steered car (NAVSIM's planners, tracker and ego reference) swings its front out of them in
  every turn; real kerbs are laid out for that path. The pieces are roadblocks (DAC reads only the union);
- route: the ego's lane chain along its route edges through the connecting internal lanes; the
  reference centreline (EP, LK) is that chain's centre polyline.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import sumolib
from scipy.spatial import ConvexHull, QhullError, cKDTree

from simbench.geometry import box_corners, distinct_points, polyline_poses, unwrap_angles, wrap_angle
from simbench.scene.builder import lane_polygon
from simbench.scene.polygon_index import PolygonIndex
from simbench.scene.record import AreaKind, Areas, Lanes, MapGeometry, Ragged
from simbench.sim.route_lanes import driver_lanes, plan_route_lanes, route_centerline
from simbench.states import PACIFICA, VehicleParameters, rear_axle_to_center


@dataclass(frozen=True, slots=True)
class SumoMap:
    """The static map of one network, with the lookups the world needs."""

    geometry: MapGeometry
    lane_index: dict[str, int]
    turn_at: dict[str, str]  # lane id of a route edge -> SUMO direction onto the next route edge ('s', 'l', 'r', ...)
    lane_polygons: PolygonIndex  # the lanes' polygons, to find the lane under a point
    driver_centerline: np.ndarray  # (C, 2) the lanes SUMO's own driver takes (route_lanes.driver_lanes), world frame
    driver_route: tuple[str, ...] = ()  # those lanes' ids, normal and internal, in order


def _drivable(lane) -> bool:
    return lane.allows("passenger") and lane.getEdge().getFunction() not in ("crossing", "walkingarea")


MAP_RADIUS = 200.0  # [m] the map keeps what lies this close to the ego's route (a city network is kilometres wide)


def load_net(net_file: Path):
    return sumolib.net.readNet(str(net_file), withInternal=True, withPrograms=True)


def scenario_map(net_file: Path, route_edges: tuple[str, ...], start_lane: int, start_position: float = 0.0) -> SumoMap:
    """:func:`extract_map` of a built scenario's network, kept per process: the reference run and the policy's run of a
    scenario, and every episode a worker runs on it again, share one parse and one extraction (seconds on a city)."""
    stat = Path(net_file).stat()
    return _scenario_map(str(net_file), stat.st_mtime_ns, stat.st_size, tuple(route_edges), start_lane,
                         float(start_position))


@functools.lru_cache(maxsize=4)
def _scenario_map(net_file: str, mtime_ns: int, size: int, route_edges: tuple[str, ...], start_lane: int,
                  start_position: float) -> SumoMap:
    return extract_map(load_net(Path(net_file)), route_edges, start_lane, start_position)


def _near_route(net, route_edges: tuple[str, ...], radius: float):
    """A test ``near(points (N, 2)) -> bool``: whether any point lies within ``radius`` of the route's lane shapes."""
    points = np.concatenate([np.asarray(ln.getShape(), dtype=np.float64)[:, :2]
                             for e in route_edges for ln in net.getEdge(e).getLanes()])
    tree = cKDTree(points)

    def near(shape: np.ndarray) -> bool:
        distance, _ = tree.query(np.asarray(shape, dtype=np.float64)[:, :2], distance_upper_bound=radius)
        return bool(np.isfinite(distance).any())

    return near


def extract_map(net, route_edges: tuple[str, ...], start_lane: int, start_position: float = 0.0,
                radius: float = MAP_RADIUS) -> SumoMap:
    """Lanes, areas, route and centreline of ``net`` within ``radius`` of ``route_edges``, for an ego driving them from
    lane ``start_lane``, ``start_position`` [m] along the first edge. Lane shapes are kept whole (a lane with a point
    that close is kept)."""
    near = _near_route(net, route_edges, radius)
    lanes = [ln for e in net.getEdges(withInternal=True) for ln in e.getLanes() if _drivable(ln) and near(ln.getShape())]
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
    chain, turn_at, centerline = _route_chain(net, route_edges, start_lane, start_position, index)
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
    geometry = MapGeometry(table, _areas(net, near), np.array(chain, dtype=np.int64), centerline)
    driver = [i for i in driver_lanes(net, tuple(route_edges), start_lane, lambda ln: ln.getID() in index) if i in index]
    return SumoMap(geometry, index, turn_at, PolygonIndex.kept(table.polygons),  # the episode's scoring reuses it
                   table.chain_centerline([index[i] for i in driver]), tuple(driver))


def _route_chain(net, route_edges, start_lane: int, start_position: float, index: dict[str, int]
                 ) -> tuple[list[int], dict[str, str], np.ndarray]:
    """Lane indices along the route (normal lanes and the internal lanes between them), turn directions, and the
    reference centreline (:mod:`simbench.sim.route_lanes`: the straightest connections, and a lane change, where the
    route needs one, blended over the stretch of edges where it is gentlest).

    A stretch where the reference changes lanes lists both lanes of each of its edges, the one it arrives in first.
    Turn directions: the reference's turn onto each next stretch, for both lanes of a change; every other lane of a
    route edge with a connection onto the next route edge, that connection's (the navigation command where SUMO's
    driver, or a policy, is in another lane than the reference).
    """
    legs = plan_route_lanes(net, tuple(route_edges), start_lane, start_position, lambda ln: ln.getID() in index)
    chain, turns = [], {}
    for leg in legs:
        paths = tuple(dict.fromkeys((leg.entry, leg.exit)))
        for k in range(len(leg.entry.lanes)):
            chain += [index[path.lanes[k].getID()] for path in paths]
            for path in paths:
                chain += [index[v] for v in (path.vias[k] if k < len(path.vias) else ()) if v in index]
        chain += [index[v] for v in leg.vias if v in index]
        for path in paths if leg.direction else ():  # the turn the reference makes, also from the lane it changes out of
            turns[path.lanes[-1].getID()] = leg.direction
    for a, b in zip(route_edges[:-1], route_edges[1:]):  # every other lane onto the next edge (SUMO's driver may be there)
        for lane in net.getEdge(a).getLanes():
            directions = [c.getDirection() for c in lane.getOutgoing() if c.getToLane().getEdge().getID() == b]
            if directions and lane.getID() in index:
                turns.setdefault(lane.getID(), min(directions))
    return chain, turns, route_centerline(legs, net, start_position)


def _areas(net, near=None) -> Areas:
    """NAVSIM's drivable layers: edge roadblocks, junction shapes, internal lanes and the joints between lanes;
    only those with a point ``near`` the route (:func:`_near_route`; None: all)."""
    near = near or (lambda shape: True)
    ids, kinds, rings = [], [], []
    for edge in net.getEdges(withInternal=False):
        drivable = [ln for ln in edge.getLanes() if _drivable(ln)]
        if not drivable or not any(near(ln.getShape()) for ln in drivable):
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
        if node.getType() == "dead_end" or len(shape) < 3 or not near(shape):
            continue
        ids.append(f"junction:{node.getID()}")
        kinds.append(AreaKind.INTERSECTION)
        rings.append(shape[:, :2])
    # Internal lanes lie inside their junction, but SUMO's junction shapes do not always reach them.
    for edge in net.getEdges(withInternal=True):
        if edge.getFunction() != "internal":
            continue
        for lane in edge.getLanes():
            if _drivable(lane) and len(lane.getShape()) >= 2 and near(lane.getShape()):
                ids.append(f"internal:{lane.getID()}")
                kinds.append(AreaKind.INTERSECTION)
                rings.append(lane_polygon(np.asarray(lane.getShape(), dtype=np.float64)[:, :2], lane.getWidth()))
    for name, ring in _joints(net, near):
        ids.append(name)
        kinds.append(AreaKind.INTERSECTION)
        rings.append(ring)
    for edge in net.getEdges(withInternal=True):
        for lane in edge.getLanes():
            if _drivable(lane) and len(lane.getShape()) >= 2 and near(lane.getShape()):
                for name, ring in _swept_areas(lane):
                    ids.append(name)
                    kinds.append(AreaKind.ROADBLOCK)
                    rings.append(ring)
    # a zero-length internal lane's outline (its one point twice) or a flat hull covers nothing, and is no polygon
    keep = [k for k, ring in enumerate(rings) if len(ring) >= 3]
    return Areas(tuple(ids[k] for k in keep), np.array([kinds[k] for k in keep], dtype=np.int8),
                 Ragged.from_rows([rings[k] for k in keep]))


JOINT_STEP = np.radians(5.0)  # [rad] arc sampling of a joint: the chord leaves at most w/2 (1 - cos 2.5 deg), 2 mm at 4.5 m
JOINT_MIN_TURN = np.radians(0.05)  # [rad] below (and with the ends within 1 mm) two lanes' caps meet without a wedge


SWEPT_SPACING = 0.5  # [m] between the rear-axle poses of a lane's swept path
SWEPT_PIECE_TURN = np.radians(15.0)  # [rad] most heading change in one swept piece (a single step may turn more)
SWEPT_INSIDE_CUT = 0.1  # [m] most a piece's hull may reach past the car's inner side inside its bend
SWEPT_MIN_TURN = np.radians(2.0)  # [rad] a lane turning less gets no swept pieces (its own polygon holds the car)
SWEPT_STRAIGHT = SWEPT_MIN_TURN / 10  # [rad] a piece turning less is straight: a lane wider than a car holds it
SWEPT_REVERSAL = np.pi / 2  # [rad] a step turning more reverses the shape: no piece spans it


def _rear_axle_poses(centerline: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Arc lengths ``(N,)`` [m], rear-axle points ``(N, 2)`` and headings ``(N,)`` [rad, unwrapped] every SWEPT_SPACING
    along ``centerline`` (world frame), heading along the resampled line (central differences: SUMO's shapes carry
    centimetre zigzags at some joints whose own segment headings would turn a box by 90 degrees); None without length."""
    p = distinct_points(centerline)
    if len(p) < 2:
        return None
    length = float(np.sum(np.hypot(*np.diff(p, axis=0).T)))
    s = np.linspace(0.0, length, max(2, int(np.ceil(length / SWEPT_SPACING)) + 1))
    xy = polyline_poses(p, s)[:, :2]
    tangent = np.gradient(xy, axis=0)
    return s, xy, unwrap_angles(np.arctan2(tangent[:, 1], tangent[:, 0]))


def _inside_excess(xy: np.ndarray, heading: np.ndarray, corners: np.ndarray, vehicle: VehicleParameters) -> float:
    """[m] how far a hull of the boxes ``corners`` ``(K, 4, 2)`` at the poses ``xy``, ``heading`` ``(K, ...)`` reaches
    inside the bend past the car's inner side at its rear axle, the innermost point of each box on a path: the
    distance of those points outside the chord from the first box's inner rear corner to the last one's inner front
    corner, which the hull's inner boundary follows."""
    side = 1.0 if heading[-1] >= heading[0] else -1.0  # +1: a left bend, the inside to the left
    inner = xy + side * np.stack([-np.sin(heading), np.cos(heading)], axis=1) * vehicle.width / 2
    a, b = corners[0, 1 if side > 0 else 2], corners[-1, 0 if side > 0 else 3]  # (FL, RL, RR, FR)
    chord = b - a
    length = np.hypot(*chord)
    if length == 0.0:
        return 0.0
    outward = -side * (chord[0] * (inner[:, 1] - a[1]) - chord[1] * (inner[:, 0] - a[0])) / length
    return float(max(outward.max(), 0.0))


def _swept_pieces(centerline: np.ndarray, vehicle: VehicleParameters = PACIFICA) -> list[np.ndarray]:
    """The road a ``vehicle`` covers when its rear axle follows ``centerline`` (world frame, m) with the path's heading:
    anticlockwise rings ``(K, 2)``, the convex hulls of its boxes along pieces of the lane, each turning at most
    SWEPT_PIECE_TURN and reaching at most SWEPT_INSIDE_CUT past the car's inner side inside its bend ([] for a lane
    turning less than SWEPT_MIN_TURN; straight pieces are left to the lane's polygon, which assumes a lane wider than
    the car).

    SUMO lays a vehicle along its lane as a chord between its bumpers, so its lane shapes and junctions are as wide as
    a car's width about that chord. A car steered by its rear axle along the same line (NAVSIM's planners and tracker,
    nuPlan's rear-axle reference) swings its outer front corner ``front**2 / (2 (R + width / 2))`` past its own half
    width on a curve of radius R: 0.7 m on a 10 m junction turn, where a 3.2 m lane leaves 0.45 m. Real kerbs are laid
    out for that swept path. Without these pieces PDM-Closed's open-loop DAC on the real networks' bends was 0.92-0.97
    (docs/metrics.md, item 10).
    """
    poses = _rear_axle_poses(centerline)
    if poses is None or np.ptp(poses[2]) < SWEPT_MIN_TURN:
        return []
    s, xy, heading = poses
    corners = _rear_axle_boxes(xy, heading, vehicle)  # (N, 4, 2)
    # each pose's box also at the headings of the steps before and after it: a car on the line itself turns
    # between them, and the central difference alone lags it by up to a degree where the curvature jumps (5 cm at
    # the front corners)
    step = np.diff(xy, axis=0)
    step = heading[:-1] + wrap_angle(np.arctan2(step[:, 1], step[:, 0]) - heading[:-1])
    before = _rear_axle_boxes(xy, np.concatenate([heading[:1], step]), vehicle)
    after = _rear_axle_boxes(xy, np.concatenate([step, heading[-1:]]), vehicle)
    pieces, first = [], 0
    while first < len(s) - 1:
        if abs(heading[first + 1] - heading[first]) > SWEPT_REVERSAL:
            first += 1
            continue
        last = first + 1
        while last < len(s) - 1 and abs(heading[last + 1] - heading[last]) <= SWEPT_REVERSAL:
            grown = slice(first, last + 2)
            if (np.ptp(heading[grown]) > SWEPT_PIECE_TURN
                    or _inside_excess(xy[grown], heading[grown], corners[grown], vehicle) > SWEPT_INSIDE_CUT):
                break
            last += 1
        if np.ptp(heading[first:last + 1]) > SWEPT_STRAIGHT:
            span = slice(first, last + 1)
            pieces.append(_convex_hull(np.concatenate([corners[span], before[span], after[span]]).reshape(-1, 2)))
        first = last
    return pieces


def _rear_axle_boxes(xy: np.ndarray, heading: np.ndarray, vehicle: VehicleParameters) -> np.ndarray:
    """Corners ``(N, 4, 2)`` (FL, RL, RR, FR: :func:`~simbench.geometry.box_corners`) of ``vehicle`` with its rear axle
    at ``xy`` ``(N, 2)``, heading ``heading`` ``(N,)``."""
    center = rear_axle_to_center(np.column_stack([xy, heading]), vehicle)
    return box_corners(center[:, :2], heading, vehicle.length, vehicle.width)


def _swept_areas(lane) -> list[tuple[str, np.ndarray]]:
    """The ids and rings of ``lane``'s swept pieces (:func:`_swept_pieces`) that reach out of its own polygon (the
    others add nothing: on a gentle bend of a lane wider than the car the box stays in it; 7 % of a real-network
    scene's areas). They are roadblocks: DAC reads only the drivable area's union, and as intersections
    they would stretch v2.2's DDC and LK skips and NC's blame zone past the junction by the car's length."""
    shape = np.asarray(lane.getShape(), dtype=np.float64)[:, :2]
    pieces = _swept_pieces(shape)
    if not pieces:
        return []
    own = PolygonIndex.build(Ragged.from_rows([lane_polygon(shape, lane.getWidth())]))
    return [(f"swept:{lane.getID()}:{k}", ring) for k, ring in enumerate(pieces) if not own.contains_any(ring).all()]


def _joints(net, near=None) -> list[tuple[str, np.ndarray]]:
    """A polygon at each place where a drivable lane ends and the next one begins (lane to internal lane, internal lane
    to internal or normal lane, lane to lane where a junction has no internal lanes) whose end caps leave a wedge.

    Each lane polygon ends square to its own last (first) segment; where the path turns at the joint, the two caps open
    a wedge on the outside of the turn (and the junction shape, cut obliquely by netconvert, need not cover it). The
    joint is the convex hull of the two lanes' half-width discs about the joint, sampled between the caps' directions:
    exactly the part of the road (the points within half a lane width of the centreline) that neither cap reaches.
    """
    joints = []
    for edge in net.getEdges(withInternal=True):
        for lane in edge.getLanes():
            if not _drivable(lane) or len(lane.getShape()) < 2 or (near is not None and not near(lane.getShape())):
                continue
            nexts = {}
            for c in lane.getOutgoing():
                via = c.getViaLaneID()
                target = net.getLane(via) if via else c.getToLane()
                if edge.getFunction() == "internal":
                    target = c.getToLane()
                if _drivable(target) and len(target.getShape()) >= 2:
                    nexts[target.getID()] = target
            for target in nexts.values():
                ring = _joint_ring(np.asarray(lane.getShape(), dtype=np.float64)[:, :2], lane.getWidth(),
                                   np.asarray(target.getShape(), dtype=np.float64)[:, :2], target.getWidth())
                if ring is not None:
                    joints.append((f"joint:{lane.getID()}>{target.getID()}", ring))
    return joints


def _direction(p: np.ndarray, end: bool) -> np.ndarray | None:
    """Unit direction of a polyline's last (``end``) or first segment of non-zero length; None if it has none."""
    steps = np.diff(p, axis=0)
    lengths = np.hypot(steps[:, 0], steps[:, 1])
    moving = np.flatnonzero(lengths > 0)
    if len(moving) == 0:
        return None
    k = moving[-1] if end else moving[0]
    return steps[k] / lengths[k]


def _joint_ring(a: np.ndarray, width_a: float, b: np.ndarray, width_b: float) -> np.ndarray | None:
    """The joint between the end of centreline ``a`` and the start of ``b`` (see :func:`_joints`), or None if no wedge."""
    da, db = _direction(a, end=True), _direction(b, end=False)
    if da is None or db is None:
        return None
    pa, pb = a[-1], b[0]
    turn = float(np.arctan2(da[0] * db[1] - da[1] * db[0], da @ db))  # signed, (-pi, pi]
    if abs(turn) < JOINT_MIN_TURN and np.hypot(*(pb - pa)) < 1e-3:
        return None
    heading = np.arctan2(da[1], da[0]) + np.linspace(0.0, turn, int(np.ceil(abs(turn) / JOINT_STEP)) + 1)
    normal = np.stack([-np.sin(heading), np.cos(heading)], axis=1)
    points = np.concatenate([pa + side * normal * w / 2 for side in (1.0, -1.0) for w in (width_a, width_b)]
                            + [pb + side * normal * width_b / 2 for side in (1.0, -1.0)])
    return _convex_hull(points)


def _convex_hull(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull ``(K, 2)`` of ``points`` ``(N, 2)`` (scipy's Qhull; 2-D hulls come anticlockwise)."""
    pts = np.unique(np.round(points, 9), axis=0)
    if len(pts) < 3:
        return pts
    try:
        return pts[ConvexHull(pts).vertices]
    except QhullError:  # all points on one line: no area to add
        return pts[[0, -1]]
