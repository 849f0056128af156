"""What the WAM-Flow model reads and writes: Observation -> :class:`ModelInputs`; Scene -> target codes; codes -> poses.

The paper's prompt (WAM-Flow's infer.py and navsim/agents/wam_flow_agent.py) carries a front camera image, the
navigation command, and the ego's velocity
and acceleration as numeric tokens at 0.01. The simulator has no camera, so the image is the Observation's
bird's-eye raster (ego-centred, x forward = up): the one input that differs from the paper. The answer is the
human future as 16 numeric tokens, ``x1, y1, ..., x8, y8`` (rear axle, ego frame at t0, metres, 0.5 s apart).
Everything here is numpy with a leading batch axis; torch appears only in :meth:`ModelInputs.to_torch`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import torch

from policies.wamflow.tokenizer import command_token, decode, encode
from simbench import Observation, Scene, Trajectory, resample_plan, to_local, waypoint_headings

if TYPE_CHECKING:
    from policies.wamflow.model import ModelConfig

RASTER_SIZE, RASTER_RESOLUTION = 96, 1.0  # cells, m per cell: 96 m x 96 m around the ego
HORIZON, INTERVAL = 8, 0.5  # poses, s: the Trajectory the policy answers with
#: A step shorter than this [m] keeps the previous heading (a standing plan must not spin on rounding noise).
MIN_HEADING_STEP = 0.05


@dataclass(frozen=True, slots=True)
class TorchInputs:
    """:class:`ModelInputs` as tensors on one device (same fields, same dtypes)."""

    raster: torch.Tensor  # (B, C, H, W) uint8, C = 5 or 6
    command: torch.Tensor  # (B,) int64
    ego: torch.Tensor  # (B, 4) int64
    route: torch.Tensor | None = None  # (B, R, 2) float32, R = 0 for a model without route points; None: (B, 0, 2)

    def __post_init__(self) -> None:
        if self.route is None:
            empty = torch.zeros((self.command.shape[0], 0, 2), dtype=torch.float32, device=self.command.device)
            object.__setattr__(self, "route", empty)

    def __len__(self) -> int:
        return self.command.shape[0]


@dataclass(frozen=True, slots=True)
class ModelInputs:
    """The model's context for B observations.

    ``raster`` (B, C, H, W) uint8 in {0, 1}: the 5 channels of ``Observation.raster`` (drivable, lanes, route,
    agents, red lights), then, for a model with ``agent_past`` > 0, the agents' boxes that many frames before t0
    (C = 6); ``command`` (B,) int64 ``Special`` ids; ``ego`` (B, 4) int64 numeric codes of vx, vy [m/s], ax, ay
    [m/s^2] in the ego frame at 0.01; ``route`` (B, R, 2) float32 [m], ego frame: the route centreline's points
    ahead of the ego (:func:`route_ahead`) for a model with ``route_points`` R > 0, else (B, 0, 2).
    """

    raster: np.ndarray
    command: np.ndarray
    ego: np.ndarray
    route: np.ndarray | None = None  # None: (B, 0, 2)

    def __post_init__(self) -> None:
        b = len(self.command)
        shape = self.raster.shape
        if self.raster.ndim != 4 or shape[0] != b or shape[1] not in (5, 6) or self.raster.dtype != np.uint8:
            raise ValueError(f"ModelInputs.raster: expected (B={b}, 5 or 6, H, W) uint8, got {shape} {self.raster.dtype}")
        if self.command.shape != (b,) or self.command.dtype != np.int64:
            raise ValueError(f"ModelInputs.command: expected ({b},) int64, got {self.command.shape} {self.command.dtype}")
        if self.ego.shape != (b, 4) or self.ego.dtype != np.int64:
            raise ValueError(f"ModelInputs.ego: expected ({b}, 4) int64, got {self.ego.shape} {self.ego.dtype}")
        if self.route is None:
            object.__setattr__(self, "route", np.zeros((b, 0, 2), dtype=np.float32))
        if self.route.ndim != 3 or self.route.shape[0] != b or self.route.shape[2] != 2 or self.route.dtype != np.float32:
            raise ValueError(f"ModelInputs.route: expected ({b}, R, 2) float32, got {self.route.shape} {self.route.dtype}")

    def __len__(self) -> int:
        return len(self.command)

    def take(self, index) -> ModelInputs:
        """Rows ``index`` (a slice or an integer array) as ModelInputs."""
        index = np.arange(len(self))[index] if isinstance(index, slice) else np.asarray(index, dtype=np.int64)
        return ModelInputs(self.raster[index], self.command[index], self.ego[index], self.route[index])

    @staticmethod
    def concatenate(parts: Sequence[ModelInputs]) -> ModelInputs:
        return ModelInputs(*(np.concatenate([getattr(p, f) for p in parts]) for f in _INPUT_FIELDS))

    def to_torch(self, device: str | torch.device = "cpu") -> TorchInputs:
        return TorchInputs(*(torch.from_numpy(np.ascontiguousarray(getattr(self, f))).to(device) for f in _INPUT_FIELDS))


_INPUT_FIELDS = ("raster", "command", "ego", "route")


def inputs_from_observations(observations: Sequence[Observation], config: ModelConfig) -> tuple[ModelInputs, int]:
    """The model inputs of ``observations`` (raster of ``config.raster_size`` cells at ``config.raster_resolution``
    m), and how many ego values lay outside the codebook's range and were clipped."""
    if len(observations) == 0:
        raise ValueError("inputs_from_observations: expected at least one observation, got none")
    raster = np.stack([_raster(o, config) for o in observations]).astype(np.uint8)
    command = np.array([command_token(int(o.command)) for o in observations], dtype=np.int64)
    ego = np.stack([np.concatenate([o.ego.velocity, o.ego.acceleration]) for o in observations]).astype(np.float64)
    encoded = encode(ego, name="ego velocity and acceleration")
    route = np.stack([route_ahead(o, config.route_points, config.route_spacing) for o in observations])
    return ModelInputs(raster, command, np.asarray(encoded.codes, dtype=np.int64), route), int(encoded.clipped)


