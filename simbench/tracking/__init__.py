"""The ego simulator: nuPlan's LQR tracker driving a kinematic bicycle, batched over proposals.

Reference point: the rear axle; world frame; states laid out as :class:`simbench.states.StateIndex`.
The constants are NAVSIM's (nuPlan's, but for the speed fit's regulariser: see profiles.py): Q/R
longitudinal 10/1, lateral (1, 10, 0)/1, a 10-step (1 s) horizon, a stopping P controller (gain 0.5)
below 0.2 m/s, jerk and curvature-rate penalties 1e-4 and 1e-2, 0.2 s / 0.05 s command lags, a pi/3
steering limit and Euler steps of 0.1 s.

>>> import numpy as np
>>> from simbench.trajectory import Trajectory
>>> plan = Trajectory(np.stack([np.arange(1, 9) * 5.0, np.zeros(8), np.zeros(8)], axis=-1))
>>> states = Tracker().simulate_plan(plan, initial_state(np.zeros(3), speed=10.0))
>>> states.shape, round(float(states[0, -1, 0]), 3)
((1, 41, 11), 40.0)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simbench.states import PACIFICA, STATE_SIZE, STEP, StateIndex
from simbench.tracking import kernel
from simbench.tracking.profiles import (
    CURVATURE_RATE_PENALTY,
    INITIAL_CURVATURE_PENALTY,
    JERK_PENALTY,
    REGULARISERS,
    speed_filter,
)
from simbench.trajectory import NUM_STATES, Trajectory, resample_plan

__all__ = ["Tracker", "initial_state"]


def initial_state(
    pose: np.ndarray,
    speed: float = 0.0,
    acceleration: float = 0.0,
    lateral_speed: float = 0.0,
    lateral_acceleration: float = 0.0,
) -> np.ndarray:
    """An ego state ``(11,)`` at a rear-axle pose with zero steering and yaw rate (NAVSIM's start state)."""
    state = np.zeros(STATE_SIZE)
    state[:3] = pose
    state[StateIndex.VELOCITY_X] = speed
    state[StateIndex.VELOCITY_Y] = lateral_speed
    state[StateIndex.ACCELERATION_X] = acceleration
    state[StateIndex.ACCELERATION_Y] = lateral_acceleration
    return state


@dataclass(frozen=True, slots=True)
class Tracker:
    """LQR tracker plus kinematic bicycle. Lengths in metres, times in seconds, angles in radians."""

    q_longitudinal: float = 10.0
    r_longitudinal: float = 1.0
    q_lateral: tuple[float, float, float] = (1.0, 10.0, 0.0)
    r_lateral: float = 1.0
    horizon: int = 10
    stopping_gain: float = 0.5
    stopping_velocity: float = 0.2
    jerk_penalty: float = JERK_PENALTY
    speed_regulariser: str = "navsim"  # NAVSIM's speed-fit penalty; "nuplan" for nuPlan's (see profiles.py)
    curvature_rate_penalty: float = CURVATURE_RATE_PENALTY
    wheel_base: float = PACIFICA.wheel_base
    max_steering_angle: float = np.pi / 3
    accel_time_constant: float = 0.2
    steering_time_constant: float = 0.05
    step: float = STEP

    def __post_init__(self) -> None:
        if self.horizon < 2:
            raise ValueError(f"Tracker.horizon: expected at least 2 steps, got {self.horizon}")
        if not self.step > 0:
            raise ValueError(f"Tracker.step: expected a positive time step [s], got {self.step}")
        if self.speed_regulariser not in REGULARISERS:
            raise ValueError(f"Tracker.speed_regulariser: expected one of {REGULARISERS}, got {self.speed_regulariser!r}")

    def _params(self) -> np.ndarray:
        p = np.empty(kernel.NUM_PARAMS)
        p[kernel.P_Q_LON], p[kernel.P_R_LON] = self.q_longitudinal, self.r_longitudinal
        p[kernel.P_Q_E], p[kernel.P_Q_H], p[kernel.P_Q_D] = self.q_lateral
        p[kernel.P_R_LAT], p[kernel.P_HORIZON] = self.r_lateral, self.horizon
        p[kernel.P_STOP_GAIN], p[kernel.P_STOP_V] = self.stopping_gain, self.stopping_velocity
        p[kernel.P_WHEEL_BASE], p[kernel.P_MAX_STEER] = self.wheel_base, self.max_steering_angle
        p[kernel.P_TAU_ACCEL], p[kernel.P_TAU_STEER] = self.accel_time_constant, self.steering_time_constant
        p[kernel.P_STEP], p[kernel.P_RATE_PENALTY] = self.step, self.curvature_rate_penalty
        p[kernel.P_INIT_PENALTY] = INITIAL_CURVATURE_PENALTY
        return p

    def simulate(self, reference: np.ndarray, start: np.ndarray) -> np.ndarray:
        """Simulated states ``(G, T, 11)`` tracking world-frame rear-axle poses ``(G, T, 3)`` at ``step``.

        ``start`` is one state ``(11,)`` shared by all proposals or one per proposal ``(G, 11)``.
        ``states[:, 0]`` is the start; each later state follows one tracker command and one Euler step.
        Rows are independent: a proposal gets the same states whatever else is in the batch.
        """
        reference = np.ascontiguousarray(reference, dtype=np.float64)
        if reference.ndim != 3 or reference.shape[-1] != 3 or reference.shape[1] < 4:
            raise ValueError(f"reference: expected world poses of shape (G, T>=4, 3), got {reference.shape}")
        start = np.ascontiguousarray(np.broadcast_to(np.asarray(start, dtype=np.float64), (len(reference), STATE_SIZE)))
        operator = speed_filter(reference.shape[1] - 1, float(self.step), float(self.jerk_penalty), self.speed_regulariser)
        heading = reference[:, :-1, 2]  # the headings projected_displacements projects on, as it computes them
        return kernel.simulate(reference, np.cos(heading), np.sin(heading), operator, start, self._params())

    def simulate_plan(self, plan: Trajectory, start: np.ndarray, num_states: int = NUM_STATES) -> np.ndarray:
        """Resample ``plan`` (ego frame at the start pose) onto the step grid and simulate it: ``(G, num_states, 11)``."""
        start = np.asarray(start, dtype=np.float64)
        return self.simulate(resample_plan(plan, start[:3], num_states, self.step), start)
