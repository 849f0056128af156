"""The ego simulator (LQR tracker + kinematic bicycle) against closed-loop expectations and a slow oracle.

The oracle below is a literal transcription of NAVSIM's ``BatchLQRTracker``,
``batch_lqr_utils.get_velocity_curvature_profiles_with_derivatives_from_poses`` and
``BatchKinematicBicycleModel`` (NAVSIM's ``navsim/planning/simulation/planner/pdm_planner/simulation/``; they equal nuPlan's):
regularised least squares solved with ``np.linalg.pinv`` on the matrices nuPlan builds, the 10-step
matrix-product recursion for the lateral system, the one-step LQR solves, the stopping P controller and
the bicycle with first-order command lags. The library uses a closed form for the speed filter, a
tridiagonal solve for the curvatures and suffix sums for the lateral recursion, so agreement to 1e-8 is
what this file checks.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from simbench.states import PACIFICA, STATE_SIZE, StateIndex
from simbench.tracking import Tracker, initial_state
from simbench.trajectory import Trajectory, resample_plan

NUPLAN = Tracker(speed_regulariser="nuplan")  # the oracle below transcribes nuPlan's fit

DT = 0.1
WHEEL_BASE = PACIFICA.wheel_base  # 3.089 m
X, Y, H, VX, VY, AX, AY, STEER, STEER_RATE, YAW_RATE, YAW_ACC = range(11)

ORACLE_TOL = 1e-8


# --------------------------------------------------------------------------------------------------
# Oracle: NAVSIM's BatchLQRTracker and BatchKinematicBicycleModel, transcribed literally (slow).
# --------------------------------------------------------------------------------------------------


def normalize_angle(angle):
    """NAVSIM's pdm_geometry_utils.normalize_angle."""
    return np.arctan2(np.sin(angle), np.cos(angle))


def principal_value(angle, min_=-np.pi):
    """nuPlan's nuplan.common.geometry.compute.principal_value."""
    return (angle - min_) % (2 * np.pi) + min_


def batch_matmul(a, b):
    return np.einsum("bij, bjk -> bik", a, b)


def generate_profile_from_initial_condition_and_derivatives(initial_condition, derivatives, discretization_time):
    cumsum = np.cumsum(derivatives * discretization_time, axis=-1)
    return initial_condition[..., None] + np.pad(cumsum, [(0, 0), (1, 0)], mode="constant")


def make_banded_difference_matrix(number_rows):
    """nuPlan's tracker_utils._make_banded_difference_matrix: row k maps [x_1 ... x_N] to x_{k+2} - x_{k+1}."""
    banded_matrix = -1.0 * np.eye(number_rows + 1, dtype=np.float64)[:-1, :]
    for ind in range(len(banded_matrix)):
        banded_matrix[ind, ind + 1] = 1.0
    return banded_matrix


def make_banded_difference_matrix_navsim(number_rows):
    """NAVSIM's batch_lqr_utils._make_banded_difference_matrix, verbatim.

    The second slice assignment overwrites the first, so this is -I with a single +1 in the last row's
    last column, not a difference matrix: NAVSIM's "jerk" penalty is a penalty on a_1 ... a_{M-3}.
    """
    banded_matrix = np.zeros((number_rows, number_rows + 1), dtype=np.float64)
    eye = np.eye(number_rows, dtype=np.float64)
    banded_matrix[:, 1:] = eye
    banded_matrix[:, :-1] = -eye
    return banded_matrix


