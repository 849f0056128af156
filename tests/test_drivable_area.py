"""The drivable area has no gaps between edges, junctions and the lanes through them, and SUMO's own driver (the
expert) stays on it and drives comfortably: on the curved roundabout and on a real network (Ingolstadt, from the
eclipse-sumo wheel)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from simbench.geometry import box_corners, polyline_poses
from simbench.metrics.comfort import V2_2_WINDOWS, comfort_checks
from simbench.policy import make_policy
from simbench.scene.builder import lane_polygon
from simbench.scene.polygon_index import PolygonIndex
from simbench.scene.record import AreaKind, Areas, Ragged
from simbench.sim import sumo_build
from simbench.sim.episode import run_episode
from simbench.sim.episode_scoring import episode_metrics
from simbench.sim.scenario import load_spec
from simbench.sim.sumo_build import build
from simbench.sim.sumo_map import _areas, _drivable, _joint_ring, _swept_pieces, extract_map, load_net
from simbench.states import PACIFICA, rear_axle_to_center
from simbench.states import StateIndex as S

ROUNDABOUT = Path(__file__).parents[1] / "scenarios" / "families" / "roundabout.yaml"
REAL_INGOLSTADT = Path(__file__).parents[1] / "scenarios" / "real" / "families" / "real_ingolstadt.yaml"


def tube_points(net, fraction: float = 0.99) -> np.ndarray:
    """Points within ``fraction`` of half a lane width of every drivable lane's centreline ``(N, 2)``: the road.

    Near a joint the smaller of the two widths counts (where a lane widens, the border between is a matter of taste);
    at a lane end with no drivable neighbour only the lane's own side; U-turns (more than 135 degrees) are left out,
    whose inner side, tighter than half a lane, no car reaches.
    """
    points = []
    for edge in net.getEdges(withInternal=True):
        for lane in edge.getLanes():
            ins = [x for x in lane.getIncoming() if _drivable(x)]
            outs = [c.getToLane() for c in lane.getOutgoing() if _drivable(c.getToLane())]
            internal = edge.getFunction() == "internal"
            if not _drivable(lane) or (internal and not (ins and outs)):  # SUMO lets every class use internal lanes
                continue
            p = np.asarray(lane.getShape(), dtype=np.float64)[:, :2]
            step = np.diff(p, axis=0)
            length = np.hypot(step[:, 0], step[:, 1])
            if length.sum() < 0.5:
                continue
            heading = np.unwrap(np.arctan2(step[length > 0, 1], step[length > 0, 0]))
            if internal and np.ptp(heading) > np.radians(135):
                continue
            s = np.concatenate([[0.0], np.cumsum(length)])
            q = np.linspace(0.0, s[-1], int(s[-1] / 0.5) + 2)
            centre = np.stack([np.interp(q, s, p[:, 0]), np.interp(q, s, p[:, 1])], axis=1)
            near_end = np.minimum(q, s[-1] - q) < 2.0
            radius = np.where(near_end, min([lane.getWidth()] + [x.getWidth() for x in ins + outs]), lane.getWidth())
            angle = np.linspace(0.0, 2 * np.pi, 16, endpoint=False)
            ring = np.stack([np.cos(angle), np.sin(angle)], axis=1)
            reach = fraction * radius[:, None, None, None] / 2 * np.array([1.0, 0.5])[None, :, None, None]  # border, half-way
            cand = centre[:, None, None] + reach * ring
            cand = cand.reshape(-1, 2)
            for at_start, has in ((True, ins), (False, outs)):
                if not has:
                    end, t = (p[0], step[length > 0][0]) if at_start else (p[-1], step[length > 0][-1])
                    along = (cand - end) @ (t / np.hypot(*t))
                    cand = cand[along > 1e-3] if at_start else cand[along < -1e-3]
            points.append(cand)
    return np.concatenate(points)


def uncovered(net, areas: Areas) -> np.ndarray:
    points = tube_points(net)
    return points[~PolygonIndex.build(areas.polygons).contains_any(points)]


def without(areas: Areas, prefix: str) -> Areas:
    """The drivable area without the polygons whose ids start with ``prefix`` ("joint:", "swept:")."""
    keep = np.array([k for k, name in enumerate(areas.ids) if not name.startswith(prefix)])
    return Areas(tuple(areas.ids[k] for k in keep), areas.kind[keep], areas.polygons.take(keep))


def without_joints(areas: Areas) -> Areas:
    """The drivable area as it was built before joints: edges, junction shapes and internal lanes."""
    return without(areas, "joint:")


def rear_axle_boxes(line: np.ndarray, step: float = 0.05, vehicle=PACIFICA) -> np.ndarray:
    """Corners ``(N, 4, 2)`` of ``vehicle`` with its rear axle every ``step`` m along ``line``, heading along the line
    as resampled every 0.5 m (central differences; SUMO's centimetre zigzags at joints give no heading): how NAVSIM's
    planners lay the ego on a path they resample."""
    seg = np.diff(line, axis=0)
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(seg[:, 0], seg[:, 1]))])
    coarse = np.linspace(0.0, arc[-1], int(np.ceil(arc[-1] / 0.5)) + 1)
    tangent = np.gradient(polyline_poses(line, coarse)[:, :2], axis=0)
    s = np.arange(0.0, arc[-1], step)
    heading = np.interp(s, coarse, np.unwrap(np.arctan2(tangent[:, 1], tangent[:, 0])))
    return boxes_at(polyline_poses(line, s)[:, :2], heading, vehicle)


def boxes_at(xy: np.ndarray, heading: np.ndarray, vehicle=PACIFICA) -> np.ndarray:
    """Corners ``(N, 4, 2)`` of ``vehicle`` with its rear axle at ``xy`` ``(N, 2)``, heading ``heading`` ``(N,)``."""
    center = rear_axle_to_center(np.column_stack([xy, heading]), vehicle)
    return box_corners(center[:, :2], heading, vehicle.length, vehicle.width)


def off_road_depth(polygons: Ragged, points: np.ndarray) -> float:
    """[m] how far the farthest of ``points`` off ``polygons`` lies from them (0: all on)."""
    off = points[~PolygonIndex.build(polygons).contains_any(points)]
    return max((polygons.distances(q, closed=True).min() for q in off), default=0.0)


@pytest.fixture(scope="module")
def roundabout(tmp_path_factory):
    return build(load_spec(ROUNDABOUT, seed=9000), ROUNDABOUT.parent, tmp_path_factory.mktemp("cache"))


@pytest.fixture(scope="module")
def coarse_roundabout(tmp_path_factory):
    """The roundabout with netconvert's own 5-point junction lanes, whose joints with the ring kink by several degrees."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(sumo_build, "JUNCTION_LANES", ())
        return build(load_spec(ROUNDABOUT, seed=9000), ROUNDABOUT.parent, tmp_path_factory.mktemp("cache"))


@pytest.fixture(scope="module")
def left_turn(tmp_path_factory):
    """real_ingolstadt-1002: its drawn route turns left at the traffic light gneJ21 (94 degrees through :gneJ21_5_1),
    among random-trip traffic (an ego alone there waits out a red arrow and then stalls in a lane change)."""
    return build(load_spec(REAL_INGOLSTADT, seed=1002), REAL_INGOLSTADT.parent, tmp_path_factory.mktemp("cache"))


def test_a_joint_closes_the_wedge_that_two_square_lane_ends_leave_on_the_outside_of_a_turn():
    a = np.array([[0.0, 0.0], [10.0, 0.0]])
    b = np.array([[10.0, 0.0], [10.0 + 10 * np.cos(0.3), 10 * np.sin(0.3)]])  # turns left by 0.3 rad at (10, 0)
    wedge = np.array([[10.3, -1.5]])  # 1.53 m from the joint, right of both caps: on the road, in neither lane
    lanes = PolygonIndex.build(Ragged.from_rows([lane_polygon(a, 3.2), lane_polygon(b, 3.2)]))
    assert not lanes.contains_any(wedge)[0]
    joint = _joint_ring(a, 3.2, b, 3.2)
    assert PolygonIndex.build(Ragged.from_rows([joint])).contains_any(wedge)[0]
    assert np.all(np.hypot(joint[:, 0] - 10.0, joint[:, 1]) <= 1.6 + 1e-9)
    assert _joint_ring(a, 3.2, np.array([[10.0, 0.0], [20.0, 0.0]]), 3.2) is None  # straight on: nothing to close


def left_turn_lane(radius: float, lead: float = 8.0) -> tuple[np.ndarray, np.ndarray]:
    """A lane's centreline ``(P, 2)`` (a straight ``lead``, a 90-degree left turn about (0, radius), a straight ``lead``)
    and a Pacifica's corners ``(N * 4, 2)`` with its rear axle every 5 cm along it at the exact tangent heading, those
    past the lane's ends left out (its neighbours hold them)."""
    theta = np.linspace(0.0, np.pi / 2, 40)
    line = np.concatenate([[[-lead, 0.0]], np.stack([radius * np.sin(theta), radius - radius * np.cos(theta)], 1),
                           [[radius, radius + lead]]])
    s = np.arange(-lead, np.pi / 2 * radius + lead, 0.05)
    phi = np.clip(s / radius, 0.0, np.pi / 2)
    x = np.where(s < 0, s, radius * np.sin(phi))
    y = np.where(s > np.pi / 2 * radius, radius + s - np.pi / 2 * radius, radius - radius * np.cos(phi))
    corners = boxes_at(np.column_stack([x, y]), phi).reshape(-1, 2)
    return line, corners[(corners[:, 0] > -lead) & (corners[:, 1] < radius + lead)]


@pytest.mark.parametrize("radius, width", [(10.0, 3.2), (5.0, 3.2), (10.0, 2.6), (5.0, 2.6)])
def test_a_curved_lane_s_swept_path_holds_a_car_steered_by_its_rear_axle_and_paves_only_outside_the_bend(radius, width):
    line, corners = left_turn_lane(radius)
    lane = lane_polygon(line, width)
    pieces = _swept_pieces(line)
    assert off_road_depth(Ragged.from_rows([lane]), corners) > 0.2  # its front swings out of the lane
    assert off_road_depth(Ragged.from_rows([lane] + pieces), corners) < 0.02  # (1 cm between two of the pieces' poses)
    # what the pieces add beyond the lane lies outside the bend (away from the turn's centre), or within 5 cm of the
    # lane inside it (2.6 m at 5 m: 0.15 m to spare a side, and the boxes at the steps' headings turn 1-2 degrees
    # further): no kerb inside the turn is paved
    t = np.linspace(0.0, 1.0, 50)[:, None, None]
    points = np.concatenate([(ring + t * (np.roll(ring, -1, axis=0) - ring)).reshape(-1, 2) for ring in pieces])
    points = points[(points[:, 0] > -8.0) & (points[:, 1] < radius + 8.0)]
    beyond = points[~PolygonIndex.build(Ragged.from_rows([lane])).contains_any(points)]
    inside = beyond[np.hypot(beyond[:, 0], beyond[:, 1] - radius) <= radius]
    assert len(beyond) > len(inside)
    assert off_road_depth(Ragged.from_rows([lane]), inside) < 0.05


def test_straight_barely_turning_and_reversing_lanes_get_no_swept_pieces():
    assert _swept_pieces(np.array([[0.0, 0.0], [50.0, 0.0], [100.0, 0.0]])) == []
    assert _swept_pieces(np.array([[0.0, 0.0], [50.0, 0.0], [100.0, 50.0 * np.tan(np.radians(1.0))]])) == []
    assert _swept_pieces(np.array([[0.0, 0.0], [0.0, 0.0]])) == []
    assert _swept_pieces(np.array([[0.0, 0.0], [10.0, 0.0], [5.0, 0.0]])) == []  # doubles back: nothing behind the car


def test_swept_pieces_are_roadblocks_of_the_curved_lanes(roundabout):
    areas = _areas(load_net(roundabout.net_file))
    swept = [k for k, name in enumerate(areas.ids) if name.startswith("swept:")]
    assert swept  # the ring's curved edges and the junction lanes' turns
    assert np.all(areas.kind[swept] == AreaKind.ROADBLOCK)  # never intersections: DDC's and LK's skips stay put


def test_a_car_steered_by_its_rear_axle_along_a_real_route_stays_on_the_road(tmp_path):
    """real_ingolstadt-1004's route centreline (from 2 m to its last 5 m), a Pacifica's rear axle on it: on the drivable
    area with the swept pieces (to 3 cm: a box between two of the pieces' poses bulges by about 1 cm), 0.5 m off it
    without them, where the route turns."""
    built = build(load_spec(REAL_INGOLSTADT, seed=1004), REAL_INGOLSTADT.parent, tmp_path)
    geometry = extract_map(load_net(built.net_file), tuple(built.spec.ego.route), built.spec.ego.lane).geometry
    line = np.asarray(geometry.centerline)
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(line, axis=0).T))])
    s = np.arange(0.0, arc[-1], 0.05)
    corners = rear_axle_boxes(line)[(s > 2.0) & (s < arc[-1] - PACIFICA.front - 1.0)].reshape(-1, 2)
    assert off_road_depth(geometry.areas.polygons, corners) < 0.03
    assert off_road_depth(without(geometry.areas, "swept:").polygons, corners) > 0.4


