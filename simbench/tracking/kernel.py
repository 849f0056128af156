"""The tracker's inner loop, compiled with numba.

Each control step is a few dozen scalar operations per proposal; as numpy calls on ``(G,)`` arrays
that costs about 150 us a step in interpreter overhead alone (6 ms for a 4 s plan, whatever G), so
the loop is compiled instead. The formulas are nuPlan's; see :mod:`simbench.tracking` for the model.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Parameter vector layout (kept flat so the kernel has one signature).
P_Q_LON, P_R_LON, P_Q_E, P_Q_H, P_Q_D, P_R_LAT, P_HORIZON, P_STOP_GAIN, P_STOP_V = range(9)
P_WHEEL_BASE, P_MAX_STEER, P_TAU_ACCEL, P_TAU_STEER, P_STEP, P_RATE_PENALTY, P_INIT_PENALTY = range(9, 16)
NUM_PARAMS = 16

X, Y, H, VX, VY, AX, AY, STEER, STEER_RATE, YAW_RATE, YAW_ACC = range(11)


@njit(cache=True, inline="always")
def _wrap(angle: float) -> float:
    wrapped = (angle + math.pi) % (2.0 * math.pi) - math.pi
    return wrapped - 2.0 * math.pi if wrapped >= math.pi else wrapped


@njit(cache=True, error_model="numpy")
def simulate(reference, cos_heading, sin_heading, operator, start, p):
    """States ``(G, T, 11)`` tracking ``reference`` ``(G, T, 3)`` from ``start`` ``(G, 11)``, in one call: the
    displacements projected on the headings (``cos_heading``, ``sin_heading``: ``(G, T-1)``, as
    :func:`~simbench.tracking.profiles.projected_displacements` does), the speed filter ``operator``, the
    curvature fit and the tracking loop."""
    g_count, t_count = reference.shape[0], reference.shape[1]
    projected = np.empty((g_count, t_count - 1))
    for g in range(g_count):
        for k in range(t_count - 1):
            dx = reference[g, k + 1, 0] - reference[g, k, 0]
            dy = reference[g, k + 1, 1] - reference[g, k, 1]
            projected[g, k] = dx * cos_heading[g, k] + dy * sin_heading[g, k]
    speeds = filter_rows(projected, operator)
    return track(reference, speeds, fit_curvatures(reference, speeds, p), start, p)


@njit(cache=True, error_model="numpy")
def filter_rows(x: np.ndarray, operator: np.ndarray) -> np.ndarray:
    """``x @ operator.T`` for ``x`` (G, M), summed in a fixed order so each row's result is the same
    whatever the batch size (a BLAS matmul changes its summation order with the shape)."""
    g_count, m = x.shape
    out = np.zeros((g_count, operator.shape[0]))
    for g in range(g_count):
        for j in range(operator.shape[0]):
            acc = 0.0
            for k in range(m):
                acc += operator[j, k] * x[g, k]
            out[g, j] = acc
    return out


@njit(cache=True, error_model="numpy")
def fit_curvatures(reference: np.ndarray, speeds: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Curvatures ``(G, M)`` minimising nuPlan's curvature-rate penalised fit, by a tridiagonal solve."""
    g_count, m = speeds.shape
    dt = p[P_STEP]
    lam = p[P_RATE_PENALTY] / (dt * dt)
    out = np.empty((g_count, m))
    diag = np.empty(m)
    upper = np.empty(m)
    rhs = np.empty(m)
    for g in range(g_count):
        for k in range(m):
            vdt = speeds[g, k] * dt
            dpsi = _wrap(reference[g, k + 1, 2] - reference[g, k, 2])
            diag[k] = vdt * vdt + lam * ((k > 0) + (k < m - 1))
            upper[k] = -lam
            rhs[k] = vdt * dpsi
        diag[0] += p[P_INIT_PENALTY]
        # Thomas algorithm (symmetric tridiagonal, positive definite).
        for k in range(1, m):
            w = upper[k - 1] / diag[k - 1]
            diag[k] -= w * upper[k - 1]
            rhs[k] -= w * rhs[k - 1]
        out[g, m - 1] = rhs[m - 1] / diag[m - 1]
        for k in range(m - 2, -1, -1):
            out[g, k] = (rhs[k] - upper[k] * out[g, k + 1]) / diag[k]
    return out