def fit_initial_velocity_and_acceleration_profile(
    xy_displacements, heading_profile, discretization_time, jerk_penalty, banded=make_banded_difference_matrix
):
    num_displacements = xy_displacements.shape[1]
    batch_size = heading_profile.shape[0]
    y = xy_displacements.reshape(batch_size, -1)  # [dx_0, dy_0, dx_1, dy_1, ...]
    headings = np.array(heading_profile, dtype=np.float64)
    a_column = np.zeros(y.shape, dtype=np.float64)
    a_column[:, 0::2] = np.cos(headings)
    a_column[:, 1::2] = np.sin(headings)
    # Displacement k: column 0 = dt * (cos h_k, sin h_k), columns 1..k = dt^2 * (cos h_k, sin h_k).
    A = np.repeat(a_column[..., None] * discretization_time**2, num_displacements, axis=2)
    A[..., 0] = a_column * discretization_time
    upper_triangle_mask = np.triu(np.ones((num_displacements, num_displacements), dtype=bool), k=1)
    upper_triangle_mask = np.repeat(upper_triangle_mask, 2, axis=0)
    A[:, upper_triangle_mask] = 0.0
    # Jerk penalty on differences of consecutive accelerations (zero first column: v0 is not penalised).
    banded_matrix = banded(num_displacements - 2)
    R = np.block([np.zeros((len(banded_matrix), 1)), banded_matrix])
    R = np.repeat(R[None, ...], batch_size, axis=0)
    A_T, R_T = np.transpose(A, (0, 2, 1)), np.transpose(R, (0, 2, 1))
    intermediate_solution = batch_matmul(np.linalg.pinv(batch_matmul(A_T, A) + jerk_penalty * batch_matmul(R_T, R)), A_T)
    x = np.einsum("bij, bj -> bi", intermediate_solution, y)
    return x[:, 0], x[:, 1:]


def fit_initial_curvature_and_curvature_rate_profile(
    heading_displacements, velocity_profile, discretization_time, curvature_rate_penalty, initial_curvature_penalty=1e-10
):
    y = heading_displacements
    batch_dim, dim = y.shape
    A = np.repeat(np.tri(dim, dtype=np.float64)[None, ...], batch_dim, axis=0)  # lower-triangular ones
    A[:, :, 0] = velocity_profile * discretization_time
    velocity = velocity_profile * discretization_time**2
    A[:, 1:, 1:] *= velocity[:, None, 1:].transpose(0, 2, 1)  # rows >= 1 scaled by v_row * dt^2
    Q = curvature_rate_penalty * np.eye(dim)
    Q[0, 0] = initial_curvature_penalty
    A_T = A.transpose(0, 2, 1)
    intermediate = batch_matmul(np.linalg.pinv(batch_matmul(A_T, A) + Q), A_T)
    x = np.einsum("bij,bj->bi", intermediate, y)
    return x[:, 0], x[:, 1:]


def velocity_curvature_profiles(
    discretization_time, poses, jerk_penalty, curvature_rate_penalty, banded=make_banded_difference_matrix
):
    pose_differences = np.diff(poses, axis=1)
    xy_displacements = pose_differences[..., :2]
    heading_displacements = normalize_angle(pose_differences[..., 2])
    v0, accel = fit_initial_velocity_and_acceleration_profile(
        xy_displacements, poses[:, :-1, 2], discretization_time, jerk_penalty, banded
    )
    velocity_profile = generate_profile_from_initial_condition_and_derivatives(v0, accel, discretization_time)
    k0, k_rate = fit_initial_curvature_and_curvature_rate_profile(
        heading_displacements, velocity_profile, discretization_time, curvature_rate_penalty
    )
    curvature_profile = generate_profile_from_initial_condition_and_derivatives(k0, k_rate, discretization_time)
    return velocity_profile, curvature_profile


