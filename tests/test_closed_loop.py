"""The SUMO closed loop: determinism, reactive traffic, real collisions, frames, crash isolation, resume."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from fixture_scenarios import built  # noqa: E402

from simbench.eval.closed_loop import RunConfig, run_suite
from simbench.policy import make_policy
from simbench.sim.episode import run_episode
from simbench.sim.episode_scoring import score_episode
from simbench.sim.suites import load_suite
from simbench.sim.sumo_world import SumoWorld, heading_from_sumo, heading_to_sumo
from simbench.states import PACIFICA
from simbench.states import StateIndex as S
from simbench.util.workers import WorkerPool

FIXTURES = Path(__file__).parent / "scenarios"


@pytest.fixture(autouse=True)
def _fixture_scenarios(fixture_scenarios):
    pass




def test_sumo_angle_conversion_round_trips():
    for heading in np.linspace(-math.pi + 1e-6, math.pi - 1e-6, 37):
        assert math.isclose(heading_from_sumo(heading_to_sumo(heading)), heading, abs_tol=1e-9)
    assert math.isclose(heading_to_sumo(0.0), 90.0) and math.isclose(heading_to_sumo(math.pi / 2), 0.0)


def test_same_scenario_and_seed_is_bit_identical_across_runs_and_processes():
    scenario = "follow_stop-0001"
    from policies_for_tests import episode_fingerprint

    here = [episode_fingerprint(scenario, "idm") for _ in range(2)]
    pool = WorkerPool(episode_fingerprint, size=2)
    there = [value for _, status, value in pool.run([(k, (scenario, "idm")) for k in range(2)]) if status == "ok"]
    assert len(there) == 2
    assert here[0] == here[1] == there[0] == there[1]


def test_follower_brakes_behind_a_stopping_ego_without_collision():
    log = run_episode(built("follow_stop-0001"), make_policy("policies_for_tests:StopPolicy"))
    follower = log.agents.ids.index("follower")
    speed = np.hypot(*log.agents.velocity[:, follower].T)[log.agents.valid[:, follower]]
    assert log.ego_states[-1, S.VELOCITY_X] < 0.3  # the ego stopped
    assert speed.min() < 1.0  # and so did the car behind it, in its lane
    assert not log.collisions
    assert score_episode(log, reference_progress=None)["scores"]["nc"] == 1.0


def test_minor_road_traffic_yields_to_the_ego_at_a_priority_junction():
    log = run_episode(built("priority_cross-0001"), make_policy("constant_velocity"))
    minor = log.agents.ids.index("minor")
    valid = log.agents.valid[:, minor]
    speed = np.hypot(*log.agents.velocity[:, minor].T)[valid]
    y = log.agents.center[valid, minor, 1]
    assert speed.min() < 1.0  # it stopped ...
    assert np.all(y[speed < 1.0] < -3.0)  # ... before the junction (the major road runs along y = 0)
    assert not log.collisions


def test_driving_into_a_parked_car_is_an_at_fault_collision_in_sumo_and_in_nc():
    log = run_episode(built("parked_ahead-0001"), make_policy("constant_velocity"))
    assert any({c["collider"], c["victim"]} == {"ego", "parked"} for c in log.collisions)
    result = score_episode(log, reference_progress=None)
    assert result["scores"]["nc"] == 0.0
    hit_time = min(c["step"] for c in log.collisions) * 0.1
    assert abs(result["first_violation_s"]["nc"] - hit_time) <= 0.2


def test_an_ego_placed_along_the_lane_centreline_stays_on_it_within_5cm():
    b = built("curve-0001")
    with SumoWorld(b) as world:
        lane = world.map.geometry.lanes.centerlines[world.map.lane_index["AB_0"]]
        seg = np.diff(lane, axis=0)
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(seg, axis=1))])
        s0 = 20.0
        for k in range(100):  # 10 s at 8 m/s along the centreline
            s = s0 + 8.0 * 0.1 * (k + 1)
            i = min(np.searchsorted(cum, s) - 1, len(seg) - 1)
            front = lane[i] + (s - cum[i]) / np.linalg.norm(seg[i]) * seg[i]  # SUMO's reference point, on the centreline
            heading = math.atan2(seg[i, 1], seg[i, 0])
            point = front - PACIFICA.front * np.array([math.cos(heading), math.sin(heading)])
            state = world.ego_state
            state[:3] = [point[0], point[1], heading]
            state[S.VELOCITY_X] = 8.0
            world.step(state)
            # SUMO's own view of the ego, converted back at the boundary: the same rear-axle pose ...
            fx, fy = world.sumo.vehicle.getPosition("ego")
            back = np.array([fx - PACIFICA.front * math.cos(heading), fy - PACIFICA.front * math.sin(heading)])
            assert np.linalg.norm(back - point) < 1e-6
            assert abs(heading_from_sumo(world.sumo.vehicle.getAngle("ego")) - heading) < 1e-6
            # ... and its front bumper on the lane, within 5 cm of the centreline.
            assert world.sumo.vehicle.getLaneID("ego") == "AB_0"
            assert abs(world.sumo.vehicle.getLateralLanePosition("ego")) < 0.05


def _comparable(records):
    return {r["scenario_id"]: {k: v for k, v in r.items() if k != "wall_s"} for r in records}


def test_a_killed_worker_costs_one_scenario_and_the_run_finishes(tmp_path):
    ids = load_suite("fixtures").scenario_ids
    records, summary = run_suite(RunConfig("policies_for_tests:KillOnParked", "fixtures", ids, tmp_path / "run", workers=2))
    by_id = {r["scenario_id"]: r for r in records}
    assert set(by_id) == set(ids)
    assert by_id["parked_ahead-0001"]["status"] == "error" and "died" in by_id["parked_ahead-0001"]["error"]
    assert all(r["status"] == "ok" for s, r in by_id.items() if s != "parked_ahead-0001")
    assert summary["overall"]["errors"] == 1 and summary["overall"]["failed_ids"] == ["parked_ahead-0001"]
    assert len((tmp_path / "run" / "results.jsonl").read_text().splitlines()) == len(ids)


def test_resume_after_an_interruption_completes_with_the_same_results(tmp_path):
    ids = load_suite("fixtures").scenario_ids
    full, _ = run_suite(RunConfig("idm", "fixtures", ids, tmp_path / "full", workers=1))
    # An interrupted run: one finished record and a torn line being written when it stopped.
    (tmp_path / "part").mkdir()
    lines = (tmp_path / "full" / "results.jsonl").read_text().splitlines()
    (tmp_path / "part" / "results.jsonl").write_text(lines[0] + "\n" + lines[1][: len(lines[1]) // 2])
    (tmp_path / "part" / "config.json").write_text((tmp_path / "full" / "config.json").read_text())  # written first
    with pytest.raises(FileExistsError, match="--resume"):
        run_suite(RunConfig("idm", "fixtures", ids, tmp_path / "part", workers=1))
    resumed, summary = run_suite(RunConfig("idm", "fixtures", ids, tmp_path / "part", workers=2, resume=True))
    assert _comparable(resumed) == _comparable(full)
    assert json.loads((tmp_path / "part" / "summary.json").read_text()) == summary


def test_an_ego_driving_the_lane_centreline_stays_on_it_within_5cm_in_the_closed_loop():
    """The whole loop (plan, tracker, moveToXY, SUMO step) on a straight lane for 10 s."""
    b = built("follow_stop-0001")
    from simbench.sim.episode import observe
    from simbench.tracking import Tracker

    policy, tracker = make_policy("idm"), Tracker()
    with SumoWorld(b) as world:
        states, history = None, [world.ego_state]
        for k in range(100):
            if k % 5 == 0:
                states = tracker.simulate_plan(policy.plan(observe(world, history)), world.ego_state)[0]
            world.step(states[k % 5 + 1])
            history.append(world.ego_state)
            assert world.sumo.vehicle.getLaneID("ego") == "WE_0"
            assert abs(world.sumo.vehicle.getLateralLanePosition("ego")) < 0.05
        assert world.ego_route_progress() > 50.0


def test_a_shadow_is_placed_for_an_ego_faster_than_its_type_allows():
    """A wild policy drove the ego at 60 m/s astride two lanes: SUMO refused the shadow's departure speed (above the ego
    type's 40 m/s) and the scenario failed (red_light_stop-9000 under the plain-embedding ablation)."""
    with SumoWorld(built("straddle-0001")) as world:
        lanes = world.map.geometry.lanes
        index = world.map.lane_index
        y_mid = (lanes.centerlines[index["WE_0"]][0, 1] + lanes.centerlines[index["WE_1"]][0, 1]) / 2
        state = world.ego_state.copy()
        state[S.VELOCITY_X], state[S.Y] = 60.0, y_mid
        state[S.X] += 6.0
        world.step(state)
        assert "ego.shadow" in world.sumo.vehicle.getIDList()


