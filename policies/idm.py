"""IDM lane follower: drives the route centreline with the Intelligent Driver Model.

Leaders are agents whose box centre lies in the ego's corridor ahead along the centreline and red
lights on it (as stopped obstacles at their start). The plan integrates IDM for 4 s assuming the
leader keeps its speed, then samples 8 poses on the centreline.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from simbench import (
    PACIFICA,
    STEP,
    Observation,
    ScenarioInfo,
    Trajectory,
    polyline_poses,
    polyline_project,
    rear_axle_to_center,
    to_local,
)


@dataclass(frozen=True, slots=True)
class IDMOptions:
    """The plan's length and spacing, the speed without a known limit, and the IDM parameters."""

    horizon: float = 4.0  # [s] of plan
    interval: float = 0.5  # [s] between poses, a multiple of the 0.1 s step
    fallback_speed: float = 13.9  # [m/s] target speed where no speed limit is known
    accel: float = 1.5  # [m/s^2] maximum acceleration
    decel: float = 3.0  # [m/s^2] comfortable deceleration
    min_gap: float = 2.0  # [m] standstill gap, bumper to bumper
    headway: float = 1.5  # [s] desired time gap to the leader
    exponent: float = 4.0  # free-road acceleration exponent (delta)

    def __post_init__(self) -> None:
        for f in fields(self):
            if not getattr(self, f.name) > 0:
                raise ValueError(f"{f.name}: expected a positive number, got {getattr(self, f.name)}")
        steps = self.interval / STEP
        if abs(steps - round(steps)) > 1e-9:
            raise ValueError(f"interval: expected a multiple of the {STEP} s step, got {self.interval}")
        if self.horizon < self.interval:
            raise ValueError(f"horizon: expected at least the interval ({self.interval} s), got {self.horizon}")


def idm_acceleration(speed, target, gap, leader_speed, params: IDMOptions):
    """IDM acceleration [m/s^2]; ``gap`` [m] bumper to bumper (inf without a leader); ``params``: accel, decel,
    min_gap, headway, exponent. Broadcasts."""
    speed = np.maximum(speed, 0.0)
    free = 1.0 - (speed / np.maximum(target, 0.1)) ** params.exponent
    braking = 2.0 * np.sqrt(params.accel * params.decel)
    desired = params.min_gap + speed * params.headway + speed * (speed - leader_speed) / braking
    interaction = (np.maximum(desired, params.min_gap) / np.maximum(gap, 0.1)) ** 2
    return params.accel * (free - np.where(np.isfinite(gap), interaction, 0.0))


class IDMPolicy:
    name = "idm"
    version = "1"
    Options = IDMOptions

    def __init__(self, options: IDMOptions | None = None):
        self.options = options if options is not None else IDMOptions()

    def reset(self, scenario: ScenarioInfo) -> None:
        pass

    def plan(self, observation: Observation) -> Trajectory:
        line = observation.route_centerline
        ego = observation.ego
        s0, _ = polyline_project(rear_axle_to_center(ego.pose, ego.vehicle)[:2], line)
        gap, leader_speed = self._leader(observation, line, float(s0))
        target = observation.speed_limit if np.isfinite(observation.speed_limit) else self.options.fallback_speed
        dt, s, v = STEP, float(s0), float(max(ego.velocity[0], 0.0))
        arcs = []
        steps_per_pose = int(round(self.options.interval / dt))
        for k in range(int(round(self.options.horizon / dt))):
            a = float(idm_acceleration(v, target, gap, leader_speed, self.options))
            v_next = max(v + a * dt, 0.0)
            advance = 0.5 * (v + v_next) * dt
            s += advance
            gap = gap - advance + leader_speed * dt
            v = v_next
            if (k + 1) % steps_per_pose == 0:
                arcs.append(s)
        world = polyline_poses(line, np.array(arcs) - PACIFICA.rear_axle_to_center)  # centre path -> rear axle, approximately
        return Trajectory(to_local(world, ego.pose), self.options.interval)

    def _leader(self, obs: Observation, line: np.ndarray, s0: float) -> tuple[float, float]:
        """Bumper-to-bumper gap [m] and speed [m/s] of the nearest obstacle ahead in the corridor."""
        best_gap, best_speed = np.inf, 0.0
        front = s0 + PACIFICA.length / 2
        agents = obs.agents
        now = agents.valid[-1]
        if now.any():
            arc, lateral = polyline_project(agents.center[-1, now], line)
            half = (PACIFICA.width + agents.width[now]) / 2 + 0.3
            ahead = (arc > s0) & (lateral < half)
            gaps = arc - front - agents.length[now] / 2
            if np.any(ahead):
                k = np.argmin(np.where(ahead, gaps, np.inf))
                best_gap = float(gaps[k])
                heading = obs.agents.heading[-1, now][k]
                best_speed = float(max(np.dot(agents.velocity[-1, now][k], [np.cos(heading), np.sin(heading)]), 0.0))
        red = obs.red_lights
        for r in np.flatnonzero(red.active[-1]) if red.active.size else []:
            arc, lateral = polyline_project(red.polygons[r], line)
            if np.min(lateral) < 2.0 and np.min(arc) > s0:
                gap = float(np.min(arc)) - front - 1.0
                if gap < best_gap:
                    best_gap, best_speed = gap, 0.0
        return best_gap, best_speed