class OracleLQRTracker:
    """BatchLQRTracker with nuPlan's defaults."""

    def __init__(self, banded=make_banded_difference_matrix):
        self.banded = banded
        self.q_longitudinal, self.r_longitudinal = 10.0, 1.0
        self.q_lateral, self.r_lateral = np.diag([1.0, 10.0, 0.0]), np.diag([1.0])
        self.dt, self.horizon = DT, 10
        self.wheel_base = WHEEL_BASE
        self.jerk_penalty, self.curvature_rate_penalty = 1e-4, 1e-2
        self.stopping_gain, self.stopping_velocity = 0.5, 0.2

    def update(self, proposal_states):
        self.proposal_states = proposal_states
        self.velocity_profile, self.curvature_profile = velocity_curvature_profiles(
            self.dt, proposal_states[..., :3], self.jerk_penalty, self.curvature_rate_penalty, self.banded
        )

    def track_trajectory(self, index, initial_states):
        batch_size = len(initial_states)
        # Initial velocity and lateral state, against the reference pose at the current index.
        ref = self.proposal_states[:, index]
        x_errors = initial_states[:, X] - ref[:, X]
        y_errors = initial_states[:, Y] - ref[:, Y]
        heading_references = ref[:, H]
        lateral_errors = -x_errors * np.sin(heading_references) + y_errors * np.cos(heading_references)
        heading_errors = normalize_angle(initial_states[:, H] - heading_references)
        initial_velocity = initial_states[:, VX]
        initial_lateral = np.stack([lateral_errors, heading_errors, initial_states[:, STEER]], axis=-1)
        # Reference velocity and curvature profile.
        _, num_poses = self.velocity_profile.shape
        reference_idx = min(index + self.horizon, num_poses - 1)
        reference_velocities = self.velocity_profile[:, reference_idx]
        curvature_profiles = np.zeros((batch_size, self.horizon))
        reference_length = reference_idx - index
        curvature_profiles[:, 0:reference_length] = self.curvature_profile[:, index:reference_idx]
        if reference_length < self.horizon:
            curvature_profiles[:, reference_length:] = self.curvature_profile[:, reference_idx, None]

        accel_cmds = np.zeros(batch_size)
        steering_rate_cmds = np.zeros(batch_size)
        stop = (reference_velocities <= self.stopping_velocity) & (initial_velocity <= self.stopping_velocity)
        # 1. Stopping P controller, zero steering rate.
        accel_cmds[stop] = -self.stopping_gain * (initial_velocity[stop] - reference_velocities[stop])
        steering_rate_cmds[stop] = 0.0
        # 2. Longitudinal one-step LQR: v_N = v_0 + (N dt) a.
        go = ~stop
        A_lon = np.ones(go.sum())
        B_lon = np.full(go.sum(), self.horizon * self.dt)
        g_lon = np.zeros(go.sum())
        state_error_zero_input = A_lon * initial_velocity[go] + g_lon - reference_velocities[go]
        inverse = -1 / (B_lon * self.q_longitudinal * B_lon + self.r_longitudinal)
        accel_cmds[go] = inverse * B_lon * self.q_longitudinal * state_error_zero_input
        # 3. Lateral LQR over the 10-step linear time-varying system.
        velocity_profiles = generate_profile_from_initial_condition_and_derivatives(
            initial_velocity[go], np.repeat(accel_cmds[go, None], self.horizon, axis=-1), self.dt
        )[:, : self.horizon]
        steering_rate_cmds[go] = self.lateral_lqr(initial_lateral[go], velocity_profiles, curvature_profiles[go])
        return accel_cmds, steering_rate_cmds

    def lateral_lqr(self, initial_lateral, velocity_profile, curvature_profile):
        batch_dim = velocity_profile.shape[0]
        n = 3
        eye = np.eye(n)
        in_matrix = np.zeros((n, 1))
        in_matrix[2] = self.dt
        S = np.tile(eye[None, None, ...], [self.horizon, batch_dim, 1, 1])
        S[:, :, 0, 1] = velocity_profile.T * self.dt
        S[:, :, 1, 2] = velocity_profile.T * self.dt / self.wheel_base
        affine = np.zeros((self.horizon, batch_dim, n))
        affine[:, :, 1] = -velocity_profile.T * curvature_profile.T * self.dt
        A = np.tile(eye[None, ...], [batch_dim, 1, 1])
        B = np.zeros((batch_dim, n, 1))
        g = np.zeros((batch_dim, n))
        for S_k, c_k in zip(S, affine):  # A <- S_k A, B <- S_k B + B0, g <- S_k g + c_k
            A = np.einsum("bij, bjk -> bik", S_k, A)
            B = np.einsum("bij, bjk -> bik", S_k, B) + in_matrix
            g = np.einsum("bij, bj  -> bi", S_k, g) + c_k
        Q, R = self.q_lateral, self.r_lateral
        BT = B.transpose(0, 2, 1)
        state_error_zero_input = np.einsum("bij, bj -> bi", A, initial_lateral) + g
        angle = state_error_zero_input[..., [1, 2]]
        state_error_zero_input[..., [1, 2]] = np.arctan2(np.sin(angle), np.cos(angle))
        BT_x_Q = np.einsum("bij, jk -> bik", BT, Q)
        Inv = -1 / (np.einsum("bij, bji -> bi", BT_x_Q, B) + R)
        Tail = np.einsum("bij, bj -> bi", BT_x_Q, state_error_zero_input)
        return np.squeeze(Inv * Tail, axis=-1)


