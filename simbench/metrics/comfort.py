"""Comfort: C (v1.1), HC (v2.2, with the ego's history) and EC (v2.2, two consecutive plans).

All signals are Savitzky-Golay filtered with scipy's ``savgol_filter`` (mode 'interp', even windows
allowed) and rounded to 8 decimals, as nuPlan's state extractors do. Bounds are strict.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numba import njit
from scipy.signal import savgol_filter

from simbench.geometry import unwrap_angles
from simbench.metrics.base import MetricResult
from simbench.scene.record import EgoHistory
from simbench.states import STEP
from simbench.states import StateIndex as S

DECIMALS = 8
LON_ACCEL = (-4.05, 2.40)  # [m/s^2]
MAX_LAT_ACCEL = 4.89  # [m/s^2]
MAX_JERK = 8.37  # [m/s^3]
MAX_LON_JERK = 4.13  # [m/s^3]
MAX_YAW_RATE = 0.95  # [rad/s]
MAX_YAW_ACCEL = 1.93  # [rad/s^2]
#: EC: RMS limits on the difference between two plans' signals (acceleration, jerk, yaw rate, yaw acceleration).
EC_LIMITS = (0.7, 0.5, 0.1, 0.1)
HISTORY_SPAN = 1.5  # [s]


@dataclass(frozen=True, slots=True)
class ComfortWindows:
    """Savitzky-Golay window lengths (samples); ``None`` means the whole sequence (NAVSIM v1.1's quirk)."""

    acceleration: int | None
    jerk_acceleration: int
    jerk: int | None
    yaw: int
    center_acceleration: bool  # v2.2: a_x taken at the box centre (nuPlan's get_acceleration_shifted)


V1_1_WINDOWS = ComfortWindows(acceleration=None, jerk_acceleration=8, jerk=None, yaw=5, center_acceleration=False)
V2_2_WINDOWS = ComfortWindows(acceleration=8, jerk_acceleration=8, jerk=15, yaw=5, center_acceleration=True)


@lru_cache(maxsize=64)
def savgol_operator(n: int, window: int, poly: int, deriv: int) -> np.ndarray:
    """The ``(n, n)`` matrix of scipy's ``savgol_filter(x, window, poly, deriv, delta=STEP, mode='interp')``.

    The filter is linear, so filtering the identity gives its matrix. Applying it as one matmul
    costs microseconds, where calling ``savgol_filter`` (which refits its coefficients) costs ~0.2 ms.
    """
    op = savgol_filter(np.eye(n), window, poly, deriv=deriv, delta=STEP, axis=0, mode="interp")
    op.setflags(write=False)
    return op


def _smooth(x: np.ndarray, window: int | None, poly: int, deriv: int = 0) -> np.ndarray:
    n = x.shape[-1]
    return np.round(x @ savgol_operator(n, _window(n, window, poly), poly, deriv).T, DECIMALS)


def _window(n: int, window: int | None, poly: int) -> int:
    w = n if window is None else min(window, n)
    if w <= poly:
        raise ValueError(f"comfort: a sequence of {n} states is too short for a window of {w} with polynomial order {poly}")
    return w


@lru_cache(maxsize=64)
def _banded_operators(n: int, windows: ComfortWindows) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The five filters of :func:`comfort_bounds` stacked ``(5, n, n)`` (acceleration, jerk's pre-smoothing, jerk,
    yaw acceleration, yaw rate), and each row's first and last non-zero column ``(5, n)`` int64 (the rest are
    exact zeros, which add nothing to a sum)."""
    ops = np.stack([
        savgol_operator(n, _window(n, windows.acceleration, 2), 2, 0),
        savgol_operator(n, _window(n, windows.jerk_acceleration, 2), 2, 0),
        savgol_operator(n, _window(n, windows.jerk, 2), 2, 1),
        savgol_operator(n, _window(n, windows.yaw, 3), 3, 2),
        savgol_operator(n, _window(n, windows.yaw, 2), 2, 1),
    ])
    nonzero = ops != 0.0
    first = np.where(nonzero.any(-1), np.argmax(nonzero, axis=-1), 0)
    last = np.where(nonzero.any(-1), n - 1 - np.argmax(nonzero[..., ::-1], axis=-1), -1)
    for a in (ops, first, last):
        a.setflags(write=False)
    return ops, first, last


def comfort_bounds(states: np.ndarray, windows: ComfortWindows, rear_to_center: float) -> np.ndarray:
    """Per state, whether each of the six smoothed signals is within its bound ``(G, 6, T)`` bool:
    lon accel, lat accel, jerk, lon jerk, yaw accel, yaw rate.

    Computed in one compiled pass (:func:`_comfort_bounds`); each filter is a fixed-order sum over its
    operator row, which may differ from a BLAS matmul (:func:`_smooth`) in the last bits before the 8-decimal
    rounding, and so in a bound's outcome only for a value within 1e-16 of a rounding midpoint
    (tests/test_comfort_kernel.py checks the two agree).
    """
    states = np.ascontiguousarray(states, dtype=np.float64)
    ops, first, last = _banded_operators(states.shape[1], windows)
    return _comfort_bounds(states, bool(windows.center_acceleration), float(rear_to_center), ops, first, last)


@njit(cache=True, inline="always")
def _filter(x, ops, first, last, f, j):
    acc = 0.0
    for k in range(first[f, j], last[f, j] + 1):
        acc += ops[f, j, k] * x[k]
    return np.rint(acc * 1e8) / 1e8  # np.round(., 8): scale by 10**8, round half to even, unscale


@njit(cache=True, error_model="numpy")
def _comfort_bounds(states, center, rear_to_center, ops, first, last):
    g_count, n = states.shape[0], states.shape[1]
    out = np.empty((g_count, 6, n), np.bool_)
    ax = np.empty(n)
    ay = np.empty(n)
    magnitude = np.empty(n)
    heading = np.empty(n)
    smooth_magnitude = np.empty(n)
    smooth_ax = np.empty(n)
    for g in range(g_count):
        adjust = 0.0
        for t in range(n):
            s = states[g, t]
            ax[t] = s[S.ACCELERATION_X]
            if center:
                ax[t] = ax[t] + rear_to_center * (s[S.ANGULAR_VELOCITY] ** 2 + s[S.ANGULAR_ACCELERATION])
            ay[t] = s[S.ACCELERATION_Y]
            magnitude[t] = math.hypot(s[S.ACCELERATION_X], ay[t])
            if t > 0:  # unwrap_angles
                adjust += np.rint((s[S.HEADING] - states[g, t - 1, S.HEADING]) / (2.0 * np.pi))
            heading[t] = s[S.HEADING] - 2.0 * np.pi * adjust
        for t in range(n):
            smooth_magnitude[t] = _filter(magnitude, ops, first, last, 1, t)
            smooth_ax[t] = _filter(ax, ops, first, last, 1, t)
        for t in range(n):
            lon = _filter(ax, ops, first, last, 0, t)
            out[g, 0, t] = lon > LON_ACCEL[0] and lon < LON_ACCEL[1]
            out[g, 1, t] = abs(_filter(ay, ops, first, last, 0, t)) < MAX_LAT_ACCEL
            out[g, 2, t] = abs(_filter(smooth_magnitude, ops, first, last, 2, t)) < MAX_JERK
            out[g, 3, t] = abs(_filter(smooth_ax, ops, first, last, 2, t)) < MAX_LON_JERK
            out[g, 4, t] = abs(_filter(heading, ops, first, last, 3, t)) < MAX_YAW_ACCEL
            out[g, 5, t] = abs(_filter(heading, ops, first, last, 4, t)) < MAX_YAW_RATE
    return out


def _longitudinal_acceleration(states: np.ndarray, center: bool, rear_to_center: float) -> np.ndarray:
    ax = states[..., S.ACCELERATION_X]
    if center:
        ax = ax + rear_to_center * (states[..., S.ANGULAR_VELOCITY] ** 2 + states[..., S.ANGULAR_ACCELERATION])
    return ax


def comfort_bounds_reference(states: np.ndarray, windows: ComfortWindows, rear_to_center: float) -> np.ndarray:
    """:func:`comfort_bounds` in numpy (matmuls with :func:`savgol_operator`), the formulation the kernel replaces."""
    ax = _longitudinal_acceleration(states, windows.center_acceleration, rear_to_center)
    ay = states[..., S.ACCELERATION_Y]
    magnitude = np.hypot(states[..., S.ACCELERATION_X], ay)
    heading = unwrap_angles(states[..., S.HEADING])
    lon = _smooth(ax, windows.acceleration, 2)
    lat = _smooth(ay, windows.acceleration, 2)
    jerk = _smooth(_smooth(magnitude, windows.jerk_acceleration, 2), windows.jerk, 2, deriv=1)
    lon_jerk = _smooth(_smooth(ax, windows.jerk_acceleration, 2), windows.jerk, 2, deriv=1)
    yaw_accel = _smooth(heading, windows.yaw, 3, deriv=2)
    yaw_rate = _smooth(heading, windows.yaw, 2, deriv=1)
    return np.stack(
        [
            (lon > LON_ACCEL[0]) & (lon < LON_ACCEL[1]),
            np.abs(lat) < MAX_LAT_ACCEL,
            np.abs(jerk) < MAX_JERK,
            np.abs(lon_jerk) < MAX_LON_JERK,
            np.abs(yaw_accel) < MAX_YAW_ACCEL,
            np.abs(yaw_rate) < MAX_YAW_RATE,
        ],
        axis=1,
    )


def comfort_checks(states: np.ndarray, windows: ComfortWindows, rear_to_center: float) -> np.ndarray:
    """The six within-bound checks ``(G, 6)`` bool: each signal within its bound at every state."""
    return comfort_bounds(states, windows, rear_to_center).all(axis=-1)


def comfort(states: np.ndarray, rear_to_center: float, windows: ComfortWindows = V1_1_WINDOWS) -> MetricResult:
    """C (v1.1): 1 iff all six checks pass on the simulated states ``(G, T, 11)``; ``first_step`` is the
    first state at which a smoothed signal is out of bounds (the checks themselves are over the whole run)."""
    return MetricResult(*_first_out_of_bounds(comfort_bounds(states, windows, rear_to_center), 0))


@njit(cache=True, error_model="numpy")
def _first_out_of_bounds(within, offset):
    """Per row of ``within`` ``(G, 6, T)``: 1 if every signal is within its bound at every state, else 0, and the
    first state where one is not, counted from state ``offset`` and clipped at 0 (-1: none). One pass instead of
    numpy's all, invert and :meth:`MetricResult.from_flags`."""
    g_count, t_count = within.shape[0], within.shape[2]
    value = np.ones(g_count)
    first = np.full(g_count, -1, np.int64)
    for g in range(g_count):
        for t in range(t_count):
            if not (within[g, 0, t] and within[g, 1, t] and within[g, 2, t] and within[g, 3, t] and within[g, 4, t]
                    and within[g, 5, t]):
                value[g], first[g] = 0.0, max(t - offset, 0)
                break
    return value, first


