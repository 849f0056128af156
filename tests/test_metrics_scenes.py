"""Hand-built scenes, one or more per sub-metric and per at-fault case (NAVSIM PDMS v1.1 / EPDMS v2.2).

Expected values come from NAVSIM's scorer (``navsim/planning/simulation/planner/pdm_planner/scoring/pdm_scorer.py``
and its v2 ``pdm_scorer``: the metric definitions, and behaviours confirmed by running NAVSIM's own
scorer). Where a test needs an exact ego
motion, the metric functions run on hand-made state arrays (``EgoRollout.build``), bypassing the
LQR tracker, which smooths plans heavily.

Map used by most tests (``straight_road``): eastbound lanes of 3.5 m, lane 0 centred on y = 0
(y in [-1.75, 1.75]), lane 1 on y = 3.5; the route and the reference centreline are lane 0. The ego is
the Pacifica box 5.176 x 2.297 m; from the rear axle the front bumper is 4.049 m ahead, the rear
bumper 1.127 m behind, and the box centre 1.461 m ahead. Agents default to 4.5 x 1.9 m boxes.
"""

from __future__ import annotations

import numpy as np
import pytest

from simbench.metrics import METRICS, comfort, extended_comfort, history_comfort
from simbench.metrics.collision import no_at_fault_collision
from simbench.metrics.comfort import V1_1_WINDOWS, V2_2_WINDOWS, comfort_checks
from simbench.metrics.lane import lane_keeping
from simbench.metrics.map_compliance import (
    drivable_area_compliance,
    driving_direction_compliance,
    traffic_light_compliance,
)
from simbench.metrics.rollout import EgoRollout
from simbench.metrics.ttc import time_to_collision
from simbench.presets import NAVSIM_V1_1, NAVSIM_V2_2, PRESETS
from simbench.scene.builder import (
    agent,
    constant_speed_plan,
    make_scene,
    straight_road,
    with_area,
)
from simbench.scene.index import SceneIndex
from simbench.scene.record import AgentType, AreaKind, EgoHistory, Ragged, RedLights
from simbench.scoring import score_trajectories
from simbench.states import PACIFICA, STATE_SIZE
from simbench.states import StateIndex as S
from simbench.trajectory import NUM_STATES, Trajectory

T = NUM_STATES  # 41 states, 0 ... 4 s
DT = 0.1
TIME = np.arange(T) * DT
REAR_TO_CENTER = PACIFICA.rear_axle_to_center  # 1.461 m
HALF_WIDTH = PACIFICA.width / 2  # 1.1485 m
FRONT = PACIFICA.front  # 4.049 m
PRESET_NAMES = tuple(PRESETS)  # ("navsim-v1.1", "navsim-v2.2")


# ---------------------------------------------------------------------------------------------
# Tiny builders
# ---------------------------------------------------------------------------------------------


def states(x, y=0.0, heading=0.0, speed=0.0, accel=0.0, yaw_rate=0.0) -> np.ndarray:
    """One hand-made rollout ``(1, T, 11)``: rear axle at (x[t], y[t]), world frame; scalars broadcast."""
    out = np.zeros((1, T, STATE_SIZE))
    out[0, :, S.X] = x
    out[0, :, S.Y] = y
    out[0, :, S.HEADING] = heading
    out[0, :, S.VELOCITY_X] = speed
    out[0, :, S.ACCELERATION_X] = accel
    out[0, :, S.ANGULAR_VELOCITY] = yaw_rate
    return out


def cruise(speed: float, x0: float = 0.0, y: float = 0.0) -> np.ndarray:
    """Constant speed along +x: ``(1, T, 11)``."""
    return states(x0 + speed * TIME, y, 0.0, speed)


def braking(speed: float, decel: float, x0: float = 0.0) -> np.ndarray:
    """Constant deceleration along +x to a stop, then standing: ``(1, T, 11)``."""
    tt = np.minimum(TIME, speed / decel)
    moving = TIME < speed / decel
    return states(
        x0 + speed * tt - 0.5 * decel * tt**2, 0.0, 0.0, np.maximum(speed - decel * TIME, 0.0), np.where(moving, -decel, 0.0)
    )


def rollout(scene, *rows: np.ndarray) -> tuple[EgoRollout, SceneIndex]:
    """The rollout of hand-made state rows ``(1, T, 11)`` each, stacked into ``(G, T, 11)``."""
    index = SceneIndex.build(scene)
    return EgoRollout.build(np.concatenate(rows), index), index