class OracleBicycle:
    """BatchKinematicBicycleModel (rear axle, Euler, command lags 0.2 s / 0.05 s, |steer| <= pi/3)."""

    def __init__(self):
        self.wheel_base, self.max_steering_angle = WHEEL_BASE, np.pi / 3
        self.accel_time_constant, self.steering_angle_time_constant = 0.2, 0.05

    def get_state_dot(self, states):
        state_dots = np.zeros(states.shape)
        v = states[:, VX]
        state_dots[:, X] = v * np.cos(states[:, H])
        state_dots[:, Y] = v * np.sin(states[:, H])
        state_dots[:, H] = v * np.tan(states[:, STEER]) / self.wheel_base
        state_dots[:, [VX, VY]] = states[:, [AX, AY]]
        state_dots[:, [AX, AY]] = 0.0
        state_dots[:, STEER] = states[:, STEER_RATE]
        return state_dots

    def update_commands(self, states, accel_cmd, steering_rate_cmd, dt):
        propagating = copy.deepcopy(states)
        accel, steering = states[:, AX], states[:, STEER]
        ideal_steering = dt * steering_rate_cmd + steering
        updated_accel = dt / (dt + self.accel_time_constant) * (accel_cmd - accel) + accel
        updated_steering = dt / (dt + self.steering_angle_time_constant) * (ideal_steering - steering) + steering
        propagating[:, AX] = updated_accel
        propagating[:, AY] = 0.0
        propagating[:, STEER_RATE] = (updated_steering - steering) / dt
        return propagating

    def propagate_state(self, states, accel_cmd, steering_rate_cmd, dt):
        propagating = self.update_commands(states, accel_cmd, steering_rate_cmd, dt)
        out = copy.deepcopy(states)
        dot = self.get_state_dot(propagating)
        out[:, X] = states[:, X] + dot[:, X] * dt
        out[:, Y] = states[:, Y] + dot[:, Y] * dt
        out[:, H] = principal_value(states[:, H] + dot[:, H] * dt)
        out[:, VX] = states[:, VX] + dot[:, VX] * dt
        out[:, VY] = 0.0
        out[:, STEER] = np.clip(propagating[:, STEER] + dot[:, STEER] * dt, -self.max_steering_angle, self.max_steering_angle)
        out[:, YAW_RATE] = out[:, VX] * np.tan(out[:, STEER]) / self.wheel_base
        out[:, [AX, AY]] = dot[:, [VX, VY]]
        out[:, YAW_ACC] = (out[:, YAW_RATE] - states[:, YAW_RATE]) / dt
        out[:, STEER_RATE] = dot[:, STEER]
        return out


def oracle_simulate(reference, start, banded=make_banded_difference_matrix):
    """PDMSimulator.simulate_proposals: states (G, T, 11) from reference poses (G, T, 3) and start (G, 11)."""
    tracker, model = OracleLQRTracker(banded), OracleBicycle()
    proposal_states = np.zeros(reference.shape[:2] + (STATE_SIZE,))
    proposal_states[..., :3] = reference
    tracker.update(proposal_states)
    states = np.zeros(proposal_states.shape)
    states[:, 0] = start
    for time_idx in range(1, reference.shape[1]):
        accel, rate = tracker.track_trajectory(time_idx - 1, states[:, time_idx - 1])
        states[:, time_idx] = model.propagate_state(states[:, time_idx - 1], accel, rate, DT)
    return states


# --------------------------------------------------------------------------------------------------
# Plans.
# --------------------------------------------------------------------------------------------------


def integrate_plan(speed, curvature, pose0=(0.0, 0.0, 0.0), substeps=20):
    """World poses (T, 3) every DT from speed(t) and curvature(t) callables, by fine midpoint integration."""
    T = len(speed)
    x, y, h = pose0
    out = [(x, y, h)]
    for k in range(T - 1):
        for j in range(substeps):
            frac = (j + 0.5) / substeps
            v = speed[k] + (speed[k + 1] - speed[k]) * frac
            kap = curvature[k] + (curvature[k + 1] - curvature[k]) * frac
            step = DT / substeps
            hm = h + 0.5 * v * kap * step
            x += v * np.cos(hm) * step
            y += v * np.sin(hm) * step
            h += v * kap * step
        out.append((x, y, h))
    poses = np.array(out)
    poses[:, 2] = (poses[:, 2] + np.pi) % (2 * np.pi) - np.pi  # as resample_plan leaves them: wrapped
    return poses


def circle_plan(radius, speed, num_states):
    t = np.arange(num_states) * DT
    th = speed * t / radius
    return np.stack([radius * np.sin(th), radius * (1 - np.cos(th)), th], axis=-1)


