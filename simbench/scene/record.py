"""The Scene: a frozen record of one scene at t0, everything the scorer needs, as arrays with masks.

Frames and units: world frame (SUMO network coordinates), metres, radians counter-clockwise from +x,
seconds relative to t0. Agent arrays are sampled every :data:`simbench.states.STEP` seconds from t0, frame 0
being t0. The ego is referenced at its rear axle; agents at their box centre.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from simbench.geometry import join_polylines
from simbench.scene.checks import validate_scene
from simbench.states import PACIFICA, STATE_SIZE, VehicleParameters
from simbench.trajectory import Trajectory
from simbench.util.identity_memo import IdentityMemo

HISTORY_FRAMES = 16  # frames of the 1.5 s history, t0 - 1.5 s ... t0
#: Frames an agent table needs for both presets: v1.1's TTC reads frame 40 + 9 = 49; NAVSIM v1.1 caches 51.
NUM_AGENT_FRAMES = 51


class AgentType(IntEnum):
    VEHICLE = 0
    PEDESTRIAN = 1
    BICYCLE = 2
    STATIC = 3


class AreaKind(IntEnum):
    """Drivable map areas (nuPlan's ROADBLOCK, INTERSECTION and CARPARK_AREA layers)."""

    ROADBLOCK = 0
    INTERSECTION = 1
    CARPARK = 2


class NavigationCommand(IntEnum):
    LEFT = 0
    STRAIGHT = 1
    RIGHT = 2


@dataclass(frozen=True, slots=True)
class Ragged:
    """Variable-length rows in CSR layout: row ``i`` is ``values[offsets[i]:offsets[i + 1]]``."""

    values: np.ndarray
    offsets: np.ndarray

    @staticmethod
    def from_rows(rows: list, width: int | None = 2, dtype=np.float64) -> "Ragged":
        """Pack ``rows`` (each ``(n, width)``, or ``(n,)`` when ``width`` is None)."""
        shape = (-1, width) if width else (-1,)
        arrays = [np.asarray(r, dtype=dtype).reshape(shape) for r in rows]
        values = np.concatenate(arrays) if arrays else np.zeros((0, width) if width else (0,), dtype=dtype)
        offsets = np.zeros(len(rows) + 1, dtype=np.int64)
        offsets[1:] = np.cumsum([len(a) for a in arrays])
        return Ragged(values, offsets)

    def __len__(self) -> int:
        return len(self.offsets) - 1

    def __getitem__(self, i: int) -> np.ndarray:
        return self.values[self.offsets[i] : self.offsets[i + 1]]

    def lengths(self) -> np.ndarray:
        return np.diff(self.offsets)

    def row_index(self) -> np.ndarray:
        """Row of each value ``(len(values),)``."""
        return np.repeat(np.arange(len(self)), self.lengths())

    def take(self, rows: np.ndarray) -> "Ragged":
        """The rows ``rows`` (indices, in that order) as a new Ragged."""
        rows = np.asarray(rows, dtype=np.int64)
        lengths = self.lengths()[rows]
        offsets = np.zeros(len(rows) + 1, dtype=np.int64)
        offsets[1:] = np.cumsum(lengths)
        picks = np.repeat(self.offsets[rows] - offsets[:-1], lengths) + np.arange(offsets[-1])
        return Ragged(self.values[picks], offsets)

    def distances(self, point: np.ndarray, closed: bool = False) -> np.ndarray:
        """Distance [m] from ``point`` (2,) to each row read as a polyline of (x, y) points (``closed``: a ring): ``(rows,)``.

        A row of one point is that point; an empty row is infinitely far.
        """
        point = np.asarray(point, dtype=np.float64)
        values, row = self.values, self.row_index()
        start = np.arange(len(values))
        end = start + 1
        last = self.offsets[1:] - 1  # each row's last value
        has = self.lengths() > 0
        end[last[has]] = self.offsets[:-1][has] if closed else last[has]  # close the ring, or a zero-length tail segment
        a, b = values[start], values[end]
        seg = b - a
        length2 = np.einsum("sk,sk->s", seg, seg)
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.clip(np.where(length2 > 0, np.einsum("sk,sk->s", point - a, seg) / length2, 0.0), 0.0, 1.0)
        d = np.hypot(*(a + u[:, None] * seg - point).T)
        out = np.full(len(self), np.inf)
        np.minimum.at(out, row, d)
        return out

    def within(self, point: np.ndarray, radius: float, closed: bool = False) -> np.ndarray:
        """``distances(point, closed) <= radius`` per row ``(rows,)`` bool, measuring only the rows whose bounding box
        comes within ``radius`` (the same arithmetic on those rows; a row's distance is at least its box's). The
        boxes are made once per Ragged and kept: an episode crops the same map at every replan."""
        point = np.asarray(point, dtype=np.float64)
        lo, hi = _row_boxes(self)
        gap = np.hypot(np.maximum(np.maximum(lo[:, 0] - point[0], point[0] - hi[:, 0]), 0.0),
                       np.maximum(np.maximum(lo[:, 1] - point[1], point[1] - hi[:, 1]), 0.0))
        near = np.flatnonzero(gap <= radius + 1e-6)  # a margin far above the rounding of either computation
        out = np.zeros(len(self), dtype=bool)
        if len(near):
            out[near] = self.take(near).distances(point, closed) <= radius
        return out

    def validate(self, name: str, min_length: int = 0) -> None:
        if self.offsets.ndim != 1 or len(self.offsets) < 1 or self.offsets[0] != 0:
            raise ValueError(f"{name}.offsets: expected a 1-D array starting at 0, got {self.offsets[:3]}...")
        if np.any(np.diff(self.offsets) < min_length) or self.offsets[-1] != len(self.values):
            raise ValueError(f"{name}: expected rows of at least {min_length} values covering all {len(self.values)} values")


def _row_boxes(rows: Ragged) -> tuple[np.ndarray, np.ndarray]:
    """Each row's (x, y) minimum and maximum ``(rows, 2)`` (an empty row: +inf and -inf, so that it is never near),
    kept per Ragged for the last few."""
    return _ROW_BOXES.get((rows,), None, lambda: _make_row_boxes(rows))


def _make_row_boxes(rows: Ragged) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = np.full((len(rows), 2), np.inf), np.full((len(rows), 2), -np.inf)
    has = rows.lengths() > 0
    if has.any():
        starts = rows.offsets[:-1][has]
        values = rows.values[:, :2]
        lo[has], hi[has] = np.minimum.reduceat(values, starts, axis=0), np.maximum.reduceat(values, starts, axis=0)
    return lo, hi


_ROW_BOXES = IdentityMemo(16)


@dataclass(frozen=True, slots=True)
class EgoState:
    """The ego at t0: rear-axle ``pose`` (3,) world frame; ``velocity`` and ``acceleration`` (2,) in the ego frame."""

    pose: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    yaw_rate: float = 0.0  # [rad/s]
    steering_angle: float = 0.0  # [rad]
    vehicle: VehicleParameters = PACIFICA

    @staticmethod
    def from_state(state: np.ndarray, vehicle: VehicleParameters = PACIFICA) -> "EgoState":
        """The EgoState of a state vector ``(11,)`` (``simbench.states.StateIndex`` layout)."""
        return EgoState(np.array(state[:3], dtype=np.float64), np.array(state[3:5], dtype=np.float64),
                        np.array(state[5:7], dtype=np.float64), float(state[9]), float(state[7]), vehicle)


@dataclass(frozen=True, slots=True)
class EgoHistory:
    """Past ego states: times ``t`` (H,) [s] relative to t0 (<= 0, increasing) and ``states`` (H, 11)."""

    t: np.ndarray
    states: np.ndarray

    @staticmethod
    def empty() -> "EgoHistory":
        return EgoHistory(np.zeros(0), np.zeros((0, STATE_SIZE)))


@dataclass(frozen=True, slots=True)
class AgentTracks:
    """Other agents over frames at :data:`STEP`: box centre, heading, size, world-frame velocity.

    ``center`` (T, N, 2), ``heading`` (T, N), ``velocity`` (T, N, 2), ``valid`` (T, N); ``kind``,
    ``length``, ``width`` (N,). Agents absent in a frame are ``valid == False`` there, never dropped.
    """

    ids: tuple[str, ...]
    kind: np.ndarray
    length: np.ndarray
    width: np.ndarray
    center: np.ndarray
    heading: np.ndarray
    velocity: np.ndarray
    valid: np.ndarray

    @property
    def num_frames(self) -> int:
        return self.valid.shape[0]

    @property
    def num_agents(self) -> int:
        return len(self.ids)


@dataclass(frozen=True, slots=True)
class Lanes:
    """Lanes and lane connectors (junction-internal lanes): centrelines, polygons and the lane graph."""

    ids: tuple[str, ...]
    centerlines: Ragged  # (P, 2) points, one row per lane, in driving direction
    polygons: Ragged  # (Q, 2) outline vertices, one ring per lane (not closed: last != first)
    width: np.ndarray  # (L,) [m]
    successors: Ragged  # (S,) int64 lane indices
    on_route: np.ndarray  # (L,) bool
    is_connector: np.ndarray  # (L,) bool
    speed_limit: np.ndarray  # (L,) [m/s], NaN where unknown

    def chain_centerline(self, chain) -> np.ndarray:
        """The centrelines of the lanes ``chain`` (indices, in driving order) joined into one polyline ``(C, 2)``,
        without repeated points: a route's centreline, the EP and LK reference."""
        return join_polylines([self.centerlines[i] for i in chain])


@dataclass(frozen=True, slots=True)
class Areas:
    """Drivable areas: roadblocks (a road's lanes together), intersections and car parks, as polygon rings."""

    ids: tuple[str, ...]
    kind: np.ndarray  # (A,) int8 AreaKind
    polygons: Ragged


@dataclass(frozen=True, slots=True)
class RedLights:
    """Red-light polygons (on-route connectors whose light is red) and, per agent frame, which are red."""

    ids: tuple[str, ...]
    polygons: Ragged
    active: np.ndarray  # (T, R) bool

    @staticmethod
    def empty(num_frames: int = NUM_AGENT_FRAMES) -> "RedLights":
        return RedLights((), Ragged.from_rows([]), np.zeros((num_frames, 0), bool))


@dataclass(frozen=True, slots=True)
class MapGeometry:
    """Map within the scoring radius, the route, and the reference centreline (EP and LK)."""

    lanes: Lanes
    areas: Areas
    route: np.ndarray  # (K,) int64 lane indices in driving order
    centerline: np.ndarray  # (C, 2) world frame


@dataclass(frozen=True, slots=True)
class SceneMeta:
    scene_id: str
    scenario: str = ""
    seed: int = 0
    t0: float = 0.0  # [s] scenario time of frame 0


@dataclass(frozen=True, slots=True)
class Scene:
    """One scene at t0. ``reference`` is the PDM-Closed plan, ``human`` the expert's future (ego frame)."""

    meta: SceneMeta
    ego: EgoState
    history: EgoHistory
    agents: AgentTracks
    map: MapGeometry
    red_lights: RedLights
    reference: Trajectory | None = None
    human: Trajectory | None = None
    command: NavigationCommand = NavigationCommand.STRAIGHT
    past_agents: AgentTracks | None = None  # the agents over the 1.5 s before t0 (last frame = t0), for observations

    def validate(self) -> "Scene":
        """Check shapes, dtypes and values; raise ``ValueError`` naming the field. Returns ``self``."""
        validate_scene(self)
        return self
