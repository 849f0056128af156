"""Observations and trajectories as JSON, for planners behind an HTTP endpoint (``policies.remote``).

The observation keeps the arrays' layout (lists of numbers), world frame; see docs/policy-api.md.
"""

from __future__ import annotations

import numpy as np

from simbench.scene.observation import Observation
from simbench.trajectory import DEFAULT_INTERVAL, Trajectory
from simbench.util.jsonfile import JsonValueError, is_finite_number, number_array, shown


def observation_to_json(obs: Observation, raster: bool = False) -> dict:
    a = obs.agents
    lanes = obs.lanes
    out = {
        "scenario_id": obs.scenario_id,
        "time": obs.time,
        "command": obs.command.name.lower(),
        "speed_limit": obs.speed_limit,
        "ego": {
            "pose": obs.ego.pose.tolist(),
            "velocity": obs.ego.velocity.tolist(),
            "acceleration": obs.ego.acceleration.tolist(),
            "yaw_rate": obs.ego.yaw_rate,
            "steering_angle": obs.ego.steering_angle,
        },
        "history": {"t": obs.history.t.tolist(), "states": obs.history.states.tolist()},
        "agents": {
            "ids": list(a.ids),
            "kind": a.kind.tolist(),
            "length": a.length.tolist(),
            "width": a.width.tolist(),
            "center": a.center.tolist(),
            "heading": a.heading.tolist(),
            "velocity": a.velocity.tolist(),
            "valid": a.valid.tolist(),
        },
        "lanes": [
            {
                "id": lid,
                "centerline": lanes.centerlines[i].tolist(),
                "width": float(lanes.width[i]),
                "successors": [lanes.ids[s] for s in lanes.successors[i]],
                "on_route": bool(lanes.on_route[i]),
                "connector": bool(lanes.is_connector[i]),
            }
            for i, lid in enumerate(lanes.ids)
        ],
        "route_centerline": obs.route_centerline.tolist(),
        "red_lights": [obs.red_lights.polygons[k].tolist() for k in np.flatnonzero(obs.red_lights.active[-1])]
        if obs.red_lights.active.size
        else [],
    }
    if raster:
        out["raster"] = obs.raster().tolist()
    return out


def trajectory_from_json(data, source: str = "response") -> Trajectory:
    """``{"poses": [[x, y, heading], ...], "interval": 0.5}`` (rear axle, ego frame) to a Trajectory.

    Raises ValueError naming the field (and the pose and value), e.g. ``response: poses[3][1]: expected a finite number``.
    """
    if not isinstance(data, dict):
        raise ValueError(f"{source}: expected an object with 'poses' (and optionally 'interval'), got {shown(data)}")
    if "poses" not in data:
        raise ValueError(f"{source}: poses: expected a non-empty list of [x, y, heading] poses (required field is missing)")
    try:
        poses = number_array(data["poses"], (None, 3), ("a non-empty list of [x, y, heading] poses", "an [x, y, heading] pose"))
    except JsonValueError as e:
        raise ValueError(f"{source}: poses{e.where}: expected {e.expected}, got {shown(e.got)}") from None
    if len(poses) == 0:
        raise ValueError(f"{source}: poses: expected a non-empty list of [x, y, heading] poses, got []")
    interval = data.get("interval", DEFAULT_INTERVAL)
    if not is_finite_number(interval) or interval <= 0:
        raise ValueError(f"{source}: interval: expected a positive number of seconds, got {shown(interval)}")
    return Trajectory(poses, float(interval))
