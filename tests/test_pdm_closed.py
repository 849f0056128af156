"""PDM-Closed: its 15 proposals, and what it does in the closed loop (stopped lead, curve, red light, smoke suite).

The fixture families used here (tests/scenarios/families/):

- ``empty_straight``: a straight single-lane road (limit 15 m/s), nobody else on it;
- ``stopped_lead``: a car parked on the ego's only lane 80 m ahead, 14 s to stop behind it;
- ``smooth_curve``: a single-lane 90-degree left bend of radius 200 m drawn every 3.75 degrees (limit 12 m/s);
- ``red_light``: a four-arm signalised junction whose light for the ego's approach stays red for the whole run.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from fixture_scenarios import built  # noqa: E402

from policies.pdm_closed import LATERAL_OFFSETS, SPEED_FRACTIONS, PDMClosed, PDMClosedCorrected
from simbench.geometry import polyline_project, to_world
from simbench.policy import make_policy
from simbench.sim.episode import observe, run_episode
from simbench.sim.episode_scoring import score_episode
from simbench.sim.suites import load_scenario
from simbench.sim.sumo_world import SumoWorld
from simbench.states import PACIFICA
from simbench.states import StateIndex as S

FIXTURES = Path(__file__).parent / "scenarios"
BUILTIN = Path(__file__).resolve().parent.parent / "scenarios"


@pytest.fixture(autouse=True)
def _fixture_scenarios(fixture_scenarios):
    pass


def edge_speed(scenario_id: str) -> float:
    spec, _ = load_scenario(scenario_id)
    (edge,) = spec.network.plain.edges
    return edge.speed


def signed_offset(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    """Distance of ``points`` (N, 2) from the polyline ``line``, positive to its left."""
    points = np.asarray(points, dtype=np.float64)
    arc, dist = polyline_project(points, line)
    seg = np.diff(line, axis=0)
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(seg, axis=1))])
    k = np.clip(np.searchsorted(cum, arc, side="right") - 1, 0, len(seg) - 1)
    rel = points - line[k]
    cross = seg[k, 0] * rel[:, 1] - seg[k, 1] * rel[:, 0]
    return np.where(cross < 0, -dist, dist)


def front_arc(log) -> np.ndarray:
    """Arc length along the route centreline of the ego's front bumper, per step."""
    rear = log.ego_states[:, :3]
    front = rear[:, :2] + PACIFICA.front * np.column_stack([np.cos(rear[:, 2]), np.sin(rear[:, 2])])
    arc, _ = polyline_project(front, log.map.centerline)
    return arc


# --- the proposals ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def straight_proposals(tmp_path_factory):
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SIMBENCH_SCENARIOS", str(FIXTURES))
        mp.setenv("SIMBENCH_CACHE", str(tmp_path_factory.getbasetemp() / "sumo-cache"))
        with SumoWorld(built("empty_straight-0001")) as world:
            obs = observe(world, [world.ego_state])
        policy = PDMClosed()
        return obs, policy, policy.candidates(obs), policy.plan(obs)


@pytest.fixture(scope="module")
def corrected_candidates(straight_proposals):
    return PDMClosedCorrected().candidates(straight_proposals[0])


def test_the_proposal_constants():
    # NAVSIM's values, the centreline first as in tuplan_garage (so it wins ties).
    assert LATERAL_OFFSETS == (0.0, -1.0, 1.0)
    assert SPEED_FRACTIONS == (0.2, 0.4, 0.6, 0.8, 1.0)


def test_the_15_proposals_run_on_the_centreline_and_parallels_at_minus_and_plus_1m_path_major(straight_proposals):
    obs, _, candidates, _ = straight_proposals
    assert candidates.poses.shape == (15, 40, 3) and candidates.interval == pytest.approx(0.1)
    assert obs.agents.num_agents == 0
    world = to_world(candidates.poses, obs.ego.pose)  # (15, 40, 3)
    offsets = np.stack([signed_offset(w[:, :2], obs.route_centerline) for w in world])  # (15, 40), + to the left
    for i in range(15):
        path, speed = divmod(i, len(SPEED_FRACTIONS))  # path-major: proposal i = path i // 5, speed i % 5
        np.testing.assert_allclose(offsets[i], LATERAL_OFFSETS[path], atol=1e-6, err_msg=f"proposal {i}")
    # On a straight road every proposal points along the road and moves forward only.
    assert np.abs(candidates.poses[..., 2]).max() < 1e-9
    assert np.all(np.diff(candidates.poses[..., 0], axis=1) > 0)


