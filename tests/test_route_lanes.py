"""The route's reference lanes: the straight connection through a junction, and a lane change the route needs made
gradually over the stretch of edges where it is gentlest, not as a sideways step through a junction."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

from simbench.sim.log_scenes import route_from_current_lane
from simbench.sim.route_lanes import (
    LANE_CHANGE_COST,
    LANE_CHANGE_TIME,
    SHIFT_TOLERANCE,
    change_cost,
    driver_lanes,
    lane_change_line,
    plan_route_lanes,
    shift_cost,
    smootherstep,
    stretches,
)
from simbench.sim.sumo_build import sumo_home
from simbench.sim.sumo_map import extract_map, load_net

LANE = 3.2  # [m] netconvert's default lane width
SPEED = 13.89  # [m/s]

NODES = {"A": (0, 0), "B": (100, 0), "C": (112, 0), "D": (182, 0), "E": (282, 0), "F": (182, -100)}
EDGES = [("in", "A", "B", 2), ("wide", "B", "C", 3), ("mid", "C", "D", 3), ("out", "D", "E", 3), ("right", "D", "F", 1)]
#: "in" widens to "wide" by a lane on the right (SUMO lays lanes out to the right of an edge's line, lane 0 rightmost),
#: and its lane 0 connects both straight on (to 1) and 3.2 m sideways (to 0); only "mid"'s lane 0 turns right. SUMO's
#: own chain (the connection into a lane from which the route needs no change) takes the sideways connection.
CONNECTIONS = [("in", 0, "wide", 0), ("in", 0, "wide", 1), ("in", 1, "wide", 2)] + [
    ("wide", i, "mid", i) for i in range(3)] + [("mid", 0, "right", 0), ("mid", 1, "out", 1), ("mid", 2, "out", 2)]


@pytest.fixture(scope="module")
def widening_net(tmp_path_factory):
    folder = tmp_path_factory.mktemp("widening")
    (folder / "n.nod.xml").write_text("<nodes>\n" + "".join(
        f'  <node id="{n}" x="{x}" y="{y}" type="priority"/>\n' for n, (x, y) in NODES.items()) + "</nodes>\n")
    (folder / "e.edg.xml").write_text("<edges>\n" + "".join(
        f'  <edge id="{e}" from="{a}" to="{b}" numLanes="{k}" speed="{SPEED}"/>\n' for e, a, b, k in EDGES) + "</edges>\n")
    (folder / "c.con.xml").write_text("<connections>\n" + "".join(
        f'  <connection from="{a}" fromLane="{i}" to="{b}" toLane="{j}"/>\n' for a, i, b, j in CONNECTIONS)
        + "</connections>\n")
    out = folder / "net.net.xml"
    subprocess.run([str(sumo_home() / "bin" / "netconvert"), "-n", str(folder / "n.nod.xml"), "-e", str(folder / "e.edg.xml"),
                    "-x", str(folder / "c.con.xml"), "-o", str(out), "--no-turnarounds", "true"],
                   check=True, capture_output=True)
    return load_net(out)


def sideways_slope(line: np.ndarray, x0: float, x1: float) -> float:
    """The steepest |dy/dx| of ``line`` between x0 and x1 (the test road runs along +x)."""
    step = np.diff(line, axis=0)
    mid = (line[:-1, 0] + line[1:, 0]) / 2
    keep = (mid > x0) & (mid < x1) & (step[:, 0] > 1e-6)
    return float(np.max(np.abs(step[keep, 1] / step[keep, 0])))


def lane_ids(path) -> list[str]:
    return [lane.getID() for lane in path.lanes]


def test_a_needed_lane_change_is_gradual_over_the_lanes_that_run_on_not_a_step_through_the_junction(widening_net):
    legs = plan_route_lanes(widening_net, ("in", "wide", "mid", "right"), 0, 5.0, lambda ln: True)
    # "wide" continues into "mid" lane for lane: one stretch, over which the change is made
    assert [(lane_ids(leg.entry), lane_ids(leg.exit)) for leg in legs] == [
        (["in_0"], ["in_0"]), (["wide_1", "mid_1"], ["wide_0", "mid_0"]), (["right_0"], ["right_0"])]
    geometry = extract_map(widening_net, ("in", "wide", "mid", "right"), 0, 5.0).geometry
    ids = [geometry.lanes.ids[i] for i in geometry.route]
    assert [i for i in ids if not i.startswith(":")] == ["in_0", "wide_1", "wide_0", "mid_1", "mid_0", "right_0"]
    line = geometry.centerline
    y_lane1 = widening_net.getLane("mid_1").getShape()[0][1]
    y_lane0 = widening_net.getLane("mid_0").getShape()[0][1]
    assert abs(y_lane0 - y_lane1) == pytest.approx(LANE, abs=0.01)
    # straight through the widening junction; then one lane over "wide" and "mid" (75 m, of which the change takes
    # 4 s at 13.9 m/s = 56 m): the quintic's steepest slope is 15/8 of the mean, 0.11, where a step through the
    # junction would be 0.3 or more
    wide_start = widening_net.getLane("wide_1").getShape()[0][0]
    assert sideways_slope(line, 0.0, wide_start) < 1e-6
    length = LANE_CHANGE_TIME * SPEED
    mid_end = widening_net.getLane("mid_0").getShape()[-1][0]
    assert sideways_slope(line, wide_start, mid_end) == pytest.approx(15 / 8 * LANE / length, rel=0.05)
    assert sideways_slope(line, wide_start + length + 0.5, mid_end) < 1e-6  # done 56 m after it began
    at_end = line[np.argmin(np.abs(line[:, 0] - mid_end))]
    assert at_end[1] == pytest.approx(y_lane0, abs=1e-6)  # in lane 0 before the turn


def test_a_change_on_the_first_edge_starts_at_the_ego_and_fits_in_the_edge(widening_net):
    legs = plan_route_lanes(widening_net, ("mid", "right"), 1, 30.0, lambda ln: True)
    assert (lane_ids(legs[0].entry), lane_ids(legs[0].exit)) == (["mid_1"], ["mid_0"])
    line = extract_map(widening_net, ("mid", "right"), 1, 30.0).geometry.centerline
    y1, y2 = widening_net.getLane("mid_1").getShape()[0][1], widening_net.getLane("mid_0").getShape()[0][1]
    x0 = widening_net.getLane("mid_1").getShape()[0][0]
    on_mid = line[line[:, 0] <= widening_net.getLane("mid_1").getShape()[-1][0] + 1e-9]
    assert np.all(np.abs(on_mid[on_mid[:, 0] <= x0 + 30.0, 1] - y1) < 1e-9)  # no change behind the ego
    assert on_mid[-1, 1] == pytest.approx(y2, abs=1e-9)  # in lane 0 by the edge's end, 40 m later


def test_a_route_needing_no_change_keeps_the_lanes_own_chain(widening_net):
    geometry = extract_map(widening_net, ("in", "wide", "mid", "out"), 1).geometry  # in_1 -> wide_2 -> ...
    assert geometry.lanes.chain_centerline(geometry.route).tolist() == geometry.centerline.tolist()
    assert [geometry.lanes.ids[i] for i in geometry.route if not geometry.lanes.ids[i].startswith(":")] == [
        "in_1", "wide_2", "mid_2", "out_2"]
    assert stretches(widening_net, [list(widening_net.getEdge(e).getLanes()) for e in ("in", "wide", "mid", "out")]) == [
        (0, 1), (1, 3), (3, 4)]  # "in" has two lanes; "wide" runs on into "mid" lane for lane; "mid"'s lane 0 turns


def test_no_connection_onto_the_next_edge_is_an_error_naming_both(widening_net):
    with pytest.raises(ValueError, match="no connection from edge 'in' to 'mid'"):
        plan_route_lanes(widening_net, ("in", "mid"), 0, 0.0, lambda ln: True)


def test_a_lane_change_line_blends_with_zero_slope_at_both_ends():
    entry = np.array([[0.0, 0.0], [100.0, 0.0]])
    exit_ = np.array([[0.0, 3.0], [100.0, 3.0]])
    line = lane_change_line(entry, exit_, 20.0, 50.0)
    assert line[0].tolist() == [0.0, 0.0] and line[-1].tolist() == [100.0, 3.0]
    blend = line[(line[:, 0] >= 20.0) & (line[:, 0] <= 70.0)]
    assert np.allclose(blend[:, 1], 3.0 * smootherstep((blend[:, 0] - 20.0) / 50.0))
    assert np.all(np.diff(line[:, 0]) > 0)  # no point doubles back
    slope = np.diff(line[:, 1]) / np.diff(line[:, 0])
    assert abs(slope[0]) < 1e-9 and abs(slope[-1]) < 1e-9 and np.max(slope) == pytest.approx(15 / 8 * 3.0 / 50.0, rel=0.01)


def test_routes_of_the_shipped_networks_chain_through_connections_that_exist():
    net = load_net(Path(__file__).parents[1] / "scenarios" / "maps" / "koenigs_wusterhausen.net.xml.gz")
    edge = next(e for e in net.getEdges() if not e.getFunction() and e.allows("passenger") and e.getOutgoing())
    nxt = next(iter(edge.getOutgoing()))
    legs = plan_route_lanes(net, (edge.getID(), nxt.getID()), 0, 0.0, lambda ln: ln.allows("passenger"))
    for path in ("entry", "exit"):
        assert [ln.getEdge() for leg in legs for ln in getattr(leg, path).lanes] == [edge, nxt]


def test_a_scene_cut_during_the_change_keeps_the_blended_reference(widening_net):
    geometry = extract_map(widening_net, ("in", "wide", "mid", "right"), 0, 5.0).geometry
    x, y = widening_net.getLane("mid_1").getShape()[0]
    assert route_from_current_lane(geometry, np.array([x + 2.0, y, 0.0])) is geometry  # still on the lane it left


def test_sumo_s_own_driver_is_expected_on_the_sideways_connection_the_reference_avoids(widening_net):
    lanes = [i for i in driver_lanes(widening_net, ("in", "wide", "mid", "right"), 0, lambda ln: True) if not i.startswith(":")]
    assert lanes == ["in_0", "wide_0", "mid_0", "right_0"]  # into the lane the turn needs, 3.2 m over the junction
    m = extract_map(widening_net, ("in", "wide", "mid", "right"), 0, 5.0)
    assert m.driver_centerline.shape != m.geometry.centerline.shape or not np.allclose(m.driver_centerline,
                                                                                        m.geometry.centerline)


def test_a_shift_within_the_tolerance_is_free_and_a_change_costs_per_lane(widening_net):
    assert shift_cost(SHIFT_TOLERANCE, 2.0) == 0.0  # lanes of different widths meeting a few dm apart
    assert shift_cost(SHIFT_TOLERANCE + 1.0, 10.0) == pytest.approx(0.01)
    assert shift_cost(SHIFT_TOLERANCE + 1.0, 0.0) == pytest.approx(1.0)  # a step still has a finite cost
    mid = [widening_net.getLane(f"mid_{i}") for i in range(3)]
    assert change_cost(mid[1], mid[1], 60.0) == 0.0
    one, two = change_cost(mid[0], mid[1], 1000.0), change_cost(mid[0], mid[2], 1000.0)
    # long enough for both blends at their ideal lengths: the per-lane costs dominate, twice for two lanes
    assert one == pytest.approx(LANE_CHANGE_COST + shift_cost(LANE, LANE_CHANGE_TIME * SPEED), rel=1e-3)
    assert two == pytest.approx(2 * LANE_CHANGE_COST + shift_cost(2 * LANE, 2 * LANE_CHANGE_TIME * SPEED), rel=1e-3)
    assert change_cost(mid[0], mid[1], 20.0) > one  # squeezed into 20 m


def test_a_scene_re_chained_from_another_lane_lists_each_edge_once_and_never_steps_back(widening_net):
    geometry = extract_map(widening_net, ("in", "wide", "mid", "right"), 0, 5.0).geometry
    x, y = widening_net.getLane("in_1").getShape()[0]
    again = route_from_current_lane(geometry, np.array([x + 50.0, y, 0.0]))  # on "in"'s other lane, off the route
    ids = [again.lanes.ids[i] for i in again.route]
    normal = [i for i in ids if not i.startswith(":")]
    assert normal[0] == "in_1" and len({i.rsplit("_", 1)[0] for i in normal}) == len(normal)  # an edge once
    along = again.centerline[again.centerline[:, 0] <= widening_net.getLane("mid_0").getShape()[-1][0]]
    assert np.all(np.diff(along[:, 0]) > 0)  # no zig-zag between the two lanes of the changing stretch


def test_every_lane_onto_the_next_route_edge_knows_the_turn(widening_net):
    turn_at = extract_map(widening_net, ("in", "wide", "mid", "right"), 0, 5.0).turn_at
    assert turn_at["mid_1"] == "r" and turn_at["mid_0"] == "r"  # the reference's lane, and SUMO's driver's
    assert turn_at["in_1"] == "s" and turn_at["wide_0"] == "s" and turn_at["wide_2"] == "s"
    assert "mid_2" not in turn_at  # no connection onto "right": the world's default, straight