#: A route segment pointing against the ego's heading counts this much farther [m] when the ego is placed on the
#: route: a route that comes back past itself (a roundabout, a U-turn) must not pull the ego onto its return leg.
ROUTE_BACKWARD_PENALTY = 5.0


def route_ahead(observation: Observation, count: int, spacing: float) -> np.ndarray:
    """(count, 2) float32 ego-frame points [m] of the route centreline at arc lengths 0, spacing, ... ahead of the
    ego's rear axle, measured from its projection on the route (so point 0 is the ego's lateral offset from the
    route, and the rest its heading error and the curvature ahead), at full precision: the 1-m raster shows the
    route only to the cell, and a car 0.5 m off its lane centre looks centred. Past the route's end the last
    segment is extended; a route of fewer than two points gives the points straight ahead."""
    if count == 0:
        return np.zeros((0, 2), dtype=np.float32)
    pose = observation.ego.pose
    s_ahead = spacing * np.arange(count)
    line = np.asarray(observation.route_centerline, dtype=np.float64)
    if len(line) >= 2:
        seg = np.diff(line, axis=0)
        length = np.linalg.norm(seg, axis=1)
        keep = length > 1e-9
        line, seg, length = np.concatenate([line[:1], line[1:][keep]]), seg[keep], length[keep]
    if len(line) < 2:
        return np.column_stack([s_ahead, np.zeros(count)]).astype(np.float32)
    u = np.clip(np.einsum("ij,ij->i", pose[:2] - line[:-1], seg) / length**2, 0.0, 1.0)
    foot = line[:-1] + u[:, None] * seg
    backward = seg @ np.array([np.cos(pose[2]), np.sin(pose[2])]) < 0
    k = int(np.argmin(np.linalg.norm(foot - pose[:2], axis=1) + ROUTE_BACKWARD_PENALTY * backward))
    cumulative = np.concatenate([[0.0], np.cumsum(length)])
    s = cumulative[k] + u[k] * length[k] + s_ahead
    points = np.column_stack([np.interp(s, cumulative, line[:, 0]), np.interp(s, cumulative, line[:, 1])])
    beyond = s > cumulative[-1]
    points[beyond] = line[-1] + (s[beyond] - cumulative[-1])[:, None] * (seg[-1] / length[-1])
    return to_local(np.column_stack([points, np.zeros(count)]), pose)[:, :2].astype(np.float32)


