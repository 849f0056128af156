"""Planned trajectories and their resampling onto the simulation grid.

A :class:`Trajectory` holds rear-axle poses in the ego frame at t0, ``(G, K, 3)`` float64
(metres, radians), sampled every ``interval`` seconds starting at ``interval`` (t0 itself is not a pose:
the ego's own pose is prepended when the plan is resampled, as NAVSIM does).
"""

from __future__ import annotations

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

    def __post_init__(self) -> None:
        poses = np.asarray(self.poses, dtype=np.float64)
        if poses.ndim == 2:
            poses = poses[None]
        if poses.ndim != 3 or poses.shape[-1] != 3 or poses.shape[1] < 1:
            raise ValueError(f"Trajectory.poses: expected shape (G, K, 3) or (K, 3) with K >= 1, got {np.shape(self.poses)}")
        if not np.all(np.isfinite(poses)):
            raise ValueError("Trajectory.poses: expected finite numbers, got NaN or inf")
        if not (np.isfinite(self.interval) and self.interval > 0):
            raise ValueError(f"Trajectory.interval: expected a positive number of seconds, got {self.interval!r}")
        object.__setattr__(self, "poses", poses)

    @property
    def num_trajectories(self) -> int:
        return self.poses.shape[0]

    @property
    def duration(self) -> float:
        """Time [s] of the last pose."""
        return self.poses.shape[1] * self.interval

    def __getitem__(self, index) -> "Trajectory":
        return Trajectory(self.poses[np.atleast_1d(np.arange(self.num_trajectories)[index])], self.interval)


def resample_plan(
    trajectory: Trajectory, ego_pose: np.ndarray, num_states: int = NUM_STATES, step: float = STEP
) -> np.ndarray:
    """World-frame rear-axle poses ``(G, num_states, 3)`` at t = 0, step, 2*step, ...

    The ego pose ``(3,)`` (world frame) is prepended at t = 0; x and y are interpolated linearly and
    heading on the unwrapped angle; query times past the plan's end repeat its last pose (NAVSIM clips them).
    """
    ego_pose = np.asarray(ego_pose, dtype=np.float64)
    world = to_world(trajectory.poses, ego_pose)  # (G, K, 3)
    g = world.shape[0]
    knots = np.concatenate([np.broadcast_to(ego_pose, (g, 1, 3)), world], axis=1)  # (G, K+1, 3)
    knots[..., 2] = unwrap_angles(knots[..., 2], axis=-1)
    t = np.minimum(np.arange(num_states) * step, trajectory.duration)
    position = t / trajectory.interval
    lower = np.minimum(np.floor(position + 1e-9).astype(np.int64), knots.shape[1] - 2)
    frac = (position - lower)[None, :, None]
    out = knots[:, lower] * (1.0 - frac) + knots[:, lower + 1] * frac
    out[..., 2] = wrap_angle(out[..., 2])
    return out
