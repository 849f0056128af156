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
    path = tmp / "families" / "cut_in_short.yaml"
    path.parent.mkdir()
    path.write_text(yaml.safe_dump(family))
    built = build(load_spec(path, seed=1), path.parent, tmp / "cache")
    return run_episode(built, make_policy("constant_velocity"))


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