@njit(cache=True, error_model="numpy")
def _first_out_of_bounds_of(states, center, rear_to_center, ops, first, last, offset):
    """:func:`_first_out_of_bounds` of :func:`_comfort_bounds`, in one compiled call (the bounds array stays inside)."""
    return _first_out_of_bounds(_comfort_bounds(states, center, rear_to_center, ops, first, last), offset)


def history_states(history: EgoHistory) -> np.ndarray:
    """The ego's past ``(H, 11)`` as NAVSIM pads HC: 0.1 s samples from -1.5 s up to -0.2 s (-0.1 s is skipped).

    Interpolated linearly (heading unwrapped) from ``history``; grid times the history does not cover are dropped.
    """
    t = np.ascontiguousarray(history.t, dtype=np.float64)
    states = np.ascontiguousarray(history.states, dtype=np.float64)
    return _history_states(t.tobytes(), states.tobytes(), states.shape[-1])


@lru_cache(maxsize=256)
def _history_states(t_bytes: bytes, state_bytes: bytes, width: int) -> np.ndarray:
    """:func:`history_states` keyed by the history's bytes: a scene's history is padded once, not on every call."""
    t = np.frombuffer(t_bytes)
    history = EgoHistory(t, np.frombuffer(state_bytes).reshape(len(t), width))
    if len(history.t) < 2:
        past = np.zeros((0, width))
        past.setflags(write=False)
        return past
    grid = -HISTORY_SPAN + STEP * np.arange(round(HISTORY_SPAN / STEP) - 1)  # -1.5 ... -0.2
    grid = grid[(grid >= history.t[0] - 1e-9) & (grid <= history.t[-1] + 1e-9)]
    states = history.states.copy()
    states[:, S.HEADING] = unwrap_angles(states[:, S.HEADING])
    past = np.stack([np.interp(grid, history.t, states[:, k]) for k in range(states.shape[1])], axis=-1)
    past.setflags(write=False)  # shared by every call with this history
    return past