def box(x0: float, x1: float, y0: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


def nc(scene, *rows, drop_initial_overlaps: bool = False):
    r, index = rollout(scene, *rows)
    return no_at_fault_collision(r, index, drop_initial_overlaps)


ROAD = straight_road(lanes=2)


# ---------------------------------------------------------------------------------------------
# NC: no at-fault collision
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("ego_y", [0.0, 1.75], ids=["within_lane", "straddling_lanes"])
def test_nc_rear_ended_by_faster_car_is_not_at_fault(ego_y):
    # Ego at 5 m/s; a car 10 m behind at 10 m/s closes the gap at ~1.32 s (ACTIVE_REAR: its centre is
    # > 150 deg from the ego heading), then drives through the ego box: excused once, never counted
    # again. A rear contact is not at fault even while the ego straddles two lanes.
    scene = make_scene(ROAD, ego_y=ego_y, ego_speed=5.0, agents=[agent("fast", x=-10.0, y=ego_y, speed=10.0)])
    r, index = rollout(scene, cruise(5.0, y=ego_y))
    assert r.multiple_lanes[0].tolist() == [ego_y == 1.75] * T
    assert index.overlaps(r.center[..., :2], r.center[..., 2], np.arange(T))[0].size > 0  # there is contact
    for preset in (NAVSIM_V1_1, NAVSIM_V2_2):
        result = METRICS["nc"](r, index, preset)
        assert result.value.tolist() == [1.0]
        assert result.first_step.tolist() == [-1]
        # NAVSIM quirk: TTC does not share NC's ignore list and sees the car as "ahead" of the
        # current rear axle by frame t + delta, so TTC = 0 although NC = 1.
        assert METRICS["ttc"](r, index, preset).value.tolist() == [0.0]


@pytest.mark.parametrize("lead_speed", [0.0, 2.0], ids=["stopped_track", "slow_active_front"])
def test_nc_ego_front_hits_car_ahead_is_at_fault(lead_speed):
    # Ego at 10 m/s; car centred 30 m ahead (rear at 27.75 m): the ego front reaches it at 2.37 s
    # (stopped car) -> STOPPED_TRACK; a slow car ahead is hit by the front edge -> ACTIVE_FRONT.
    scene = make_scene(ROAD, ego_speed=10.0, agents=[agent("lead", x=30.0, speed=lead_speed)])
    result = nc(scene, cruise(10.0))
    assert result.value.tolist() == [0.0]
    contact = FRONT + 10.0 * TIME >= 27.75 + lead_speed * TIME  # front bumper past the car's rear
    assert result.first_step.tolist() == [int(np.argmax(contact))]


@pytest.mark.parametrize(
    "kind, expected",
    [(AgentType.VEHICLE, 0.0), (AgentType.PEDESTRIAN, 0.0), (AgentType.BICYCLE, 0.0), (AgentType.STATIC, 0.5)],
)
def test_nc_at_fault_value_depends_on_agent_type(kind, expected):
    # At-fault hit on a vehicle / pedestrian / bicycle -> 0; on a static object -> 0.5.
    scene = make_scene(ROAD, ego_speed=10.0, agents=[agent("obj", x=30.0, kind=kind, length=1.0, width=1.0)])
    assert nc(scene, cruise(10.0)).value.tolist() == [expected]


def test_nc_takes_minimum_over_events():
    # A static object (0.5) and then a stopped car (0) in the same proposal: NC = 0.
    scene = make_scene(
        ROAD,
        ego_speed=10.0,
        agents=[agent("cone", x=15.0, kind=AgentType.STATIC, length=0.5, width=0.5), agent("car", x=35.0)],
    )
    assert nc(scene, cruise(10.0)).value.tolist() == [0.0]


def _side_swipe_scene(ego_y: float, ego_speed: float = 5.0, kind: AgentType = AgentType.VEHICLE):
    """A car alongside the ego box centre, same x-speed, drifting towards the ego at 0.5 m/s.

    Its lower edge reaches the ego's left side at t = 1.0 s; the contact is neither behind, nor on
    the ego's front edge: ACTIVE_LATERAL.
    """
    y0 = ego_y + HALF_WIDTH + 0.95 + 0.5
    scene = make_scene(
        ROAD, ego_y=ego_y, ego_speed=ego_speed, agents=[agent("side", x=REAR_TO_CENTER, y=y0, speed=ego_speed, kind=kind)]
    )
    scene.agents.center[:, 0, 1] = y0 - 0.5 * np.arange(scene.agents.num_frames) * DT
    return scene


@pytest.mark.parametrize(
    "ego_y, multiple_lanes, expected",
    [(0.0, False, 1.0), (1.75, True, 0.0)],
    ids=["within_one_lane_not_at_fault", "straddling_two_lanes_at_fault"],
)
def test_nc_lateral_contact_at_fault_only_when_straddling_lanes(ego_y, multiple_lanes, expected):
    scene = _side_swipe_scene(ego_y)
    r, index = rollout(scene, cruise(5.0, y=ego_y))
    assert r.multiple_lanes[0].tolist() == [multiple_lanes] * T
    assert not r.non_drivable.any()
    result = no_at_fault_collision(r, index)
    assert result.value.tolist() == [expected]
    if expected == 0.0:
        assert result.first_step[0] in (9, 10, 11)  # contact at t = 1.0 s


def test_nc_moving_static_object_counts_as_stopped_track():
    # The excused side-swipe of the previous test, by an object of type STATIC: a static object is
    # always a "stopped track" (whatever its speed), so the contact is at fault: NC 0.5.
    scene = _side_swipe_scene(0.0, kind=AgentType.STATIC)
    result = nc(scene, cruise(5.0))
    assert result.value.tolist() == [0.5]
    assert result.first_step[0] in (9, 10, 11)


@pytest.mark.parametrize(
    "ego_speed, expected", [(0.0, 1.0), (0.05, 1.0), (0.5, 0.0)], ids=["stopped", "at_threshold", "creeping"]
)
def test_nc_stopped_ego_hit_from_side_is_not_at_fault(ego_speed, expected):
    # Ego straddling lanes 0 and 1 (y = 1.75); a car comes down from the left at 3 m/s (heading -pi/2)
    # and hits the ego's side at ~0.95 s. At ego speed <= 0.05 m/s every hit is STOPPED_EGO, even when
    # straddling; creeping at 0.5 m/s makes it an at-fault lateral contact.
    scene = make_scene(
        ROAD, ego_y=1.75, ego_speed=ego_speed, agents=[agent("cross", x=REAR_TO_CENTER, y=8.0, heading=-np.pi / 2, speed=3.0)]
    )
    r, index = rollout(scene, states(ego_speed * TIME, 1.75, 0.0, ego_speed))
    assert r.multiple_lanes[0].all()
    assert no_at_fault_collision(r, index).value.tolist() == [expected]


@pytest.mark.parametrize("frames, expected", [(None, 1.0), ((25, 51), 0.0)], ids=["excused_first", "never_excused"])
def test_nc_ignore_list_excused_agent_is_never_counted_later(frames, expected):
    # The faster car of the rear-end test drives through the ego box: ACTIVE_REAR at ~1.3 s, then
    # (once its centre is past the rear axle) lateral, then on the ego's front edge from ~2.36 s
    # (ACTIVE_FRONT, at fault). Seen from the start, it is excused at the first contact and never
    # counted again (NC 1). The same car appearing only at frame 25 (t = 2.5 s, already on the front
    # edge) is at fault (NC 0): only the ignore list saves the first case.
    scene = make_scene(ROAD, ego_speed=5.0, agents=[agent("fast", x=-10.0, speed=10.0, frames=frames)])
    result = nc(scene, cruise(5.0))
    assert result.value.tolist() == [expected]
    assert result.first_step.tolist() == ([-1] if expected == 1.0 else [25])


def test_nc_ignore_list_is_per_proposal():
    # One batch, one car: row 0 is rear-ended by it (excused, NC 1); row 1 comes from further back at
    # 15 m/s and runs its front into the car's rear at ~1.6 s (ACTIVE_FRONT, NC 0). Excusing the car
    # for one proposal must not excuse it for another, in either order.
    scene = make_scene(ROAD, ego_speed=5.0, agents=[agent("fast", x=-10.0, speed=10.0)])
    assert nc(scene, cruise(5.0), cruise(15.0, x0=-25.0)).value.tolist() == [1.0, 0.0]
    assert nc(scene, cruise(15.0, x0=-25.0), cruise(5.0)).value.tolist() == [0.0, 1.0]


@pytest.mark.parametrize("preset, expected", [(NAVSIM_V1_1, 0.0), (NAVSIM_V2_2, 1.0)], ids=["v1.1", "v2.2"])
def test_nc_overlap_at_t0_with_parked_car(preset, expected):
    # NAVSIM quirk: a parked car already overlapping the moving ego's front at t = 0 is an
    # at-fault STOPPED_TRACK collision in v1.1; v2.2's log replay drops that track from every frame.
    scene = make_scene(ROAD, ego_speed=5.0, agents=[agent("parked", x=FRONT + 2.0)])
    r, index = rollout(scene, cruise(5.0))
    assert METRICS["nc"](r, index, preset).value.tolist() == [expected]


# ---------------------------------------------------------------------------------------------
# DAC: drivable-area compliance (sections 5, 6.2)
# ---------------------------------------------------------------------------------------------


def test_dac_one_corner_off_the_road_fails():
    # Standing ego on lane 0; at state 20 only, it is rotated by 0.05 rad and moved to y = -0.6, so
    # that exactly its rear-right corner (y = -1.877) leaves the road (edge at y = -1.75).
    rows = states(np.zeros(T), np.zeros(T), np.zeros(T))
    rows[0, 20, S.Y], rows[0, 20, S.HEADING] = -0.6, 0.05
    r, _ = rollout(make_scene(ROAD), rows)
    assert int(np.sum(r.corners[0, 20, :, 1] <= -1.75)) == 1
    assert np.all(r.corners[0, np.arange(T) != 20, :, 1] > -1.75)
    result = drivable_area_compliance(r)
    assert result.value.tolist() == [0.0]
    assert result.first_step.tolist() == [20]
    assert r.non_drivable[0].nonzero()[0].tolist() == [20]


@pytest.mark.parametrize("kind", [AreaKind.INTERSECTION, AreaKind.CARPARK])
def test_dac_all_corners_on_junction_area_pass(kind):
    # The road ends at x = 0; beyond it only a 20 x 20 m junction (or car-park) polygon is drivable.
    # The ego box, rotated by 0.3 rad, lies entirely on that polygon and on no road or lane.
    road = straight_road(length=50.0, lanes=1)
    junction = with_area(road, box(0.0, 20.0, -10.0, 10.0), kind=kind)
    row = states(np.full(T, 8.0), 0.0, 0.3, 5.0)
    r, _ = rollout(make_scene(junction), row)
    assert np.all(r.corners[0, :, :, 0] > 0.0)  # no corner on the road
    assert drivable_area_compliance(r).value.tolist() == [1.0]
    r_without, _ = rollout(make_scene(road), row)
    assert drivable_area_compliance(r_without).value.tolist() == [0.0]


def test_dac_box_across_road_and_junction_seam_passes():
    # Each corner only has to lie in *some* drivable polygon: rear corners on the road, front corners
    # on the junction.
    junction = with_area(straight_road(length=50.0, lanes=1), box(0.0, 20.0, -10.0, 10.0))
    r, _ = rollout(make_scene(junction), states(np.full(T, -1.0)))
    assert np.all(r.corners[0, :, 1:3, 0] < 0.0) and np.all(r.corners[0, :, [0, 3], 0] > 0.0)
    assert drivable_area_compliance(r).value.tolist() == [1.0]


@pytest.mark.parametrize(
    "nudge, expected", [(0.0, 0.0), (1e-9, 1.0), (-1e-9, 0.0)], ids=["on_edge", "just_inside", "just_outside"]
)
def test_dac_corner_exactly_on_road_edge_counts_as_outside(nudge, expected):
    # The right corners are placed on the road edge y = -1.75 (exactly, in floating point), or 1 nm
    # inside or outside it.
    r, _ = rollout(make_scene(ROAD), states(np.zeros(T), -1.75 + HALF_WIDTH + nudge))
    right = r.corners[0, :, 2:4, 1]  # RR and FR
    assert np.all(np.sign(right + 1.75) == np.sign(nudge))
    assert np.all(r.corners[0, :, [0, 1], 1] < 1.75)
    assert drivable_area_compliance(r).value.tolist() == [expected]


# ---------------------------------------------------------------------------------------------
# DDC: driving-direction compliance
# ---------------------------------------------------------------------------------------------

TWO_WAY = straight_road(lanes=1, oncoming_lanes=1)  # east_0 (route) at y = 0, west_0 at y = 3.5


def _westward(distance: float, y: float, x0: float = 10.0) -> np.ndarray:
    """Driving west (against the route) ``distance`` metres within the first 1 s, then standing."""
    tt = np.minimum(TIME, 1.0)
    speed = np.where(TIME < 1.0, distance / 1.0, 0.0)
    return states(x0 - distance * tt, y, np.pi, speed)


@pytest.mark.parametrize("distance, expected", [(1.5, 1.0), (3.0, 0.5), (5.9, 0.5), (7.0, 0.0)])
def test_ddc_against_route_in_off_route_lane(distance, expected):
    r, _ = rollout(make_scene(TWO_WAY), _westward(distance, 3.5))
    assert r.oncoming[0].all()
    for preset in (NAVSIM_V1_1, NAVSIM_V2_2):
        assert driving_direction_compliance(r, preset.ddc_skip_intersections).value.tolist() == [expected]


@pytest.mark.parametrize("distance", [3.0, 7.0])
def test_ddc_same_motion_in_route_lane_passes(distance):
    r, _ = rollout(make_scene(TWO_WAY), _westward(distance, 0.0))
    assert not r.oncoming[0].any()
    assert driving_direction_compliance(r, False).value.tolist() == [1.0]


@pytest.mark.parametrize("preset, expected", [(NAVSIM_V1_1, 0.0), (NAVSIM_V2_2, 1.0)], ids=["v1.1", "v2.2"])
def test_ddc_v22_skips_steps_inside_intersection(preset, expected):
    # The same 7 m against the route, but on an intersection polygon covering the off-route lane.
    junction = with_area(TWO_WAY, box(-20.0, 20.0, 1.75, 5.25))
    r, index = rollout(make_scene(junction), _westward(7.0, 3.5))
    assert r.oncoming[0].all() and r.center_in_intersection[0].all()
    assert METRICS["ddc"](r, index, preset).value.tolist() == [expected]


@pytest.mark.parametrize("speed, expected", [(1.5, 1.0), (1.9, 0.5)])
def test_ddc_window_sums_eleven_samples(speed, expected):
    # Steady driving against the route for 4 s (6 m or more in total). The window sums the centre's
    # displacement over 11 samples (t-1.0 s ... t): 1.5 m/s gives 1.65 m (< 2 m), 1.9 m/s 2.09 m.
    r, _ = rollout(make_scene(TWO_WAY), states(20.0 - speed * TIME, 3.5, np.pi, speed))
    assert r.oncoming[0].all()
    assert driving_direction_compliance(r, False).value.tolist() == [expected]


# ---------------------------------------------------------------------------------------------
# TLC: traffic-light compliance
# ---------------------------------------------------------------------------------------------

RED_POLYGON = box(20.0, 25.0, -1.75, 1.75)  # in lane 0; the 10 m/s ego covers it at t ~ 1.6 ... 2.6 s


def _red_light_scene(active_frames: slice | None, ego_x: float = 0.0):
    active = np.zeros((51, 1), bool)
    if active_frames is not None:
        active[active_frames] = True
    lights = RedLights(("tl_0",), Ragged.from_rows([RED_POLYGON]), active)
    return make_scene(ROAD, ego_x=ego_x, ego_speed=10.0, red_lights=lights)


@pytest.mark.parametrize(
    "active_frames, expected",
    [(slice(None), 0.0), (slice(20, 26), 0.0), (None, 1.0), (slice(0, 11), 1.0), (slice(30, 51), 1.0)],
    ids=["red_throughout", "red_while_touching", "never_red", "red_before_arrival", "red_after_leaving"],
)
def test_tlc_touching_red_light_fails(active_frames, expected):
    r, index = rollout(_red_light_scene(active_frames), cruise(10.0))
    result = traffic_light_compliance(r, index)
    assert result.value.tolist() == [expected]
    if expected == 0.0:
        assert result.first_step[0] == max(16, (active_frames.start or 0))  # front bumper reaches x = 20 at 1.595 s


@pytest.mark.parametrize("active_frames, several", [(slice(None), True), (slice(20, 26), True), (slice(18, 19), False),
                                                    (None, False)])
def test_red_light_hits_first_only_keeps_each_rows_first_hit(active_frames, several):
    # TLC asks only for each row's first red-light slot, which spares the exact tests after it: the rows it sets are
    # exactly the first set slot of the full answer, for rows that hit and rows that do not.
    index = SceneIndex.build(_red_light_scene(active_frames))
    speeds = (10.0, 7.0, 0.0, 12.5)
    r = EgoRollout.build(np.concatenate([states(speed * TIME, 0.0, 0.0, speed) for speed in speeds]), index)
    t = np.arange(T)
    full = index.red_light_hits(r.center[..., :2], r.center[..., 2], t)
    first = index.red_light_hits(r.center[..., :2], r.center[..., 2], t, first_only=True)
    assert (first.sum(axis=1) == full.any(axis=1)).all()
    assert np.array_equal(first.argmax(axis=1)[full.any(axis=1)], full.argmax(axis=1)[full.any(axis=1)])
    assert full.any() == (active_frames is not None) and not full[2].any()  # the standing ego never reaches the light
    if several:
        assert full.sum() > first.sum()  # rows touch the light over several slots: the later ones are skipped
    # TLC's own path, one compiled candidate filter then FCL: each row's first slot of the full answer, -1 without.
    slots = index.first_red_light_slots(r.center)
    assert np.array_equal(slots, np.where(full.any(axis=1), full.argmax(axis=1), -1))


def test_tlc_no_exemption_when_inside_at_t0():
    # Standing ego already on the red connector at t = 0.
    r, index = rollout(_red_light_scene(slice(None), ego_x=20.0), states(np.full(T, 20.0)))
    assert traffic_light_compliance(r, index).value.tolist() == [0.0]


def test_tlc_end_to_end_zeroes_epdms():
    scene = _red_light_scene(slice(None))
    scores = score_trajectories(scene, constant_speed_plan(10.0), "navsim-v2.2")
    assert scores.raw["tlc"].tolist() == [0.0]
    assert scores.score.tolist() == [0.0]
    green = score_trajectories(_red_light_scene(None), constant_speed_plan(10.0), "navsim-v2.2")
    assert green.raw["tlc"].tolist() == [1.0] and green.score[0] > 0.0


# ---------------------------------------------------------------------------------------------
# C (v1.1) and HC (v2.2): comfort (sections 6.7, 6.8)
# ---------------------------------------------------------------------------------------------

CHECKS = ("lon_accel", "lat_accel", "jerk", "lon_jerk", "yaw_accel", "yaw_rate")


def _jerky(kind: str) -> np.ndarray:
    k = np.arange(T)
    if kind == "alternating_accel":  # +6 / -6 m/s^2, switching every 1 s
        return states(0.0, 0.0, 0.0, 10.0, np.where((k // 10) % 2 == 0, 6.0, -6.0))
    if kind == "hard_braking":
        return states(0.0, 0.0, 0.0, 10.0, -5.0)
    if kind == "tight_turn":  # 1.2 rad/s
        return states(0.0, 0.0, 1.2 * TIME, 10.0)
    if kind == "heading_zigzag":  # +-0.05 rad every step
        return states(0.0, 0.0, np.where(k % 2 == 0, 0.05, -0.05), 10.0)
    raise AssertionError(kind)


@pytest.mark.parametrize(
    "kind, failing",
    [
        ("alternating_accel", "lon_accel"),
        ("hard_braking", "lon_accel"),
        ("tight_turn", "yaw_rate"),
        ("heading_zigzag", "yaw_accel"),
    ],
)
def test_comfort_v11_jerky_profile_fails(kind, failing):
    rows = _jerky(kind)
    checks = comfort_checks(rows, V1_1_WINDOWS, REAR_TO_CENTER)[0]
    assert not checks[CHECKS.index(failing)]
    assert comfort(rows, REAR_TO_CENTER).value.tolist() == [0.0]


def test_comfort_v11_smooth_profile_passes():
    smooth = np.concatenate([cruise(10.0), states(0.0, 0.0, 0.0, 10.0, 1.0), states(0.0, 0.0, 0.1 * TIME, 10.0)])
    assert comfort(smooth, REAR_TO_CENTER).value.tolist() == [1.0, 1.0, 1.0]


def test_comfort_v11_window_spans_all_states():
    # A 0.5 s braking pulse at -6 m/s^2: v1.1 smooths the accelerations with one window over all 41
    # states, so it passes C; the v2.2 windows (8 samples) see it and fail the acceleration check.
    pulse = states(0.0, 0.0, 0.0, 10.0, np.where((np.arange(T) >= 10) & (np.arange(T) < 15), -6.0, 0.0))
    assert comfort(pulse, REAR_TO_CENTER).value.tolist() == [1.0]
    assert comfort(pulse, REAR_TO_CENTER, V2_2_WINDOWS).value.tolist() == [0.0]


def _history(accel) -> EgoHistory:
    """1.5 s of past states at 0.1 s (t = -1.5 ... 0), driving at 10 m/s with the given accelerations."""
    t = np.arange(-15, 1) * DT
    h = np.zeros((len(t), STATE_SIZE))
    h[:, S.X], h[:, S.VELOCITY_X], h[:, S.ACCELERATION_X] = 10.0 * t, 10.0, accel
    return EgoHistory(t, h)


JERKY_HISTORY = np.where((np.arange(16) // 5) % 2 == 0, 5.0, -5.0)  # +-5 m/s^2 every 0.5 s


@pytest.mark.parametrize("accel", [-6.0, JERKY_HISTORY], ids=["hard_braking_history", "alternating_history"])
def test_hc_fails_when_only_history_is_jerky(accel):
    future = cruise(10.0)
    assert comfort(future, REAR_TO_CENTER).value.tolist() == [1.0]  # the simulated part alone is fine
    assert history_comfort(future, _history(0.0), REAR_TO_CENTER).value.tolist() == [1.0]
    assert history_comfort(future, _history(accel), REAR_TO_CENTER).value.tolist() == [0.0]


def test_hc_without_history_passes():
    assert history_comfort(cruise(10.0), EgoHistory.empty(), REAR_TO_CENTER).value.tolist() == [1.0]


def test_hc_end_to_end_only_v22_sees_the_history():
    scene = make_scene(ROAD, ego_speed=10.0, history=_history(-6.0))
    v22 = score_trajectories(scene, constant_speed_plan(10.0), "navsim-v2.2")
    v11 = score_trajectories(scene, constant_speed_plan(10.0), "navsim-v1.1")
    assert v22.raw["hc"].tolist() == [0.0]
    assert v11.raw["c"].tolist() == [1.0]


# ---------------------------------------------------------------------------------------------
# LK: lane keeping
# ---------------------------------------------------------------------------------------------


def _offset_run(off_steps, offset: float = 0.6) -> np.ndarray:
    """Moving at 5 m/s along lane 0, with the box centre ``offset`` m left of the centreline on ``off_steps``."""
    y = np.zeros(T)
    y[np.asarray(off_steps, dtype=np.int64)] = offset
    return states(5.0 * TIME, y, 0.0, 5.0)


@pytest.mark.parametrize(
    "steps, offset, expected",
    [(25, 0.6, 0.0), (15, 0.6, 1.0), (20, 0.6, 0.0), (19, 0.6, 1.0), (25, 0.5, 1.0)],
    ids=["2.5s_off", "1.5s_off", "exactly_20_steps", "19_steps", "0.5m_is_not_off"],
)
def test_lk_consecutive_steps_off_centreline(steps, offset, expected):
    r, index = rollout(make_scene(ROAD), _offset_run(np.arange(2, 2 + steps), offset))
    assert lane_keeping(r, index).value.tolist() == [expected]


def test_lk_returning_to_centreline_resets_counter():
    r, index = rollout(make_scene(ROAD), _offset_run(list(range(2, 17)) + list(range(18, 33))))  # 15 + 15, one step on
    assert lane_keeping(r, index).value.tolist() == [1.0]


@pytest.mark.parametrize("after, expected", [(15, 0.0), (7, 1.0)])
def test_lk_counter_not_reset_across_intersection(after, expected):
    # 12 steps off (2..13), 3 steps inside a short intersection (14..16, also off), then ``after``
    # steps off. Intersection steps are skipped but do not reset: 12 + 15 = 27 >= 20 -> LK 0, while
    # 12 + 7 = 19 -> LK 1 (it would be 22 if the intersection steps counted).
    centre_x = 5.0 * TIME + REAR_TO_CENTER
    junction = with_area(ROAD, box(centre_x[14] - 0.25, centre_x[16] + 0.25, -5.0, 5.0))
    r, index = rollout(make_scene(junction), _offset_run(np.arange(2, 17 + after)))
    assert r.center_in_intersection[0].nonzero()[0].tolist() == [14, 15, 16]
    assert lane_keeping(r, index).value.tolist() == [expected]


# ---------------------------------------------------------------------------------------------
# EP: ego progress
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("preset", PRESET_NAMES)
def test_ep_slower_plan_is_normalised_by_faster_reference(preset):
    reference = constant_speed_plan(10.0)
    scene = make_scene(ROAD, ego_speed=8.0, reference=reference)
    plans = Trajectory(np.concatenate([constant_speed_plan(6.0).poses, reference.poses, constant_speed_plan(12.0).poses]))
    scores = score_trajectories(scene, plans, preset)
    slow, ref, fast = scores.progress
    assert slow < ref < fast and ref > 5.0
    assert scores.raw["ep"][0] == pytest.approx(slow / ref, rel=1e-12)
    assert scores.raw["ep"][1:].tolist() == [1.0, 1.0]  # the reference itself, and a plan beating it


def _short_progress_scene(failing: str):
    """A standing ego and standing reference; progress stays below 5 m for every plan."""
    if failing == "nc":  # a stopped car 1 m ahead of the front bumper
        return make_scene(ROAD, ego_speed=0.0, reference=constant_speed_plan(0.0), agents=[agent("car", x=FRONT + 1.0 + 2.25)])
    return make_scene(ROAD, ego_y=-1.0, ego_speed=0.0, reference=constant_speed_plan(0.0))  # corners off the road


@pytest.mark.parametrize("failing", ["nc", "dac"])
@pytest.mark.parametrize("preset, expected_failing_ep", [("navsim-v2.2", 1.0), ("navsim-v1.1", 0.0)])
def test_ep_below_progress_threshold(failing, preset, expected_failing_ep):
    scene = _short_progress_scene(failing)
    plans = Trajectory(np.concatenate([constant_speed_plan(0.0).poses, constant_speed_plan(1.0).poses]))
    scores = score_trajectories(scene, plans, preset)
    assert np.all(scores.progress < 5.0)
    if failing == "nc":
        assert scores.raw["nc"].tolist() == [1.0, 0.0]
        assert scores.raw["ep"].tolist() == [1.0, expected_failing_ep]
    else:
        assert scores.raw["dac"].tolist() == [0.0, 0.0]
        assert scores.raw["ep"].tolist() == [expected_failing_ep, expected_failing_ep]


@pytest.mark.parametrize("preset", PRESET_NAMES)
def test_ep_standing_ego_beside_standing_reference_is_one(preset):
    scene = make_scene(ROAD, ego_speed=0.0, reference=constant_speed_plan(0.0))
    scores = score_trajectories(scene, constant_speed_plan(0.0), preset)
    assert scores.raw["ep"].tolist() == [1.0]


def test_ep_v11_halved_by_static_collision_v22_not():
    # Three lanes. Reference: 10 m/s changing to lane 1 (clear of the cone, and with room for the
    # tracker's lateral overshoot); plan: 10 m/s on lane 0 through a cone (NC 0.5). v1.1 masks the
    # plan's progress by NC*DAC, v2.2 normalises the unmasked progress.
    cone = agent("cone", x=30.0, kind=AgentType.STATIC, length=0.5, width=0.5)
    scene = make_scene(straight_road(lanes=3), ego_speed=10.0, reference=constant_speed_plan(10.0, y=3.5), agents=[cone])
    both = Trajectory(np.concatenate([constant_speed_plan(10.0).poses, constant_speed_plan(10.0, y=3.5).poses]))
    v11 = score_trajectories(scene, both, "navsim-v1.1")
    v22 = score_trajectories(scene, both, "navsim-v2.2")
    assert v11.raw["nc"].tolist() == [0.5, 1.0] and v11.raw["dac"].tolist() == [1.0, 1.0]
    plan, ref = v11.progress
    assert 0.5 * plan < ref < plan
    assert v11.raw["ep"][0] == pytest.approx(0.5 * plan / ref, rel=1e-12)
    assert v22.raw["ep"][0] == 1.0  # clip(plan / max(0.5 * plan, ref), 0, 1) with plan > ref


# ---------------------------------------------------------------------------------------------
# EC: two-frame extended comfort
# ---------------------------------------------------------------------------------------------


def _long(accel=0.0, heading=0.0, speed=20.0) -> np.ndarray:
    """46 states (4.5 s) so that the plan made 0.5 s earlier covers the same absolute times."""
    n = T + 5
    t = np.arange(n) * DT
    out = np.zeros((1, n, STATE_SIZE))
    out[0, :, S.X] = speed * t + 0.5 * accel * t**2
    out[0, :, S.VELOCITY_X] = speed + accel * t
    out[0, :, S.ACCELERATION_X] = accel
    out[0, :, S.HEADING] = heading(t) if callable(heading) else heading
    return out


def test_ec_identical_consecutive_plans_pass():
    # The time-varying yaw case only passes if current[:-5] is compared with previous[5:].
    for long in (_long(), _long(accel=-2.0), _long(heading=lambda t: 0.3 * np.sin(np.pi * t / 2))):
        previous, current = long[:, :T], long[:, 5:]  # current[:-5] == previous[5:]
        assert extended_comfort(current, previous, 5).value.tolist() == [1.0]


@pytest.mark.parametrize(
    "previous, current",
    [
        (_long(accel=-4.0)[:, :T], _long(accel=2.0)[:, 5:]),  # previous brakes hard, current accelerates
        (_long()[:, :T], _long(heading=lambda t: 0.2 * np.sin(np.pi * t))[:, 5:]),  # a swerve
    ],
    ids=["brake_then_accelerate", "swerve"],
)
def test_ec_inconsistent_consecutive_plans_fail(previous, current):
    assert extended_comfort(current, previous, 5).value.tolist() == [0.0]


def test_ec_end_to_end_identical_plans():
    # The same 10 m/s plan made 0.5 s earlier (ego 5 m behind) and now.
    previous = score_trajectories(make_scene(ROAD, ego_x=-5.0, ego_speed=10.0), constant_speed_plan(10.0), "navsim-v2.2")
    scene = make_scene(ROAD, ego_speed=10.0)
    now = score_trajectories(scene, constant_speed_plan(10.0), "navsim-v2.2", previous_states=previous.states)
    assert now.raw["ec"].tolist() == [1.0]
    without = score_trajectories(scene, constant_speed_plan(10.0), "navsim-v2.2")
    assert "ec" not in without.raw  # EC and its weight are dropped without previous plans


# ---------------------------------------------------------------------------------------------
# TTC: time to collision within bound
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("preset", [NAVSIM_V1_1, NAVSIM_V2_2], ids=["v1.1", "v2.2"])
def test_ttc_car_braking_hard_ahead_fails_without_collision(preset):
    # Lead car centred 11 m ahead at 10 m/s brakes at 8 m/s^2 (stops at 1.25 s, rear at x = 15.0);
    # the ego brakes at 5 m/s^2 from 10 m/s and stops with its front at 14.05 m: no contact. TTC
    # projects the ego at its current speed (e.g. from t = 1.1 s: front at 16.1 m), which overlaps.
    scene = make_scene(ROAD, ego_speed=10.0, agents=[agent("lead", x=11.0, speed=10.0, deceleration=8.0)])
    r, index = rollout(scene, braking(10.0, 5.0))
    assert METRICS["nc"](r, index, preset).value.tolist() == [1.0]
    assert index.overlaps(r.center[..., :2], r.center[..., 2], np.arange(T))[0].size == 0
    result = METRICS["ttc"](r, index, preset)
    assert result.value.tolist() == [0.0]
    assert 0 <= result.first_step[0] <= 31


@pytest.mark.parametrize("preset", [NAVSIM_V1_1, NAVSIM_V2_2], ids=["v1.1", "v2.2"])
def test_ttc_far_away_car_passes(preset):
    scene = make_scene(ROAD, ego_speed=10.0, agents=[agent("far", x=100.0, speed=10.0)])
    r, index = rollout(scene, cruise(10.0))
    assert METRICS["ttc"](r, index, preset).value.tolist() == [1.0]
    assert METRICS["nc"](r, index, preset).value.tolist() == [1.0]


@pytest.mark.parametrize("preset, expected", [(NAVSIM_V1_1, 0.0), (NAVSIM_V2_2, 1.0)], ids=["v1.1", "v2.2"])
def test_ttc_horizon_differs_between_versions(preset, expected):
    # Stopped car with its rear at x = 47 m; the ego at 10 m/s would touch it at 4.3 s (after the
    # scored 4 s, so NC = 1). TTC's projected gap (0.9 s ahead) closes only from state 34 (3.4 s),
    # after 3.1 s: v1.1 evaluates states up to 4.0 s and fails; v2.2 evaluates states only up to
    # 3.1 s (projected front at 44.05 m) and passes.
    scene = make_scene(ROAD, ego_speed=10.0, agents=[agent("parked", x=47.0 + 2.25)])
    r, index = rollout(scene, cruise(10.0))
    assert METRICS["nc"](r, index, preset).value.tolist() == [1.0]
    result = METRICS["ttc"](r, index, preset)
    assert result.value.tolist() == [expected]
    assert result.first_step.tolist() == ([34] if expected == 0.0 else [-1])
    assert time_to_collision(r, index, preset.ttc_truncate).value.tolist() == [expected]


def test_ttc_horizon_end_to_end():
    scene = make_scene(ROAD, ego_speed=10.0, agents=[agent("parked", x=47.0 + 2.25)])
    v11 = score_trajectories(scene, constant_speed_plan(10.0), "navsim-v1.1")
    v22 = score_trajectories(scene, constant_speed_plan(10.0), "navsim-v2.2")
    assert (v11.raw["nc"].tolist(), v11.raw["ttc"].tolist()) == ([1.0], [0.0])
    assert (v22.raw["nc"].tolist(), v22.raw["ttc"].tolist()) == ([1.0], [1.0])


@pytest.mark.parametrize("ego_speed, expected", [(0.0, 1.0), (0.004, 1.0), (0.01, 0.0)])
def test_ttc_skips_stopped_ego(ego_speed, expected):
    # A wrong-way car drives head-on into the (nearly) standing ego: an "ahead" hit, skipped only
    # while the ego is below 5e-3 m/s.
    scene = make_scene(ROAD, ego_speed=ego_speed, agents=[agent("wrong_way", x=20.0, heading=np.pi, speed=5.0)])
    r, index = rollout(scene, states(ego_speed * TIME, 0.0, 0.0, ego_speed))
    assert time_to_collision(r, index).value.tolist() == [expected]


# ---------------------------------------------------------------------------------------------
# Human filter (v2.2)
# ---------------------------------------------------------------------------------------------


def test_human_filter_excuses_dac_when_human_also_leaves_road():
    # The ego starts with its right corners off the road (y = -1.0): the human, starting from the
    # same pose, fails DAC too, so the plan's filtered DAC is 1 while the raw one stays 0.
    scene = make_scene(ROAD, ego_y=-1.0, ego_speed=5.0, human=constant_speed_plan(5.0))
    plan = constant_speed_plan(5.0)
    v22 = score_trajectories(scene, plan, "navsim-v2.2")
    assert v22.raw["dac"].tolist() == [0.0]
    assert v22.filtered["dac"].tolist() == [1.0]
    assert v22.score[0] > 0.0  # the score is computed from the filtered sub-scores
    v11 = score_trajectories(scene, plan, "navsim-v1.1")  # no filter in v1.1
    assert v11.filtered["dac"].tolist() == [0.0] and v11.score.tolist() == [0.0]


def test_human_filter_keeps_failure_when_human_stays_on_road():
    scene = make_scene(ROAD, ego_speed=5.0, human=constant_speed_plan(5.0))
    offroad = Trajectory(np.stack([2.5 * np.arange(1, 9), np.linspace(-0.5, -5.0, 8), np.zeros(8)], axis=-1))
    scores = score_trajectories(scene, offroad, "navsim-v2.2")
    assert scores.raw["dac"].tolist() == [0.0]
    assert scores.filtered["dac"].tolist() == [0.0]
    assert scores.score.tolist() == [0.0]


@pytest.mark.parametrize(
    "kind, raw, filtered", [(AgentType.VEHICLE, 0.0, 1.0), (AgentType.STATIC, 0.5, 0.5)], ids=["human_nc_0", "human_nc_0.5"]
)
def test_human_filter_triggers_only_on_exact_zero(kind, raw, filtered):
    # Plan and human both drive through an obstacle 20 m ahead. A human NC of 0 (stopped car) excuses
    # the plan's NC; a human NC of 0.5 (static object) does not.
    obstacle = agent("obstacle", x=20.0, kind=kind, length=1.0, width=1.0)
    scene = make_scene(ROAD, ego_speed=10.0, agents=[obstacle], human=constant_speed_plan(10.0))
    scores = score_trajectories(scene, constant_speed_plan(10.0), "navsim-v2.2")
    assert scores.raw["nc"].tolist() == [raw]
    assert scores.filtered["nc"].tolist() == [filtered]


# ---------------------------------------------------------------------------------------------
# Batch equivalence
# ---------------------------------------------------------------------------------------------


def _busy_scene():
    road = with_area(straight_road(lanes=2, oncoming_lanes=1), box(60.0, 80.0, -10.0, 15.0))
    agents = [
        agent("lead", x=25.0, speed=6.0),
        agent("parked", x=45.0, y=3.5),
        agent("cone", x=18.0, y=-1.2, kind=AgentType.STATIC, length=0.5, width=0.5),
        agent("fast", x=-12.0, y=3.5, speed=14.0),
        agent("walker", x=35.0, y=-6.0, heading=np.pi / 2, speed=1.5, kind=AgentType.PEDESTRIAN, length=0.6, width=0.6),
        agent("oncoming", x=90.0, y=7.0, heading=np.pi, speed=10.0),
    ]
    active = np.zeros((51, 1), bool)
    active[15:] = True
    lights = RedLights(("tl",), Ragged.from_rows([box(26.0, 30.0, 1.75, 5.25)]), active)
    return make_scene(
        road,
        ego_speed=8.0,
        agents=agents,
        red_lights=lights,
        history=_history(JERKY_HISTORY * 0.3),
        reference=constant_speed_plan(9.0),
        human=constant_speed_plan(7.0, y=0.5),
    )


def _plans() -> Trajectory:
    k = np.arange(1, 9) * 0.5
    rows = [
        constant_speed_plan(0.0).poses[0],
        constant_speed_plan(4.0).poses[0],
        constant_speed_plan(9.0).poses[0],
        constant_speed_plan(14.0).poses[0],
        np.stack([8.0 * k, 3.5 * np.clip(k / 2.0, 0, 1), np.zeros(8)], axis=-1),  # lane change left
        np.stack([8.0 * k, -4.0 * np.clip(k / 2.0, 0, 1), np.zeros(8)], axis=-1),  # off the road
        np.stack([8.0 * k, 0.3 * k**2, 0.15 * k], axis=-1),  # curving left
        np.stack([-1.0 * k, np.zeros(8), np.zeros(8)], axis=-1),  # reversing
    ]
    return Trajectory(np.stack(rows))


@pytest.mark.parametrize("preset", PRESET_NAMES)
@pytest.mark.parametrize("with_previous", [False, True], ids=["no_ec", "ec"])
def test_batch_equals_single_plan_scoring(preset, with_previous):
    scene = _busy_scene()
    plans = _plans()
    previous = None
    if with_previous:
        earlier = make_scene(straight_road(lanes=2, oncoming_lanes=1), ego_x=-4.0, ego_speed=8.0)
        previous = score_trajectories(earlier, plans, preset).states
    index = SceneIndex.build(scene)
    batch = score_trajectories(index, plans, preset, previous_states=previous)
    # The scene is busy enough for the comparison to mean something.
    assert {0.0, 1.0} <= set(batch.raw["nc"].tolist()) | set(batch.raw["dac"].tolist())
    assert len(set(batch.score.tolist())) > 3
    if preset == "navsim-v2.2":  # the human filter changes something, and some plan runs a red light
        assert any(not np.array_equal(batch.raw[n], batch.filtered[n]) for n in batch.raw)
        assert 0.0 in batch.raw["tlc"]
    for i in range(plans.num_trajectories):
        one = score_trajectories(scene, plans[i], preset, previous_states=None if previous is None else previous[i : i + 1])
        assert one.score[0] == batch.score[i], (i, one.score[0], batch.score[i])
        assert set(one.raw) == set(batch.raw) and set(one.filtered) == set(batch.filtered)
        for name in batch.raw:
            assert one.raw[name][0] == batch.raw[name][i], (i, name, one.raw[name][0], batch.raw[name][i])
            assert one.filtered[name][0] == batch.filtered[name][i], (i, name)
        for name in batch.first_step:  # every metric but EP, which has no first step
            assert one.first_step[name][0] == batch.first_step[name][i], (i, name)
        assert one.progress[0] == batch.progress[i]
        assert np.array_equal(one.states[0], batch.states[i])
    # Row order does not matter either.
    order = np.arange(plans.num_trajectories)[::-1]
    rev = score_trajectories(index, plans[order], preset, previous_states=None if previous is None else previous[order])
    assert np.array_equal(rev.score, batch.score[order])
    for name in batch.raw:
        assert np.array_equal(rev.raw[name], batch.raw[name][order]) and np.array_equal(
            rev.filtered[name], batch.filtered[name][order]
        )


def test_comfort_first_step_is_where_a_smoothed_signal_leaves_its_bound():
    from simbench.metrics.comfort import comfort, history_comfort
    from simbench.scene.record import EgoHistory

    states = np.zeros((2, 150, 11))
    states[:, :, 0] = np.arange(150) * 1.0  # 10 m/s along x
    states[:, :, 3] = 10.0
    states[1, 80:, 5] = -8.0  # a hard brake from state 80: beyond the -4.05 m/s^2 bound
    result = comfort(states, REAR_TO_CENTER, V2_2_WINDOWS)
    assert result.value.tolist() == [1.0, 0.0]
    assert result.first_step[0] == -1
    assert 80 - 8 <= result.first_step[1] <= 80  # the 8-sample smoothing window can see it coming
    # HC counts simulated states, not the 1.5 s of history before them.
    past = np.zeros((16, 11))
    past[:, 0] = np.arange(-16, 0) * 1.0
    past[:, 3] = 10.0
    hc = history_comfort(states[1:, :41], EgoHistory(np.arange(-15, 1) * 0.1, past), REAR_TO_CENTER)
    assert hc.value[0] == 1.0 and hc.first_step[0] == -1
    braking = states[1:, 40:81].copy()
    hc = history_comfort(braking, EgoHistory(np.arange(-15, 1) * 0.1, past), REAR_TO_CENTER)
    assert hc.value[0] == 0.0 and 40 - 8 <= hc.first_step[0] <= 40