def _straddle(shadow: bool) -> tuple[float, list]:
    """The ego slows to 2 m/s astride its lane boundary; returns the left-lane follower's lowest speed."""
    with SumoWorld(built("straddle-0001"), shadow=shadow) as world:
        lanes = world.map.geometry.lanes
        index = world.map.lane_index
        y_mid = (lanes.centerlines[index["WE_0"]][0, 1] + lanes.centerlines[index["WE_1"]][0, 1]) / 2
        state, lowest = world.ego_state, math.inf
        for _ in range(100):
            state = state.copy()
            state[S.VELOCITY_X] = max(state[S.VELOCITY_X] - 0.2, 2.0)
            state[S.X] += state[S.VELOCITY_X] * 0.1
            state[S.Y] = y_mid
            world.step(state)
            follower = world.recorder.frames[-1].get(world.recorder.columns["left_follower"])
            lowest = min(lowest, math.hypot(follower[3], follower[4]))
        return lowest, world.collisions


def test_traffic_in_the_second_lane_brakes_for_an_ego_straddling_two_lanes():
    lowest, collisions = _straddle(shadow=True)
    assert lowest < 4.0 and not collisions
    # Without the shadow SUMO does not see the ego in the second lane: the follower drives on through it.
    lowest_without, _ = _straddle(shadow=False)
    assert lowest_without > 10.0


def test_a_stopped_car_drawn_near_a_fast_ego_is_still_inserted():
    """stationary_lead-0037 draws the stopped car 65.2 m ahead of an ego at 13.8 m/s, inside the ego's IDM secure gap,
    where SUMO's insertion checks refused it (the scenario failed); a parked actor is now inserted where it is drawn."""
    from simbench.sim.suites import load_scenario
    from simbench.sim.sumo_build import build

    spec, folder = load_scenario("stationary_lead-0037")
    assert spec.actors[0].position - spec.ego.position == pytest.approx(65.24, abs=0.01)
    log = run_episode(build(spec, folder), make_policy("constant_velocity"))
    k = log.agents.ids.index("stopped_car")
    assert log.agents.valid[0, k]
