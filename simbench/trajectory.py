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

import numpy as np

from simbench.geometry import to_world, unwrap_angles, wrap_angle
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
    ego_pose = np.asarray(ego_pose, dtype=np.float64)
    world = to_world(trajectory.poses, ego_pose)  # (G, K, 3)
    g = world.shape[0]
    first = np.broadcast_to(ego_pose, (g, 1, 3)) if trajectory.start is None else to_world(trajectory.start, ego_pose)[:, None]
    knots = np.concatenate([first, world], axis=1)  # (G, K+1, 3)
    knots[..., 2] = unwrap_angles(knots[..., 2], axis=-1)
    t = np.minimum(np.arange(num_states) * step, trajectory.duration)
    position = t / trajectory.interval
    lower = np.minimum(np.floor(position + 1e-9).astype(np.int64), knots.shape[1] - 2)
    frac = (position - lower)[None, :, None]
    out = knots[:, lower] * (1.0 - frac) + knots[:, lower + 1] * frac
    out[..., 2] = wrap_angle(out[..., 2])
    return out