def random_plan(rng, kind, num_states=41):
    """A smooth random plan and a start state near its first pose."""
    t = np.arange(num_states) * DT
    if kind == "straight":
        v = np.full(num_states, rng.uniform(1.0, 20.0)) + rng.uniform(-0.5, 0.5) * t
        kap = np.zeros(num_states)
        v0 = v[0] + rng.uniform(-1, 1)
    elif kind == "curved":
        v = rng.uniform(4.0, 15.0) + rng.uniform(-1.0, 1.0) * t
        kap = rng.uniform(-0.05, 0.05) + rng.uniform(-0.04, 0.04) * np.sin(rng.uniform(0.5, 2.0) * t + rng.uniform(0, 6))
        v0 = v[0] + rng.uniform(-0.5, 0.5)
    elif kind == "braking":
        v_start, decel = rng.uniform(3.0, 12.0), rng.uniform(1.5, 5.0)
        v = np.maximum(v_start - decel * t, 0.0)
        kap = np.full(num_states, rng.uniform(-0.02, 0.02))
        v0 = v_start
    elif kind == "from_rest":
        wait, accel = rng.uniform(1.2, 2.5), rng.uniform(0.5, 3.0)  # stopping controller first, then LQR
        v = np.maximum(t - wait, 0.0) * accel
        kap = np.full(num_states, rng.uniform(-0.03, 0.03))
        v0 = 0.0
    else:
        raise ValueError(kind)
    pose0 = (rng.uniform(-100, 100), rng.uniform(-100, 100), rng.uniform(-np.pi, np.pi))
    reference = integrate_plan(np.maximum(v, 0.0), kap, pose0)
    start = initial_state(
        reference[0] + np.array([rng.normal(0, 0.3), rng.normal(0, 0.3), rng.normal(0, 0.05)]),
        speed=max(v0, 0.0),
        acceleration=rng.uniform(-1.0, 1.0) if v0 > 0 else 0.0,
    )
    if kind == "curved":
        start[STEER] = rng.uniform(-0.1, 0.1)
        start[YAW_RATE] = start[VX] * np.tan(start[STEER]) / WHEEL_BASE
    return reference, start


KINDS = ["straight", "curved", "braking", "from_rest"]


# --------------------------------------------------------------------------------------------------
# Closed-loop behaviour.
# --------------------------------------------------------------------------------------------------


def test_straight_constant_speed():
    t = np.arange(41) * DT
    reference = np.stack([10.0 * t, np.zeros_like(t), np.zeros_like(t)], axis=-1)[None]
    states = Tracker().simulate(reference, initial_state(np.zeros(3), speed=10.0))[0]
    assert states.shape == (41, STATE_SIZE)
    assert np.abs(states[:, Y]).max() <= 0.01  # 1 cm lateral
    assert np.linalg.norm(states[-1, :2] - reference[0, -1, :2]) <= 0.05  # 5 cm final position
    assert np.abs(states[:, VX] - 10.0).max() <= 0.05
    assert np.abs(states[:, H]).max() <= 1e-3
    np.testing.assert_array_equal(states[0], initial_state(np.zeros(3), speed=10.0))


def test_straight_plan_any_heading():
    """The same plan rotated and moved gives the same motion in the plan's frame."""
    t = np.arange(41) * DT
    yaw, origin = 2.5, np.array([30.0, -12.0])
    c, s = np.cos(yaw), np.sin(yaw)
    reference = np.stack([origin[0] + 10 * t * c, origin[1] + 10 * t * s, np.full_like(t, yaw)], axis=-1)[None]
    states = Tracker().simulate(reference, initial_state(reference[0, 0], speed=10.0))[0]
    d = states[:, :2] - origin
    lateral = -d[:, 0] * s + d[:, 1] * c
    assert np.abs(lateral).max() <= 0.01
    assert np.linalg.norm(states[-1, :2] - reference[0, -1, :2]) <= 0.05