def _raster(observation: Observation, config: ModelConfig) -> np.ndarray:
    """(channels, H, W) {0, 1}: the Observation's raster, then the agents' boxes ``config.agent_past`` frames ago (boxes
    grown by ``config.agent_margin``)."""
    raster = observation.raster(config.raster_size, config.raster_resolution, config.agent_margin)
    if not config.agent_past:
        return raster
    past = observation.agent_boxes(config.agent_past, config.raster_size, config.raster_resolution,
                                   margin=config.agent_margin)
    return np.concatenate([raster, past[None]])


def codes_from_positions(xy: np.ndarray) -> tuple[np.ndarray, int]:
    """``xy`` (B, K, 2) ego-frame positions [m] -> (B, 2K) int64 codes ``x1, y1, ..., xK, yK``; and the clipped count."""
    xy = np.asarray(xy, dtype=np.float64)
    if xy.ndim != 3 or xy.shape[-1] != 2:
        raise ValueError(f"positions: expected shape (B, K, 2), got {xy.shape}")
    encoded = encode(xy.reshape(len(xy), -1), name="positions")
    return np.asarray(encoded.codes, dtype=np.int64), int(encoded.clipped)


def target_codes(scene: Scene, source: str = "human") -> tuple[np.ndarray, int]:
    """The ``source`` future of ``scene`` as (16,) int64 codes ``x1, y1, ..., x8, y8`` (rear axle, ego frame at t0),
    and how many values lay outside [-100, 100] m and were clipped. ``source``: "human" (the logged future) or
    "reference" (the reference plan, resampled at 0.5 s: the label of an on-policy scene)."""
    codes, clipped = targets_from_scenes([scene], source)
    return codes[0], clipped


TARGET_SOURCES = ("human", "reference")


def targets_from_scenes(scenes: Sequence[Scene], source: str = "human") -> tuple[np.ndarray, int]:
    """:func:`target_codes` of many scenes: (B, 16) int64 codes and the total clipped count."""
    if source not in TARGET_SOURCES:
        raise ValueError(f"target source: expected one of {TARGET_SOURCES}, got {source!r}")
    rows = []
    for s in scenes:
        future = s.human if source == "human" else s.reference
        if future is None:
            raise ValueError(f"scene {s.meta.scene_id!r}: {source} is None; the WAM-Flow target is the {source} future")
        if source == "reference":
            # PDM-Closed plans at 0.1 s; the answer is 8 poses at 0.5 s (interpolated as the scorer does)
            first = Trajectory(future.poses[:1], future.interval, None if future.start is None else future.start[:1])
            rows.append(resample_plan(first, np.zeros(3), HORIZON + 1, INTERVAL)[0, 1:, :2])
            continue
        if future.poses.shape[1] != HORIZON or abs(future.interval - INTERVAL) > 1e-9:
            raise ValueError(f"scene {s.meta.scene_id!r}: human: expected {HORIZON} poses at {INTERVAL} s, "
                             f"got {future.poses.shape[1]} at {future.interval} s")
        rows.append(future.poses[0, :, :2])
    if not rows:
        raise ValueError("targets_from_scenes: expected at least one scene, got none")
    return codes_from_positions(np.stack(rows))


def poses_from_codes(codes) -> np.ndarray:
    """(B, 2K) codes ``x1, y1, ...`` (numpy or torch) -> (B, K, 3) float64 rear-axle poses (x, y, heading), ego frame.

    WAM-Flow predicts heading with a separate MLP (fudoki/janus/models/heading_mlp.py, TrajectoryHeadingMLP) whose
    weights we do not have; here heading is
    the direction of travel by finite differences, the first from the origin (the ego at t0). A step shorter
    than :data:`MIN_HEADING_STEP` keeps the previous heading (0 before the first long step), so a standing
    or creeping plan does not turn on the 0.01 m rounding of its positions.
    """
    if isinstance(codes, torch.Tensor):
        codes = codes.detach().cpu().numpy()
    codes = np.asarray(codes)
    if codes.ndim != 2 or codes.shape[1] % 2:
        raise ValueError(f"codes: expected shape (B, 2K), got {codes.shape}")
    xy = np.asarray(decode(codes.astype(np.int64), name="codes"), dtype=np.float64).reshape(len(codes), -1, 2)
    return np.concatenate([xy, waypoint_headings(xy, MIN_HEADING_STEP)[..., None]], axis=-1)