def _speeds(candidates) -> np.ndarray:
    """Speeds [m/s] between consecutive poses, ``(15, 40)``: the first from each proposal's own t0 pose."""
    poses = np.concatenate([candidates.start[:, None], candidates.poses], axis=1)
    return np.linalg.norm(np.diff(poses[..., :2], axis=1), axis=-1) / candidates.interval


def test_the_corrected_speed_profiles_end_at_their_fraction_of_the_lane_speed_limit(straight_proposals, corrected_candidates):
    obs = straight_proposals[0]
    limit = edge_speed("empty_straight-0001")
    assert obs.speed_limit == pytest.approx(limit)
    assert obs.ego.velocity[0] == pytest.approx(10.0)
    spacing = _speeds(corrected_candidates)
    final = spacing[:, -1].reshape(len(LATERAL_OFFSETS), len(SPEED_FRACTIONS))
    targets = np.array(SPEED_FRACTIONS) * limit  # 3, 6, 9, 12, 15 m/s
    for path in range(len(LATERAL_OFFSETS)):
        assert np.all(np.diff(final[path]) > 1.0), final[path]  # ordered by speed fraction within each path
        np.testing.assert_allclose(final[path], final[0], atol=1e-9)  # the same five profiles on every path
        # Each ends at its target: those below 10 m/s brake onto it from above, the others accelerate
        # towards it (IDM's free-road term with exponent 10 leaves 15 m/s just short after 4 s).
        np.testing.assert_allclose(final[path], targets, rtol=0.05)
        assert np.all(final[path] <= targets * 1.001), (final[path], targets)
    assert spacing.max() <= limit + 1e-6  # no proposal ever exceeds the limit
    # The slow profiles brake from 10 m/s (at most 3 m/s^2), the fast ones accelerate (at most 1.5 m/s^2).
    accel = np.diff(spacing, axis=1) / corrected_candidates.interval
    assert accel.min() >= -3.0 - 1e-6 and accel.max() <= 1.5 + 1e-6


def test_navsims_profiles_brake_at_the_first_step_and_slow_for_the_end_of_the_path(straight_proposals, corrected_candidates):
    """NAVSIM's first step reads a leader row it never filled (gap clamped to 1 m: -3 m/s^2 for 0.1 s), and with
    nothing ahead it stops for the end of the path: both are reproduced by default."""
    _, _, candidates, _ = straight_proposals
    navsim, corrected = _speeds(candidates), _speeds(corrected_candidates)
    np.testing.assert_allclose(navsim[:, 0], 10.0, atol=1e-9)  # forward Euler: the first step moves at v0
    np.testing.assert_allclose(navsim[:, 1], 10.0 - 3.0 * 0.1, atol=1e-9)  # every profile braked at -3 m/s^2
    assert np.all(corrected[4::5, 1] > 10.0)  # corrected, the fastest profile accelerates from the start
    # The stopped virtual leader at the end of the path costs the fast profiles speed, never the slow ones much.
    assert np.all(navsim[4::5, -1] < corrected[4::5, -1] - 0.1)
    assert np.all(navsim[:, -1] <= corrected[:, -1] + 1e-9)


def test_plan_returns_the_best_scored_proposal(straight_proposals):
    _, policy, candidates, plan = straight_proposals
    scores = policy.last_scores
    assert len(scores) == 15
    best = int(np.argmax(scores.score))
    np.testing.assert_array_equal(plan.poses[0], candidates.poses[best])
    # On an empty straight single-lane road the fastest proposal on the centreline wins (the +-1 m
    # paths put a corner off the 3.2 m lane: DAC 0).
    assert best == LATERAL_OFFSETS.index(0.0) * len(SPEED_FRACTIONS) + 4
    assert scores.score[best] == pytest.approx(1.0)


# --- the closed loop ----------------------------------------------------------------------------


def test_it_brakes_to_a_stop_behind_a_parked_car_without_collision():
    log = run_episode(built("stopped_lead-0001"), make_policy("pdm_closed"))
    parked = log.agents.ids.index("parked")
    parked_rear = float(log.agents.center[0, parked, 0] - log.agents.length[parked] / 2)
    result = score_episode(log, reference_progress=None)
    assert log.termination == "duration"
    assert not log.collisions, log.collisions
    assert result["scores"]["nc"] == 1.0 and result["scores"]["dac"] == 1.0
    front = log.ego_states[:, 0] + PACIFICA.front * np.cos(log.ego_states[:, 2])
    assert front.max() < parked_rear  # never reached the parked car
    assert abs(log.ego_states[-1, S.VELOCITY_X]) < 0.2  # it stopped ...
    assert parked_rear - front[-1] < 8.0  # ... close behind the car, not far back
    # The scenario is a real test: driving on at constant velocity hits the car.
    blind = run_episode(built("stopped_lead-0001"), make_policy("constant_velocity"))
    assert any({c["collider"], c["victim"]} == {"ego", "parked"} for c in blind.collisions)