def test_constant_curvature_from_navsim_start():
    """R = 50 m at 10 m/s from NAVSIM's start state (zero steering): the lateral loop is slow.

    Measured (this implementation, checked against the oracle below): over 4 s the largest radial error
    is 0.770 m and the final position is 0.347 m off; over 15 s the radial error of the last 2 s is 0.042 m
    and the final yaw rate 0.2004 rad/s (v / R = 0.2). Tolerances sit 10-20 % above those figures; yaw rate
    within 0.005 rad/s of v / R.
    """
    radius, speed = 50.0, 10.0
    reference = circle_plan(radius, speed, 41)[None]
    states = Tracker().simulate(reference, initial_state(np.zeros(3), speed=speed))[0]
    radial = np.hypot(states[:, X], states[:, Y] - radius) - radius
    assert np.abs(radial).max() <= 0.85
    assert np.linalg.norm(states[-1, :2] - reference[0, -1, :2]) <= 0.40
    assert np.abs(states[:, VX] - speed).max() <= 0.05
    assert states[-1, YAW_RATE] > 0.1  # turning the right way; still converging at 4 s (0.150 rad/s)

    long = circle_plan(radius, speed, 151)[None]
    states = Tracker().simulate(long, initial_state(np.zeros(3), speed=speed))[0]
    radial = np.hypot(states[:, X], states[:, Y] - radius) - radius
    assert np.abs(radial[-20:]).max() <= 0.05
    assert abs(states[-1, YAW_RATE] - speed / radius) <= 0.005
    assert np.abs(states[-10:, YAW_RATE] - speed / radius).max() <= 0.005
    np.testing.assert_allclose(states[:, YAW_RATE], states[:, VX] * np.tan(states[:, STEER]) / WHEEL_BASE, rtol=0, atol=1e-12)


def test_constant_curvature_from_steady_state():
    """R = 50 m at 10 m/s starting with the steady-state steering angle atan(L / R).

    Measured: largest radial error 0.142 m, final position error 0.135 m, final yaw rate 0.1968 rad/s.
    """
    radius, speed = 50.0, 10.0
    reference = circle_plan(radius, speed, 41)[None]
    start = initial_state(np.zeros(3), speed=speed)
    start[STEER] = np.arctan(WHEEL_BASE / radius)
    start[YAW_RATE] = speed / radius
    states = Tracker().simulate(reference, start)[0]
    radial = np.hypot(states[:, X], states[:, Y] - radius) - radius
    assert np.abs(radial).max() <= 0.16
    assert np.linalg.norm(states[-1, :2] - reference[0, -1, :2]) <= 0.15
    assert abs(states[-1, YAW_RATE] - speed / radius) <= 0.005


def test_stopping_controller_stops():
    """From 0.15 m/s on a stationary plan the P controller (gain 0.5) brings the ego to rest, without reversing."""
    reference = np.zeros((1, 201, 3))  # 20 s standing still
    states = Tracker().simulate(reference, initial_state(np.zeros(3), speed=0.15))[0]
    assert np.all(states[:, VX] >= -1e-3)
    assert abs(states[-1, VX]) < 1e-3
    assert np.all(np.diff(states[:, VX]) <= 1e-12)  # decelerates monotonically
    assert np.all(states[:, STEER] == 0.0) and np.all(states[:, Y] == 0.0)
    # 0.15 m/s decaying at about 0.5 / s travels about 0.3 m.
    assert states[-1, X] == pytest.approx(0.3, abs=0.02)
    # Over NAVSIM's 4 s horizon: already well below the starting speed.
    assert states[40, VX] < 0.03


@pytest.mark.parametrize(
    "v_start, decel, num_states",
    [(5.0, 2.0, 41), (8.0, 4.0, 41), (10.0, 3.0, 81)],
)
def test_braking_plan_ends_nearly_stopped(v_start, decel, num_states):
    """Plans that brake to a stop and then stand: the ego ends below the 0.2 m/s stopping speed.

    (10 m/s at 3 m/s^2 ends at 0.41 m/s after 4 s, so that case runs 8 s: the tracker lags.)
    """
    t = np.arange(num_states) * DT
    stop_time = v_start / decel
    x = np.where(t < stop_time, v_start * t - 0.5 * decel * t**2, 0.5 * v_start * stop_time)
    reference = np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=-1)[None]
    states = Tracker().simulate(reference, initial_state(np.zeros(3), speed=v_start))[0]
    assert states[-1, VX] < 0.2
    assert np.all(states[:, VX] >= -1e-3)
    # The planned stop is overshot (no position feedback), but by a few metres at most.
    assert 0.0 <= states[-1, X] - x[-1] <= 3.0


