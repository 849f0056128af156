"""The expert's speed ahead of curves: slow enough for its turn rate, as a person slows for a corner.

SUMO limits speed on a junction's internal lane by its *average* radius (``--junctions.limit-turn-speed``), but
SUMO's lane shapes on real networks bend far tighter than their average in places (a 3.6 m radius in a
120-degree Ingolstadt left turn), and it does nothing on a curved edge. The expert then turns at up to 1.4 rad/s,
which NAVSIM's comfort bound (0.95 rad/s) fails, and which no driver does. Here the route is read ahead: the
body's heading along the route (SUMO lays a vehicle as a chord between its bumpers) gives a curvature, the
curvature a speed (turn rate and lateral acceleration bounded), and the speed is reached by braking at
DECELERATION from where the ego is. The world hands the result to SUMO as the ego's maximum speed, under which
SUMO's own car following (IDM) keeps every safety rule.
"""

from __future__ import annotations

import numpy as np

from simbench.geometry import unwrap_angles
from simbench.states import PACIFICA

SAMPLE = 0.5  # [m] along the route
MAX_YAW_RATE = 0.6  # [rad/s] NAVSIM's comfort bound is 0.95
MAX_LATERAL_ACCELERATION = 2.5  # [m/s^2]
DECELERATION = 1.5  # [m/s^2] to slow for a curve ahead
NO_LIMIT = 1e9  # [m/s]


def curve_speeds(line: np.ndarray, body: float = PACIFICA.length) -> tuple[np.ndarray, np.ndarray]:
    """Along a route centreline ``(P, 2)``: box-centre arc lengths ``(N,)`` [m], every SAMPLE m, and the highest
    speed ``(N,)`` [m/s] at which a ``body``-long car laid along the line as a chord turns within MAX_YAW_RATE
    and MAX_LATERAL_ACCELERATION (NO_LIMIT where the line is straight)."""
    line = np.asarray(line, dtype=np.float64)
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(line, axis=0).T))])
    if cum[-1] <= body + SAMPLE:  # past this, ``front`` has at least two samples for np.gradient
        return np.array([0.0]), np.array([NO_LIMIT])
    front = np.arange(body, cum[-1], SAMPLE)
    fx, fy = np.interp(front, cum, line[:, 0]), np.interp(front, cum, line[:, 1])
    bx, by = np.interp(front - body, cum, line[:, 0]), np.interp(front - body, cum, line[:, 1])
    heading = unwrap_angles(np.arctan2(fy - by, fx - bx))
    # A bound on yaw acceleration (v^2 times the curvature's rate along the line) was tried: on SUMO's polylines
    # that rate is a second difference of segment headings, spiky at every vertex, and it held the expert to a crawl
    # on the on-ramp (its EP 0.87 -> 0.55) while it helped one real network's comfort.
    curvature = np.abs(np.gradient(heading, SAMPLE))
    with np.errstate(divide="ignore"):
        speed = np.minimum(MAX_YAW_RATE / curvature, np.sqrt(MAX_LATERAL_ACCELERATION / curvature))
    return front - body / 2.0, np.minimum(speed, NO_LIMIT)


def speed_cap(arc: np.ndarray, speed: np.ndarray, position: float, horizon: float = 80.0) -> float:
    """The highest speed [m/s] at box-centre arc length ``position`` from which braking at DECELERATION meets every
    curve speed within ``horizon`` m ahead (curves behind the box centre still hold it to theirs)."""
    ahead = (arc >= position - PACIFICA.length / 2.0) & (arc <= position + horizon)
    if not ahead.any():
        return NO_LIMIT
    distance = np.maximum(arc[ahead] - position, 0.0)
    return float(np.min(np.sqrt(speed[ahead] ** 2 + 2.0 * DECELERATION * distance)))