@njit(cache=True, error_model="numpy")
def track(reference: np.ndarray, speeds: np.ndarray, curvatures: np.ndarray, start: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Simulated states ``(G, T, 11)`` tracking ``reference`` ``(G, T, 3)`` from ``start`` ``(G, 11)``."""
    g_count, t_count = reference.shape[0], reference.shape[1]
    m = speeds.shape[1]
    horizon = int(p[P_HORIZON])
    dt = p[P_STEP]
    b_lon = horizon * dt
    lon_gain = b_lon * p[P_Q_LON] / (b_lon * p[P_Q_LON] * b_lon + p[P_R_LON])
    states = np.zeros((g_count, t_count, 11))
    a = np.empty(horizon)
    b = np.empty(horizon)
    c = np.empty(horizon)
    for g in range(g_count):
        states[g, 0] = start[g]
        for i in range(t_count - 1):
            s = states[g, i]
            ref_idx = min(i + horizon, m - 1)
            v_ref = speeds[g, ref_idx]
            v = s[VX]
            if v_ref <= p[P_STOP_V] and v <= p[P_STOP_V]:
                accel_cmd = -p[P_STOP_GAIN] * (v - v_ref)
                rate_cmd = 0.0
            else:
                accel_cmd = -lon_gain * (v - v_ref)
                rate_cmd = _lateral_command(s, reference[g, i], accel_cmd, curvatures[g], i, ref_idx, a, b, c, p)
            _propagate(s, states[g, i + 1], accel_cmd, rate_cmd, p)
    return states


@njit(cache=True, inline="always")
def _lateral_command(s, ref_pose, accel_cmd, curvature, i, ref_idx, a, b, c, p) -> float:
    """Steering-rate command from the one-step lateral LQR over the linearised horizon.

    nuPlan multiplies ``horizon`` matrices S_k = I + a_k E01 + b_k E12 (a_k = v_k dt, b_k = v_k dt / L)
    with affine terms c_k = -v_k kappa_k dt on the heading error. Products of three or more strictly
    upper-triangular 3x3 matrices vanish, so the product and the input/affine sums reduce to the
    suffix sums below.
    """
    horizon = a.shape[0]
    dt = p[P_STEP]
    wheel_base = p[P_WHEEL_BASE]
    dx = s[X] - ref_pose[0]
    dy = s[Y] - ref_pose[1]
    sin_h, cos_h = math.sin(ref_pose[2]), math.cos(ref_pose[2])
    e0 = -dx * sin_h + dy * cos_h
    h0 = _wrap(s[H] - ref_pose[2])
    d0 = s[STEER]
    for k in range(horizon):
        v_k = s[VX] + accel_cmd * dt * k
        kappa = curvature[min(i + k, ref_idx)]
        a[k] = v_k * dt
        b[k] = v_k * dt / wheel_base
        c[k] = -v_k * kappa * dt
    sum_a = 0.0
    sum_b = 0.0
    sum_c = 0.0
    a_after = 0.0  # sum_{k > m} a_k, built from the end
    b_after = 0.0
    ab_after = 0.0  # sum_{m < j < k} a_k b_j
    product_02 = 0.0  # (E02 entry of the full product) = sum_{j < k} a_k b_j
    affine_e = 0.0  # sum_m c_m * a_after(m)
    input_e = 0.0  # sum_m ab_after(m)
    input_h = 0.0  # sum_m b_after(m)
    for k in range(horizon - 1, -1, -1):
        input_e += ab_after
        input_h += b_after
        affine_e += c[k] * a_after
        product_02 += b[k] * a_after
        ab_after += b[k] * a_after
        a_after += a[k]
        b_after += b[k]
        sum_a += a[k]
        sum_b += b[k]
        sum_c += c[k]
    e_pred = e0 + sum_a * h0 + product_02 * d0 + affine_e
    h_pred = _wrap(h0 + sum_b * d0 + sum_c)
    d_pred = _wrap(d0)
    b_e = dt * input_e
    b_h = dt * input_h
    b_d = dt * horizon
    numerator = b_e * p[P_Q_E] * e_pred + b_h * p[P_Q_H] * h_pred + b_d * p[P_Q_D] * d_pred
    denominator = b_e * p[P_Q_E] * b_e + b_h * p[P_Q_H] * b_h + b_d * p[P_Q_D] * b_d + p[P_R_LAT]
    return -numerator / denominator


@njit(cache=True, inline="always")
def _propagate(s, out, accel_cmd, rate_cmd, p) -> None:
    """One Euler step of nuPlan's kinematic bicycle with first-order command lags, written into ``out``."""
    dt = p[P_STEP]
    wheel_base = p[P_WHEEL_BASE]
    max_steer = p[P_MAX_STEER]
    steering = s[STEER]
    new_accel = s[AX] + dt / (dt + p[P_TAU_ACCEL]) * (accel_cmd - s[AX])
    ideal_steering = steering + dt * rate_cmd
    new_steering = steering + dt / (dt + p[P_TAU_STEER]) * (ideal_steering - steering)
    steering_rate = (new_steering - steering) / dt
    v = s[VX]
    out[X] = s[X] + dt * v * math.cos(s[H])
    out[Y] = s[Y] + dt * v * math.sin(s[H])
    out[H] = _wrap(s[H] + dt * v * math.tan(steering) / wheel_base)
    out[VX] = v + dt * new_accel
    out[VY] = 0.0
    out[AX] = new_accel
    out[AY] = 0.0
    out[STEER] = min(max(steering + dt * steering_rate, -max_steer), max_steer)
    out[STEER_RATE] = steering_rate
    out[YAW_RATE] = out[VX] * math.tan(out[STEER]) / wheel_base
    out[YAW_ACC] = (out[YAW_RATE] - s[YAW_RATE]) / dt