def history_comfort(states: np.ndarray, history: EgoHistory, rear_to_center: float) -> MetricResult:
    """HC (v2.2): the six checks over [history, simulated states]; 1 where there is no history (as NAVSIM).
    ``first_step`` counts the simulated states: a signal already out of bounds in the history reads as state 0."""
    return history_comfort_of_scenes(np.asarray(states)[None], [history], [rear_to_center]).row(0)


def comfort_of_scenes(states: np.ndarray, rear_to_center: list[float]) -> MetricResult:
    """C for the plans of B scenes at once, ``states`` ``(B, G, T, 11)`` and each scene's ego ``rear_to_center``:
    ``(B, G)`` results, each row the same as :func:`comfort` of that scene's states (rows are independent)."""
    return _of_scenes(states, [np.zeros((0, states.shape[-1]))] * len(states), rear_to_center, V1_1_WINDOWS)


def history_comfort_of_scenes(states: np.ndarray, histories: list[EgoHistory], rear_to_center: list[float]) -> MetricResult:
    """HC for the plans of B scenes at once (see :func:`comfort_of_scenes`), each with its own history."""
    return _of_scenes(states, [history_states(h) for h in histories], rear_to_center, V2_2_WINDOWS, history=True)


def _of_scenes(states: np.ndarray, pasts: list[np.ndarray], rear_to_center: list[float], windows: ComfortWindows,
               history: bool = False) -> MetricResult:
    """One compiled pass for all scenes whose past has the same length and whose ego the same rear axle offset."""
    b_count, g_count = states.shape[:2]
    value, first = np.ones((b_count, g_count)), np.full((b_count, g_count), -1, np.int64)
    groups: dict[tuple[int, float], list[int]] = {}
    for b, (past, offset) in enumerate(zip(pasts, rear_to_center)):
        if not (history and len(past) == 0):  # HC without a history is 1 (as NAVSIM)
            groups.setdefault((len(past), float(offset)), []).append(b)
    for (length, offset), members in groups.items():
        padded = np.empty((len(members), g_count, length + states.shape[2], states.shape[3]))
        padded[:, :, length:] = states[members]
        for i, b in enumerate(members):
            padded[i, :, :length] = pasts[b]
        flat = padded.reshape((-1,) + padded.shape[2:])
        ops, first_tap, last_tap = _banded_operators(flat.shape[1], windows)
        v, f = _first_out_of_bounds_of(flat, bool(windows.center_acceleration), float(offset), ops, first_tap, last_tap, length)
        value[members], first[members] = v.reshape(len(members), g_count), f.reshape(len(members), g_count)
    return MetricResult(value, first)


