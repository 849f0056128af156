"""Constant velocity: keep the current speed and heading for the whole plan."""

from __future__ import annotations

import numpy as np

from simbench import Observation, ScenarioInfo, Trajectory


class ConstantVelocity:
    name = "constant_velocity"
    version = "1"

    def __init__(self, num_poses: int = 8, interval: float = 0.5):
        self.num_poses, self.interval = num_poses, interval

    def reset(self, scenario: ScenarioInfo) -> None:
        pass

    def plan(self, observation: Observation) -> Trajectory:
        speed = float(observation.ego.velocity[0])
        x = speed * self.interval * np.arange(1, self.num_poses + 1)
        return Trajectory(np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=-1), self.interval)
