"""Reading plans from JSON files: ``{"interval": 0.5, "trajectories": [{"name": ..., "poses": [[x, y, heading], ...]}, ...]}``.

Poses are rear-axle poses in the ego frame at t0 (metres, radians). A bare list of pose lists is
accepted too. All trajectories in one file share ``interval`` and their number of poses.
"""

from __future__ import annotations

import math
import os

import numpy as np

from simbench.trajectory import DEFAULT_INTERVAL, Trajectory
from simbench.util.jsonfile import read_json


class TrajectoryFormatError(ValueError):
    pass


def load_trajectories(path: str | os.PathLike) -> tuple[list[str], Trajectory]:
    """Names and the stacked :class:`Trajectory` ``(G, K, 3)`` from a JSON file."""
    return parse_trajectories(read_json(path, TrajectoryFormatError), str(path))


def parse_trajectories(data, source: str = "trajectories") -> tuple[list[str], Trajectory]:
    interval = DEFAULT_INTERVAL
    if isinstance(data, dict):
        unknown = sorted(set(data) - {"format", "interval", "trajectories"})
        if unknown:
            raise TrajectoryFormatError(f"{source}: {unknown[0]}: expected one of the keys format, interval, trajectories")
        interval = data.get("interval", DEFAULT_INTERVAL)
        if isinstance(interval, bool) or not isinstance(interval, (int, float)) or not math.isfinite(interval) or interval <= 0:
            raise TrajectoryFormatError(f"{source}: interval: expected a positive number of seconds, got {interval!r}")
        entries = data.get("trajectories")
    else:
        entries = data
    if not isinstance(entries, list) or not entries:
        raise TrajectoryFormatError(f"{source}: trajectories: expected a non-empty list, got {type(entries).__name__}")
    names, poses = [], []
    for k, entry in enumerate(entries):
        field = f"trajectories[{k}]"
        if isinstance(entry, dict):
            names.append(str(entry.get("name", f"plan_{k}")))
            entry = entry.get("poses")
            field += ".poses"
        else:
            names.append(f"plan_{k}")
        try:
            p = np.asarray(entry, dtype=np.float64)
        except (TypeError, ValueError):
            raise TrajectoryFormatError(f"{source}: {field}: expected a list of [x, y, heading] poses") from None
        if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0 or not np.all(np.isfinite(p)):
            raise TrajectoryFormatError(
                f"{source}: {field}: expected a non-empty list of finite [x, y, heading] poses, got shape {p.shape}"
            )
        if poses and p.shape != poses[0].shape:
            raise TrajectoryFormatError(f"{source}: {field}: expected {len(poses[0])} poses like trajectories[0], got {len(p)}")
        poses.append(p)
    return names, Trajectory(np.stack(poses), float(interval))