def test_steering_is_limited_on_impossible_turn():
    """A U-turn of radius 1 m at 10 m/s, and a plan that spins on the spot: |steering| <= pi/3 throughout."""
    plans = [
        circle_plan(1.0, 10.0, 41),
        circle_plan(-2.0, 8.0, 41),
        np.stack([np.zeros(41), np.zeros(41), (np.arange(41) * 0.7 + np.pi) % (2 * np.pi) - np.pi], axis=-1),
    ]
    start = initial_state(np.zeros(3), speed=10.0)
    states = Tracker().simulate(np.stack(plans), start)
    assert np.all(np.abs(states[..., STEER]) <= np.pi / 3)
    assert np.isclose(np.abs(states[0, :, STEER]).max(), np.pi / 3)  # the limit is actually reached
    assert np.all(np.isfinite(states))
    assert np.all((states[..., H] >= -np.pi) & (states[..., H] <= np.pi))


@settings(max_examples=30, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), scale=st.floats(1.0, 60.0))
def test_steering_is_limited_on_random_wild_plans(seed, scale):
    rng = np.random.default_rng(seed)
    reference = np.zeros((4, 41, 3))
    reference[..., :2] = np.cumsum(rng.normal(0, scale / 10, (4, 41, 2)), axis=1)
    reference[..., 2] = rng.uniform(-np.pi, np.pi, (4, 41))
    start = initial_state(np.zeros(3), speed=float(rng.uniform(0, 30)))
    states = Tracker().simulate(reference, start)
    assert np.all(np.isfinite(states))
    assert np.all(np.abs(states[..., STEER]) <= np.pi / 3)


# --------------------------------------------------------------------------------------------------
# Oracle agreement and row independence.
# --------------------------------------------------------------------------------------------------


def test_oracle_sanity():
    """The oracle itself: a straight constant-speed plan is tracked exactly and fits v = 10, kappa = 0."""
    t = np.arange(41) * DT
    reference = np.stack([10.0 * t, np.zeros_like(t), np.zeros_like(t)], axis=-1)[None]
    v, k = velocity_curvature_profiles(DT, reference, 1e-4, 1e-2)
    np.testing.assert_allclose(v, 10.0, atol=1e-9)
    np.testing.assert_allclose(k, 0.0, atol=1e-12)
    states = oracle_simulate(reference, initial_state(np.zeros(3), speed=10.0)[None])
    np.testing.assert_allclose(states[0, :, X], 10.0 * t, atol=1e-9)
    # On a circle the fitted curvature is 1 / R away from the ends.
    v, k = velocity_curvature_profiles(DT, circle_plan(50.0, 10.0, 41)[None], 1e-4, 1e-2)
    np.testing.assert_allclose(k[0, 5:-5], 1 / 50.0, rtol=1e-3)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("seed", range(4))
def test_matches_nuplan_oracle(kind, seed):
    rng = np.random.default_rng(1000 * seed + KINDS.index(kind))
    reference, start = random_plan(rng, kind)
    got = NUPLAN.simulate(reference[None], start)
    want = oracle_simulate(reference[None], start[None])
    assert got.shape == want.shape
    err = np.abs(got - want).max(axis=(0, 1))
    assert np.all(err <= ORACLE_TOL), f"max |library - oracle| per field: {dict(zip([f.name for f in StateIndex], err))}"


def test_matches_nuplan_oracle_batch_and_special_cases():
    """A mixed batch in one call, plus the stopping branch and heading wrap-around at +-pi."""
    rng = np.random.default_rng(7)
    refs, starts = [], []
    for kind in KINDS * 2:
        r, s = random_plan(rng, kind)
        refs.append(r)
        starts.append(s)
    # Standing still then creeping: the stopping controller, then LQR.
    refs.append(np.zeros((41, 3)) + np.array([5.0, -3.0, 0.4]))
    starts.append(initial_state(np.array([5.0, -3.0, 0.4]), speed=0.15))
    # A turn through heading pi at 8 m/s.
    refs.append(integrate_plan(np.full(41, 8.0), np.full(41, 0.08), (0.0, 0.0, np.pi - 0.3)))
    starts.append(initial_state(refs[-1][0], speed=8.0))
    reference, start = np.stack(refs), np.stack(starts)
    got = NUPLAN.simulate(reference, start)
    want = oracle_simulate(reference, start)
    err = np.abs(got - want).max(axis=(0, 1))
    assert np.all(err <= ORACLE_TOL), f"max |library - oracle| per field: {dict(zip([f.name for f in StateIndex], err))}"
    # A longer horizon (8 s) too: the reference index saturates at the last speed.
    r, s = random_plan(rng, "curved", num_states=81)
    err = np.abs(NUPLAN.simulate(r[None], s) - oracle_simulate(r[None], s[None])).max()
    assert err <= ORACLE_TOL


