"""Constant velocity: keep the current speed and heading for the whole plan."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simbench import Observation, ScenarioInfo, Trajectory


@dataclass(frozen=True, slots=True)
class ConstantVelocityOptions:
    num_poses: int = 8  # poses in the plan
    interval: float = 0.5  # [s] between poses

    def __post_init__(self) -> None:
        if self.num_poses < 1:
            raise ValueError(f"num_poses: expected at least 1, got {self.num_poses}")
        if self.interval <= 0:
            raise ValueError(f"interval: expected a positive number of seconds, got {self.interval}")


class ConstantVelocity:
    name = "constant_velocity"
    version = "1"
    Options = ConstantVelocityOptions

    def __init__(self, options: ConstantVelocityOptions | None = None):
        self.options = options if options is not None else ConstantVelocityOptions()

    def reset(self, scenario: ScenarioInfo) -> None:
        pass

    def plan(self, observation: Observation) -> Trajectory:
        speed = float(observation.ego.velocity[0])
        x = speed * self.options.interval * np.arange(1, self.options.num_poses + 1)
        return Trajectory(np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=-1), self.options.interval)