def comfort_features(states: np.ndarray) -> np.ndarray:
    """EC's signals ``(4, G, T)``: rear-axle acceleration magnitude, jerk magnitude, yaw rate, yaw acceleration."""
    magnitude = _smooth(np.hypot(states[..., S.ACCELERATION_X], states[..., S.ACCELERATION_Y]), 8, 2)
    jerk = _smooth(magnitude, 15, 2, deriv=1)
    heading = unwrap_angles(states[..., S.HEADING])
    return np.stack([magnitude, jerk, _smooth(heading, 5, 2, deriv=1), _smooth(heading, 5, 2, deriv=2)])


def extended_comfort(current: np.ndarray, previous: np.ndarray, shift: int = 5) -> MetricResult:
    """EC: 1 iff the RMS differences of the two plans' signals over their common times are within limits.

    ``current`` and ``previous`` are simulated states ``(G, T, 11)`` of plans made ``shift`` steps
    apart (5 = 0.5 s): ``current[:, :-shift]`` and ``previous[:, shift:]`` cover the same times.
    """
    if not 0 < shift < current.shape[1]:
        raise ValueError(f"extended_comfort: expected 0 < shift < {current.shape[1]} steps, got {shift}")
    a = comfort_features(current[:, :-shift])
    b = comfort_features(previous[:, shift:])
    rms = np.sqrt(np.mean((a - b) ** 2, axis=-1))  # (4, G)
    ok = np.all(rms <= np.asarray(EC_LIMITS)[:, None], axis=0)
    return MetricResult(ok.astype(np.float64), np.where(ok, -1, 0).astype(np.int64))
