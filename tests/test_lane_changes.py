"""Gradual lane changes: SUMO traffic moves sideways over the manoeuvre's duration (--lanechange.duration, a
scripted cut_in's own duration), the recorded tracks follow it, and scoring sees a car half-way across."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from simbench.policy import make_policy
from simbench.sim.episode import run_episode
from simbench.sim.episode_scoring import episode_metrics
from simbench.sim.scenario import load_spec
from simbench.sim.sumo_build import build
from simbench.sim.sumo_world import LATERAL_ACCELERATION, LATERAL_SPEED_FACTOR
from simbench.states import PACIFICA, STEP

CHANGE = 3.0  # [s] the cut_in's duration
LANE_WIDTH = 3.2  # [m] netconvert's default


@pytest.fixture(scope="module")
def cut_in_log(tmp_path_factory):
    """The ego at 10 m/s (constant velocity) in the left lane; a car at 6 m/s in the right lane, 13.5 m ahead
    (centre to rear axle), cuts in over CHANGE s from t = 0.1 s: the ego's front runs into it at about 1.8 s,
    when it is some 1.9 m across."""
    tmp = tmp_path_factory.mktemp("lane_change")
    family = {
        "family": "cut_in_short", "description": "d", "tests": "t", "duration": 5.0,
        "network": {"plain": {"nodes": [{"id": "W", "x": 0.0, "y": 0.0}, {"id": "E", "x": 300.0, "y": 0.0}],
                              "edges": [{"id": "WE", "from": "W", "to": "E", "lanes": 2, "speed": 16.7}]}},
        "ego": {"route": ["WE"], "position": 50.0, "lane": 1, "speed": 10.0},
        "actors": [{"id": "cutter", "kind": "vehicle", "route": ["WE"], "position": 63.5, "lane": 0, "speed": 6.0,
                    "events": [{"when": {"time": 0.0}, "do": {"kind": "set_speed", "speed": 6.0}},
                               {"when": {"time": 0.0}, "do": {"kind": "cut_in", "lane": 1, "duration": CHANGE}}]}],
    }
    return _episode(tmp, family, "constant_velocity")


def _episode(tmp, family: dict, policy: str):
    """``policy`` driven through seed 1 of the one-off ``family`` (a family YAML's fields) built under ``tmp``."""
    path = tmp / "families" / f"{family['family']}.yaml"
    path.parent.mkdir()
    path.write_text(yaml.safe_dump(family))
    return run_episode(build(load_spec(path, seed=1), path.parent, tmp / "cache"), make_policy(policy))


def _cutter(log):
    k = log.agents.ids.index("cutter")
    valid = log.agents.valid[:, k]
    assert valid.all()
    return log.agents.center[:, k], log.agents.heading[:, k]


def test_a_background_cut_in_moves_sideways_over_its_duration(cut_in_log):
    center, heading = _cutter(cut_in_log)
    y = center[:, 1]
    start, target = y[0], y[0] + LANE_WIDTH  # the right lane's centre, the left lane's
    assert y[-1] == pytest.approx(target, abs=0.05)
    assert np.all(np.diff(y) >= -1e-9)  # one sweep across
    leave = np.argmax(y > start + 0.05)
    arrive = np.argmax(y > target - 0.3)  # the box centre lags the front while the body turns back
    seconds = (arrive - leave) * 0.1
    assert seconds > 1.5 and seconds == pytest.approx(CHANGE, abs=0.3)
    # the recorded heading turns toward the new lane while the car crosses (SUMO's body angle)
    assert np.all(heading[leave:arrive] > 0.02) and abs(heading[0]) < 1e-6


def test_scoring_sees_a_collision_with_a_car_half_way_across(cut_in_log):
    center, _ = _cutter(cut_in_log)
    nc = episode_metrics(cut_in_log).results["nc"]
    assert nc.value[0] == 0.0  # the ego's front edge hits it: at fault
    step = int(nc.first_step[0])
    across = center[step, 1] - center[0, 1]
    assert 0.5 < across < LANE_WIDTH - 0.5  # the hit comes while the car straddles the two lanes


@pytest.fixture(scope="module")
def expert_lane_change_log(tmp_path_factory):
    """SUMO's own driver (the expert) at 12 m/s in the right lane of a straight two-lane road, a parked car 80 m
    ahead in its lane: it changes to the left lane to pass."""
    tmp = tmp_path_factory.mktemp("expert_lane_change")
    family = {
        "family": "expert_pass", "description": "d", "tests": "t", "duration": 8.0,
        "network": {"plain": {"nodes": [{"id": "W", "x": 0.0, "y": 0.0}, {"id": "E", "x": 400.0, "y": 0.0}],
                              "edges": [{"id": "WE", "from": "W", "to": "E", "lanes": 2, "speed": 13.9}]}},
        "ego": {"route": ["WE"], "position": 50.0, "lane": 0, "speed": 12.0},
        "actors": [{"id": "parked", "kind": "parked", "route": ["WE"], "position": 130.0, "lane": 0}],
    }
    return _episode(tmp, family, "expert")


def test_the_expert_changes_lanes_as_a_person_does(expert_lane_change_log):
    """Sideways at most LATERAL_SPEED_FACTOR times the speed, ramping at most LATERAL_ACCELERATION (SUMO alone
    jumps to lane width / duration on the first step and stops dead on the last), over 4 s or more."""
    states = expert_lane_change_log.ego_states
    front_y = states[:, 1] + PACIFICA.front * np.sin(states[:, 2])  # SUMO's own position: the front bumper
    right, left = -1.5 * LANE_WIDTH, -0.5 * LANE_WIDTH  # lane centres (SUMO lays lanes right of the edge's line)
    assert front_y[0] == pytest.approx(right, abs=0.05) and front_y[-1] == pytest.approx(left, abs=0.05)
    lateral_speed = np.diff(front_y) / STEP
    assert np.all(lateral_speed >= -1e-9)  # one sweep across
    assert np.all(lateral_speed <= LATERAL_SPEED_FACTOR * states[:-1, 3] + 1e-6)
    moving = np.flatnonzero(lateral_speed > 1e-6)
    assert lateral_speed[moving[0]] <= LATERAL_ACCELERATION * STEP + 1e-3  # starts from rest, not at 1.07 m/s
    # ramps up and down (the front bumper's y also carries the body's turn, hence the margin): SUMO alone steps by 1.07
    assert np.abs(np.diff(lateral_speed)).max() <= 2.0 * LATERAL_ACCELERATION * STEP
    assert (moving[-1] - moving[0] + 1) * STEP >= 4.0