def test_simulate_plan_matches_oracle_on_resampled_plan():
    """simulate_plan is simulate on the resampled plan (ego frame, 8 poses at 0.5 s)."""
    ego = np.array([12.0, -4.0, 2.9])
    t = np.arange(1, 9) * 0.5
    plan = Trajectory(np.stack([9.0 * t, 0.02 * (9.0 * t) ** 2, 0.04 * 9.0 * t], axis=-1))
    start = initial_state(ego, speed=9.0)
    got = NUPLAN.simulate_plan(plan, start)
    reference = resample_plan(plan, ego)
    want = oracle_simulate(reference, start[None])
    assert np.abs(got - want).max() <= ORACLE_TOL


def _mixed_batch(seed, repeats=3):
    rng = np.random.default_rng(seed)
    refs, starts = [], []
    for kind in KINDS * repeats:
        r, s = random_plan(rng, kind)
        refs.append(r)
        starts.append(s)
    return np.stack(refs), np.stack(starts)


def test_rows_are_independent():
    """Each row of a batch is bitwise what simulating that row alone gives (Tracker.simulate's docstring)."""
    reference, start = _mixed_batch(3)
    tracker = Tracker()
    batch = tracker.simulate(reference, start)
    differing = []
    for g in range(len(reference)):
        alone = tracker.simulate(reference[g : g + 1], start[g])[0]
        if not np.array_equal(batch[g], alone):
            differing.append((g, float(np.abs(batch[g] - alone).max())))
    assert not differing, f"rows differing from their single-row simulation (row, max |diff|): {differing}"


def test_rows_do_not_depend_on_batch_size():
    reference, start = _mixed_batch(5, repeats=10)  # 40 rows
    tracker = Tracker()
    batch = tracker.simulate(reference, start)
    for size in (2, 5, 17):
        part = tracker.simulate(reference[:size], start[:size])
        assert np.array_equal(part, batch[:size]), (
            f"first {size} rows simulated alone differ from the 40-row batch by up to {np.abs(part - batch[:size]).max():.3e}"
        )


def test_batch_permutation_and_shared_start():
    reference, start = _mixed_batch(3)
    tracker = Tracker()
    batch = tracker.simulate(reference, start)
    perm = np.random.default_rng(0).permutation(len(reference))
    np.testing.assert_array_equal(tracker.simulate(reference[perm], start[perm]), batch[perm])
    # A shared start state broadcasts like the same state repeated.
    shared = tracker.simulate(reference, start[0])
    np.testing.assert_array_equal(shared, tracker.simulate(reference, np.repeat(start[:1], len(reference), axis=0)))


# --------------------------------------------------------------------------------------------------
# NAVSIM's own batch code differs from nuPlan's in the speed fit; the default Tracker reproduces NAVSIM's.
# --------------------------------------------------------------------------------------------------


def test_navsim_banded_matrix_is_not_a_difference_matrix():
    """NAVSIM's batch_lqr_utils builds -I plus one +1 (its two slice assignments overlap); nuPlan's is a true difference."""
    navsim = make_banded_difference_matrix_navsim(4)
    nuplan = make_banded_difference_matrix(4)
    np.testing.assert_array_equal(nuplan @ np.array([1.0, 2.0, 4.0, 7.0, 11.0]), [1.0, 2.0, 3.0, 4.0])
    expected = -np.eye(4, 5)
    expected[3, 4] = 1.0
    np.testing.assert_array_equal(navsim, expected)


@pytest.mark.parametrize("kind", KINDS)
def test_matches_navsim_verbatim_oracle(kind):
    rng = np.random.default_rng(42 + KINDS.index(kind))
    reference, start = random_plan(rng, kind)
    got = Tracker().simulate(reference[None], start)
    want = oracle_simulate(reference[None], start[None], banded=make_banded_difference_matrix_navsim)
    assert np.abs(got - want).max() <= ORACLE_TOL
    # ...and the two regularisers really do give different states, so the test tells them apart.
    assert np.abs(NUPLAN.simulate(reference[None], start) - want).max() > 1e-4
