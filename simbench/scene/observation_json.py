"""Observations and trajectories as JSON, for planners behind an HTTP endpoint (``policies.remote``).

The observation keeps the arrays' layout (lists of numbers), world frame; see docs/policy-api.md.
"""

from __future__ import annotations

import numpy as np

from simbench.scene.observation import Observation
from simbench.trajectory import Trajectory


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
    """``{"poses": [[x, y, heading], ...], "interval": 0.5}`` (rear axle, ego frame) to a Trajectory."""
    if not isinstance(data, dict) or "poses" not in data:
        raise ValueError(f"{source}: expected an object with 'poses' (and optionally 'interval'), got {str(data)[:80]!r}")
    try:
        poses = np.asarray(data["poses"], dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{source}: poses: expected a list of [x, y, heading]") from None
    if poses.ndim != 2 or poses.shape[1] != 3 or len(poses) == 0 or not np.all(np.isfinite(poses)):
        raise ValueError(f"{source}: poses: expected a non-empty list of finite [x, y, heading], got shape {poses.shape}")
    interval = data.get("interval", 0.5)
    if isinstance(interval, bool) or not isinstance(interval, (int, float)) or not interval > 0:
        raise ValueError(f"{source}: interval: expected a positive number of seconds, got {interval!r}")
    return Trajectory(poses, float(interval))
