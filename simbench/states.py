"""Ego state arrays and the vehicle footprint.

An ego state is a float64 vector of ``STATE_SIZE`` fields, with the rear axle as the reference
point, world frame, metres, radians and seconds. Batches carry leading axes: ``(G, T, 11)`` for G
proposals over T steps. The layout is NAVSIM's, so that formulas read the same.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

#: [s] the one simulation step: SUMO's step-length, agent frames, and the 41 scored states (NAVSIM's 10 Hz).
STEP = 0.1


class StateIndex(IntEnum):
    """Field positions in an ego state vector."""

    X = 0  # [m] rear axle, world frame
    Y = 1  # [m]
    HEADING = 2  # [rad] counter-clockwise from +x
    VELOCITY_X = 3  # [m/s] rear axle, ego frame (longitudinal)
    VELOCITY_Y = 4  # [m/s] ego frame (lateral; 0 in the bicycle model)
    ACCELERATION_X = 5  # [m/s^2] ego frame
    ACCELERATION_Y = 6  # [m/s^2]
    STEERING_ANGLE = 7  # [rad] front tyre angle
    STEERING_RATE = 8  # [rad/s]
    ANGULAR_VELOCITY = 9  # [rad/s] yaw rate
    ANGULAR_ACCELERATION = 10  # [rad/s^2]


STATE_SIZE = len(StateIndex)


@dataclass(frozen=True, slots=True)
class VehicleParameters:
    """Ego footprint. Lengths in metres, measured along the ego's longitudinal axis.

    ``front`` is rear axle to front bumper, ``rear`` rear axle to rear bumper.
    """

    width: float
    front: float
    rear: float
    wheel_base: float

    def __post_init__(self) -> None:
        for name in ("width", "front", "rear", "wheel_base"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"VehicleParameters.{name}: expected a positive finite length [m], got {value!r}")

    @property
    def length(self) -> float:
        return self.front + self.rear

    @property
    def rear_axle_to_center(self) -> float:
        """Distance [m] from the rear axle forward to the box centre."""
        return (self.front - self.rear) / 2.0


#: nuPlan's Chrysler Pacifica, which NAVSIM uses for every ego: 5.176 x 2.297 m, centre 1.461 m ahead of the rear axle.
PACIFICA = VehicleParameters(width=2.297, front=4.049, rear=1.127, wheel_base=3.089)


def rear_axle_to_center(poses: np.ndarray, vehicle: VehicleParameters) -> np.ndarray:
    """Box-centre poses ``(..., 3)`` from rear-axle poses ``(..., 3)`` (world frame, same heading)."""
    poses = np.asarray(poses, dtype=np.float64)
    out = poses.copy()
    d = vehicle.rear_axle_to_center
    out[..., 0] += d * np.cos(poses[..., 2])
    out[..., 1] += d * np.sin(poses[..., 2])
    return out