def test_it_follows_a_smooth_curve_near_the_centreline():
    log = run_episode(built("smooth_curve-0001"), make_policy("pdm_closed"))
    limit = edge_speed("smooth_curve-0001")
    result = score_episode(log, reference_progress=None)
    lateral = signed_offset(log.ego_states[:, :2], log.map.centerline)
    assert log.termination != "off_map" and not log.collisions
    assert result["scores"]["dac"] == 1.0 and result["scores"]["lk"] == 1.0
    assert np.abs(lateral).mean() < 0.25, np.abs(lateral).mean()
    assert np.abs(lateral).max() < 0.45, np.abs(lateral).max()  # the 2.3 m car stays inside its 3.2 m lane
    assert log.ego_states[:, S.VELOCITY_X].min() > 0.6 * limit  # no crawling through the bend
    assert log.route_progress() > 0.8 * limit * log.duration
    assert log.ego_states[-1, 2] > math.radians(30)  # and it went round the bend (heading 0 -> north-east)


def test_it_stops_at_a_red_light_that_constant_velocity_runs():
    pdm = run_episode(built("red_light-0001"), make_policy("pdm_closed"))
    (light,) = pdm.red_lights.ids  # the ego's straight-on connector through the junction
    assert pdm.red_lights.active[:, 0].all()  # red for the whole run
    ring = pdm.red_lights.polygons[0]
    stop_line = float(polyline_project(ring, pdm.map.centerline)[0].min())
    start_gap = stop_line - front_arc(pdm)[0]
    assert start_gap > 50.0  # it starts far enough away to stop comfortably

    scores = score_episode(pdm, reference_progress=None)["scores"]
    front = front_arc(pdm)
    speed = pdm.ego_states[:, S.VELOCITY_X]
    assert not pdm.collisions and scores["nc"] == 1.0
    past = front.max() - stop_line
    assert scores["tlc"] == 1.0, f"PDM-Closed entered the red light's connector {light}: front {past:+.1f} m past the stop line"
    assert front.max() <= stop_line
    assert speed[-1] < 0.5 and stop_line - front[-1] < 10.0  # waiting at the line

    cv = run_episode(built("red_light-0001"), make_policy("constant_velocity"))
    assert score_episode(cv, reference_progress=None)["scores"]["tlc"] == 0.0
    assert front_arc(cv).max() > stop_line


# --- the smoke suite ----------------------------------------------------------------------------


@pytest.mark.slow
def test_pdm_closed_scores_higher_than_idm_on_the_smoke_suite(tmp_path_factory, monkeypatch):
    families = sorted(p.stem for p in (BUILTIN / "families").glob("*.yaml"))
    if len(families) < 10:
        pytest.skip(
            f"the built-in scenario families are still being written: {len(families)} of at least 10 in scenarios/families/ "
            f"({', '.join(families)})"
        )
    from simbench.eval.closed_loop import RunConfig, run_suite
    from simbench.sim.suites import load_suite

    monkeypatch.delenv("SIMBENCH_SCENARIOS")  # the built-in suites and families
    cache = tmp_path_factory.mktemp("smoke-cache")
    ids = load_suite("smoke").scenario_ids
    runs = {
        policy: run_suite(RunConfig(policy, "smoke", ids, tmp_path_factory.mktemp(policy), workers=2, cache_dir=cache,
                                    plan_references=False))  # run-level scores only
        for policy in ("idm", "pdm_closed")
    }
    for policy, (records, _) in runs.items():
        errors = {r["scenario_id"]: r["error"].splitlines()[0] for r in records if r["status"] != "ok"}
        assert not errors, (policy, errors)
    idm, pdm = runs["idm"][1]["overall"]["means"], runs["pdm_closed"][1]["overall"]["means"]
    # PDM-Closed picks its proposal by NAVSIM v1.1's PDMS, and beats idm there. Under EPDMS it loses
    # braking_lead: NAVSIM's IDM caps its deceleration at 3 m/s^2 and the lead brakes at 4-7 m/s^2
    # (a faithful PDM-Closed rear-ends it); see the closing notes of the PDM-Closed issue.
    assert pdm["pdms"] > idm["pdms"], (pdm, idm)
    assert pdm["nc"] >= idm["nc"] and pdm["ep"] >= idm["ep"], (pdm, idm)
