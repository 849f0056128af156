"""Planned trajectories and their resampling onto the simulation grid.

A :class:`Trajectory` holds rear-axle poses in the ego frame at t0, ``(G, K, 3)`` float64
(metres, radians), sampled every ``interval`` seconds starting at ``interval``. t0 itself is not a pose:
the ego's own pose is prepended when the plan is resampled, as NAVSIM does for a submitted plan, unless
the trajectory carries its own ``start`` (PDM-Closed's, whose t0 pose is its path's point beside the ego).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numba import njit

from simbench.geometry import to_world
from simbench.states import STEP

#: NAVSIM's default sampling: 8 poses at 0.5 s (4 s).
DEFAULT_INTERVAL = 0.5
#: Simulation grid used for scoring: 41 states, t = 0 ... 4 s at 0.1 s.
NUM_STATES = 41


@dataclass(frozen=True, slots=True)
class Trajectory:
    """Rear-axle poses ``(G, K, 3)`` in the ego frame at t0, at ``interval``, 2*interval, ... seconds."""

    poses: np.ndarray
    interval: float = DEFAULT_INTERVAL
    #: ``(G, 3)`` the reference pose at t0 (ego frame at t0); None: the ego's own pose (every submitted plan).
    start: np.ndarray | None = None

    def __post_init__(self) -> None:
        try:
            poses = np.asarray(self.poses, dtype=np.float64)
        except (TypeError, ValueError, OverflowError):
            raise TypeError(f"Trajectory.poses: expected numbers of shape (G, K, 3) or (K, 3), got {self.poses!r:.80}") from None
        if poses.ndim == 2:
            poses = poses[None]
        if poses.ndim != 3 or poses.shape[-1] != 3 or poses.shape[1] < 1:
            raise ValueError(f"Trajectory.poses: expected shape (G, K, 3) or (K, 3) with K >= 1, got {np.shape(self.poses)}")
        if not np.all(np.isfinite(poses)):
            given = poses if np.ndim(self.poses) == 3 else poses[0]  # the index in the caller's own shape
            index = tuple(int(i) for i in np.argwhere(~np.isfinite(given))[0])
            raise ValueError(f"Trajectory.poses[{', '.join(map(str, index))}]: expected a finite number, got {given[index]}")
        if isinstance(self.interval, bool) or not isinstance(self.interval, numbers.Real):
            raise TypeError(f"Trajectory.interval: expected a number of seconds, got {self.interval!r:.80}")
        try:
            interval = float(self.interval)
        except OverflowError:  # an int past float range
            interval = math.inf
        if not (math.isfinite(interval) and interval > 0):
            raise ValueError(f"Trajectory.interval: expected a positive number of seconds, got {self.interval!r:.80}")
        object.__setattr__(self, "poses", poses)
        object.__setattr__(self, "interval", interval)
        if self.start is not None:
            start = np.asarray(self.start, dtype=np.float64)
            if start.shape != (poses.shape[0], 3) or not np.all(np.isfinite(start)):
                expected = f"finite poses of shape ({poses.shape[0]}, 3)"
                raise ValueError(f"Trajectory.start: expected {expected}, got {np.shape(self.start)}")
            object.__setattr__(self, "start", start)

    @property
    def num_trajectories(self) -> int:
        return self.poses.shape[0]

    @property
    def duration(self) -> float:
        """Time [s] of the last pose."""
        return self.poses.shape[1] * self.interval

    def __getitem__(self, index) -> "Trajectory":
        rows = np.atleast_1d(np.arange(self.num_trajectories)[index])
        return Trajectory(self.poses[rows], self.interval, None if self.start is None else self.start[rows])


def resample_plan(
    trajectory: Trajectory, ego_pose: np.ndarray, num_states: int = NUM_STATES, step: float = STEP
) -> np.ndarray:
    """World-frame rear-axle poses ``(G, num_states, 3)`` at t = 0, step, 2*step, ...

    The ego pose ``(3,)`` (world frame) is prepended at t = 0, or the trajectory's own ``start`` where it has
    one; x and y are interpolated linearly and heading on the unwrapped angle; query times past the plan's end
    repeat its last pose (NAVSIM clips them).
    """
    return resample_poses(trajectory.poses, trajectory.interval, ego_pose, num_states, step, trajectory.start)


def resample_poses(
    poses: np.ndarray, interval: float, ego_pose: np.ndarray, num_states: int = NUM_STATES, step: float = STEP,
    start: np.ndarray | None = None,
) -> np.ndarray:
    """:func:`resample_plan` of checked poses ``(G, K, 3)`` float64 (a Trajectory's ``poses``, ``interval`` and
    ``start``), for callers that checked many groups at once. ``ego_pose``: ``(3,)``, or ``(G, 3)``, one per row
    (the rows of several scenes resampled in one call)."""
    g_count = poses.shape[0]
    ego_pose = np.ascontiguousarray(np.broadcast_to(np.asarray(ego_pose, dtype=np.float64), (g_count, 3)))
    c, s = np.cos(ego_pose[:, 2]), np.sin(ego_pose[:, 2])  # the rotation to_world applies, computed as it does
    first = ego_pose if start is None else to_world(start, ego_pose)
    lower, frac = _knot_weights(poses.shape[1] + 1, float(interval), num_states, float(step))
    return _resample(np.ascontiguousarray(poses), np.ascontiguousarray(first), ego_pose, c, s, lower, frac)


@lru_cache(maxsize=64)
def _knot_weights(num_knots: int, interval: float, num_states: int, step: float) -> tuple[np.ndarray, np.ndarray]:
    """For each query time, the lower knot ``(num_states,)`` int64 and the weight of the upper one ``(num_states,)``."""
    t = np.minimum(np.arange(num_states) * step, (num_knots - 1) * interval)
    position = t / interval
    lower = np.minimum(np.floor(position + 1e-9).astype(np.int64), num_knots - 2)
    frac = position - lower
    lower.setflags(write=False)
    frac.setflags(write=False)
    return lower, frac


@njit(cache=True, inline="always")
def _wrap(angle):
    wrapped = (angle + math.pi) % (2.0 * math.pi) - math.pi
    return wrapped - 2.0 * math.pi if wrapped >= math.pi else wrapped


@njit(cache=True, error_model="numpy")
def _resample(local, first, origin, c, s, lower, frac):
    """The loop form of: knots = [first, to_world(local)], headings unwrapped along each row, then interpolated
    at (lower, frac) and wrapped; each element is computed with the same operations, in the same order, as the
    numpy formulation (``to_world``, ``unwrap_angles``, ``wrap_angle``), so the result is bit-identical. Row g's
    frame: ``origin[g]`` ``(G, 3)``, with the cos ``c[g]`` and sin ``s[g]`` of its heading."""
    g_count, k_count = local.shape[0], local.shape[1]
    knots = np.empty((k_count + 1, 3))
    out = np.empty((g_count, len(lower), 3))
    for g in range(g_count):
        knots[0, 0], knots[0, 1], knots[0, 2] = first[g, 0], first[g, 1], first[g, 2]
        ox, oy, oh, cg, sg = origin[g, 0], origin[g, 1], origin[g, 2], c[g], s[g]
        for k in range(k_count):
            lx, ly = local[g, k, 0], local[g, k, 1]
            knots[k + 1, 0] = ox + cg * lx - sg * ly
            knots[k + 1, 1] = oy + sg * lx + cg * ly
            knots[k + 1, 2] = _wrap(oh + local[g, k, 2])
        adjust = 0.0
        previous = knots[0, 2]
        for k in range(1, k_count + 1):
            angle = knots[k, 2]
            adjust += np.rint((angle - previous) / (2.0 * np.pi))
            previous = angle
            knots[k, 2] = angle - 2.0 * np.pi * adjust
        for i in range(len(lower)):
            lo, f = lower[i], frac[i]
            for j in range(3):
                out[g, i, j] = knots[lo, j] * (1.0 - f) + knots[lo + 1, j] * f
            out[g, i, 2] = _wrap(out[g, i, 2])
    return out
