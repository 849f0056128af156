"""The expert's motion as a person's: its speed ahead of curves (simbench.sim.expert_speed) and its yaw rates."""

from __future__ import annotations

import numpy as np
import pytest

from simbench.sim.episode import with_smoothed_yaw
from simbench.sim.expert_speed import (
    DECELERATION,
    MAX_LATERAL_ACCELERATION,
    MAX_YAW_RATE,
    NO_LIMIT,
    curve_speeds,
    speed_cap,
)
from simbench.states import STATE_SIZE, STEP
from simbench.states import StateIndex as S


def _straight_arc_straight(radius: float) -> np.ndarray:
    """50 m east, a 90-degree left turn of ``radius``, 50 m north: a dense polyline (0.25 m)."""
    run = np.arange(0.0, 50.0, 0.25)
    theta = np.arange(0.0, np.pi / 2, 0.25 / radius)
    first = np.stack([run - 50.0, np.zeros_like(run)], axis=1)
    turn = np.stack([radius * np.sin(theta), radius * (1 - np.cos(theta))], axis=1)
    last = np.stack([np.full_like(run, radius), radius + run], axis=1)
    return np.vstack([first, turn, last])


@pytest.mark.parametrize("radius", [8.0, 15.0, 40.0])
def test_curve_speed_is_the_turn_rate_and_lateral_bound_of_the_radius(radius):
    arc, speed = curve_speeds(_straight_arc_straight(radius))
    want = min(MAX_YAW_RATE * radius, np.sqrt(MAX_LATERAL_ACCELERATION * radius))
    # the chord between the bumpers turns at the arc's rate once the whole body is on it
    assert speed.min() == pytest.approx(want, rel=0.05)
    assert speed[arc < 20.0].min() == NO_LIMIT and speed[arc > 50.0 + radius * np.pi / 2 + 10.0].min() == NO_LIMIT


def test_speed_cap_brakes_at_the_comfortable_deceleration():
    arc, speed = curve_speeds(_straight_arc_straight(10.0))
    slowest = int(np.argmin(speed))
    assert speed_cap(arc, speed, arc[slowest]) == pytest.approx(speed[slowest])
    curve_start = arc[np.flatnonzero(speed < NO_LIMIT)[0]]
    before = [speed_cap(arc, speed, curve_start - d) for d in (40.0, 30.0, 20.0, 10.0, 0.0)]
    assert np.all(np.diff(before) < 0)  # slower and slower on the way in
    for d, cap in zip((40.0, 30.0, 20.0, 10.0), before):
        ahead = arc >= curve_start  # the whole curve lies ahead: its lowest braking-distance speed
        want = np.sqrt(speed[ahead] ** 2 + 2 * DECELERATION * (arc[ahead] - (curve_start - d))).min()
        assert cap == pytest.approx(want)
    assert speed_cap(arc, speed, -45.0, horizon=20.0) == NO_LIMIT  # nothing within the horizon


def test_a_short_or_straight_route_has_no_limit():
    assert curve_speeds(np.array([[0.0, 0.0], [3.0, 0.0]]))[1].tolist() == [NO_LIMIT]
    assert np.all(curve_speeds(np.array([[0.0, 0.0], [100.0, 0.0]]))[1] == NO_LIMIT)


def test_smoothed_yaw_keeps_a_steady_turn_and_removes_vertex_spikes():
    t = np.arange(60) * STEP
    states = np.zeros((60, STATE_SIZE))
    states[:, S.VELOCITY_X] = 8.0
    states[:, S.HEADING] = 0.3 * t  # a steady turn at 0.3 rad/s
    out = with_smoothed_yaw(states)
    assert np.allclose(out[:, S.ANGULAR_VELOCITY], 0.3) and np.allclose(out[:, S.ANGULAR_ACCELERATION], 0.0, atol=1e-9)
    assert np.allclose(np.tan(out[:, S.STEERING_ANGLE]) * 8.0 / 3.089, 0.3)
    stepped = states.copy()
    stepped[:, S.HEADING] = 0.3 * np.floor(t / 0.3) * 0.3  # the same turn in 0.09 rad steps every 0.3 s (polyline)
    raw = np.diff(np.diff(stepped[:, S.HEADING]) / STEP) / STEP  # finite differences: spikes of 9 rad/s^2
    smooth = with_smoothed_yaw(stepped)[:, S.ANGULAR_ACCELERATION]
    assert np.abs(raw).max() > 8.0 and np.abs(smooth).max() < 0.5 * np.abs(raw).max()
    assert np.array_equal(with_smoothed_yaw(stepped)[:, S.HEADING], stepped[:, S.HEADING])  # heading untouched
