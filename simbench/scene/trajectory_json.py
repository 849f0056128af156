"""Reading plans from JSON files: ``{"interval": 0.5, "trajectories": [{"name": ..., "poses": [[x, y, heading], ...]}, ...]}``.

Poses are rear-axle poses in the ego frame at t0 (metres, radians), every ``interval`` seconds starting at
``interval``. A bare list of pose lists is accepted too (interval 0.5 s). The rule: every plan's poses cover the
4 s scoring horizon at the file's interval, i.e. 4 / interval poses (8 at 0.5 s; rounded up where it does
not divide 4 s).
"""

from __future__ import annotations

import difflib
import math
import os

import numpy as np

from simbench.states import STEP
from simbench.trajectory import DEFAULT_INTERVAL, NUM_STATES, Trajectory
from simbench.util.jsonfile import JsonValueError, is_finite_number, number_array, read_json, shown

#: [s] what every plan in a file must cover: the scoring grid's span (4 s).
HORIZON = (NUM_STATES - 1) * STEP
#: [s] the shortest interval a file may use (400 poses over the horizon).
MIN_INTERVAL = 0.01
FILE_KEYS = ("format", "interval", "trajectories")
PLAN_KEYS = ("name", "poses")


class TrajectoryFormatError(ValueError):
    pass


def horizon_poses(interval: float) -> int:
    """Poses a plan needs at ``interval`` seconds to reach the horizon (8 at 0.5 s)."""
    return math.ceil(HORIZON / interval - 1e-9)


def load_trajectories(path: str | os.PathLike) -> tuple[list[str], Trajectory]:
    """Names and the stacked :class:`Trajectory` ``(G, K, 3)`` from a JSON file."""
    return parse_trajectories(read_json(path, TrajectoryFormatError), str(path))


def parse_trajectories(data, source: str = "trajectories") -> tuple[list[str], Trajectory]:
    """Names and plans from a parsed file; raises :class:`TrajectoryFormatError` naming the plan and field."""
    interval = DEFAULT_INTERVAL
    if isinstance(data, dict):
        _known_keys(data, FILE_KEYS, "", source)
        interval = data.get("interval", DEFAULT_INTERVAL)
        if not is_finite_number(interval) or not MIN_INTERVAL <= interval <= HORIZON:
            raise TrajectoryFormatError(
                f"{source}: interval: expected a number of seconds from {MIN_INTERVAL:g} to {HORIZON:g} (the plan horizon),"
                f" got {shown(interval)}"
            )
        if "trajectories" not in data:
            raise TrajectoryFormatError(f"{source}: trajectories: expected a non-empty list of plans (required field is missing)")
        entries = data["trajectories"]
    elif isinstance(data, list):
        entries = data
    else:
        raise TrajectoryFormatError(
            f"{source}: expected an object with 'interval' and 'trajectories', or a list of plans, got {shown(data)}"
        )
    if not isinstance(entries, list) or not entries:
        raise TrajectoryFormatError(f"{source}: trajectories: expected a non-empty list of plans, got {shown(entries)}")
    count = horizon_poses(interval)
    rule = f"{count} poses ({HORIZON:g} s at {interval:g} s)"
    names, poses = [], []
    for k, entry in enumerate(entries):
        field, name = f"trajectories[{k}]", f"plan_{k}"
        if isinstance(entry, dict):
            _known_keys(entry, PLAN_KEYS, field + ".", source)
            if "name" in entry:
                if not isinstance(entry["name"], str):
                    raise TrajectoryFormatError(f"{source}: {field}.name: expected a string, got {shown(entry['name'])}")
                name = entry["name"]
                field += f" ({name if len(name) <= 40 else name[:37] + '...'!r})"
            field += ".poses"
            if "poses" not in entry:
                raise TrajectoryFormatError(f"{source}: {field}: expected {rule} (required field is missing)")
            entry = entry["poses"]
        try:
            p = number_array(entry, (None, 3), (f"a list of {rule}", "an [x, y, heading] pose"))
        except JsonValueError as e:
            raise TrajectoryFormatError(f"{source}: {field}{e.where}: expected {e.expected}, got {shown(e.got)}") from None
        if len(p) != count:
            raise TrajectoryFormatError(f"{source}: {field}: expected {rule}, got {len(p)}")
        names.append(name)
        poses.append(p)
    return names, Trajectory(np.stack(poses), float(interval))


def _known_keys(data: dict, allowed: tuple[str, ...], prefix: str, source: str) -> None:
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        close = difflib.get_close_matches(unknown[0], allowed, n=1, cutoff=0.6)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        field = prefix.removesuffix(".") + '[""]' if unknown[0] == "" else prefix + unknown[0]
        raise TrajectoryFormatError(f"{source}: {field}: expected one of the keys {', '.join(allowed)}{hint}")