@pytest.mark.parametrize("which", ["roundabout", "coarse_roundabout"])
def test_the_drivable_area_of_the_curved_roundabout_covers_every_lane(which, request):
    net = load_net(request.getfixturevalue(which).net_file)
    assert len(uncovered(net, _areas(net))) == 0


def test_without_joints_the_coarse_roundabout_has_slivers_between_ring_and_junction_lanes(coarse_roundabout):
    net = load_net(coarse_roundabout.net_file)
    assert len(uncovered(net, without_joints(_areas(net)))) > 0


def test_the_drivable_area_of_a_real_network_covers_every_lane(left_turn):
    net = load_net(left_turn.net_file)
    areas = _areas(net)
    depth = [areas.polygons.distances(g, closed=True).min() for g in uncovered(net, areas)]
    assert max(depth, default=0.0) < 0.05  # [m] nothing deeper than 5 cm (round-off where lane widths change)


def test_the_expert_stays_on_the_curved_roundabout(roundabout):
    log = run_episode(roundabout, make_policy("expert"))
    assert episode_metrics(log).results["dac"].value[0] == 1.0
    assert log.ego_states[-1, S.Y] > 28.0  # it left to the north (the ring's outer edge is at 27.25 m)


def test_the_expert_turns_left_at_a_real_traffic_light_on_the_road_and_comfortably(left_turn):
    net = load_net(left_turn.net_file)
    route = left_turn.spec.ego.route
    turns = [c for a, b in zip(route, route[1:]) for ln in net.getEdge(a).getLanes() for c in ln.getOutgoing()
             if c.getToLane().getEdge().getID() == b and c.getDirection() == "l" and c.getTLSID()]
    assert turns, f"the drawn route {route} no longer turns left at a traffic light"
    log = run_episode(left_turn, make_policy("expert"))
    heading = np.unwrap(log.ego_states[:, S.HEADING])
    assert np.ptp(heading) > 1.3  # the left turn happened
    assert episode_metrics(log).results["dac"].value[0] == 1.0
    assert comfort_checks(log.ego_states[None], V2_2_WINDOWS, PACIFICA.rear_axle_to_center).all()
