"""PDM-Closed's paths: a polyline of rear-axle poses, interpolated over arc length (NAVSIM's ``PDMPath``).

A path is a list of vertex poses ``(C, 3)`` (world frame, metres, radians). Vertex headings follow nuPlan's
baseline paths: each vertex points at its successor, the last repeats the one before. ``interpolate``
interpolates x, y and the unwrapped heading linearly in arc length, as ``PDMPath.interpolate``
(``navsim/planning/simulation/planner/pdm_planner/utils/pdm_path.py``), so headings change smoothly between
vertices rather than jumping at each (``simbench.polyline_poses`` takes each segment's own heading). The
offset paths move each vertex along its own heading + pi/2 (``pdm_geometry_utils.parallel_discrete_path``).

nuPlan's baseline paths, which ``PDMPath`` was written for, have a point every 2 to 30 cm
(motional/nuplan-devkit#89). simbench's centrelines carry SUMO's shape points, often tens of metres apart on
curves, where interpolated vertex headings would lead the line by half a vertex's turn and the tracker would
cut every curve (0.4 m inside on the smooth_curve fixture, enough to leave a 3.2 m lane). So a centreline is
resampled every :data:`VERTEX_SPACING` first: the path is the same line, with nuPlan's density.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from simbench import PolylineIndex, wrap_angle

MIN_DISTANCE = 1e-5  # [m] interpolate clips distances to [MIN_DISTANCE, length], as PDMPath
VERTEX_SPACING = 0.25  # [m] at most between a centreline's vertices (nuPlan's baseline paths: 0.02 to 0.3 m)


def resample(points: np.ndarray, spacing: float = VERTEX_SPACING) -> np.ndarray:
    """``points`` ``(C, 2)`` with vertices added along each segment so that none is longer than ``spacing``."""
    seg = np.diff(points, axis=0)
    pieces = np.maximum(np.ceil(np.linalg.norm(seg, axis=1) / spacing).astype(int), 1)
    starts = np.repeat(points[:-1], pieces, axis=0)
    fractions = np.concatenate([np.arange(n) / n for n in pieces])[:, None]
    return np.vstack([starts + fractions * np.repeat(seg, pieces, axis=0), points[-1:]])


def vertex_headings(points: np.ndarray) -> np.ndarray:
    """Heading [rad] of each vertex of ``points`` ``(C, 2)`` towards its successor; the last repeats the one before."""
    step = np.diff(points, axis=0)
    heading = np.arctan2(step[:, 1], step[:, 0])
    return np.append(heading, heading[-1])


def _distinct(rows: np.ndarray) -> np.ndarray:
    """``rows`` (points or poses) without those whose x, y repeat the previous row's."""
    keep = np.ones(len(rows), bool)
    keep[1:] = np.any(np.diff(rows[:, :2], axis=0) != 0.0, axis=1)
    return rows[keep]


def drop_collinear(line: np.ndarray) -> np.ndarray:
    """``line`` ``(L, 2)`` without the interior vertices that lie on a straight run: the same line."""
    if len(line) < 3:
        return line
    return _drop_collinear(np.ascontiguousarray(line, dtype=np.float64))


@njit(cache=True, error_model="numpy")
def _drop_collinear(line):
    """A vertex is on a straight run when ``|u x w| <= 1e-9 |u| |w|`` and ``u . w > 0`` for the segments ``u`` before it
    and ``w`` after it: numpy's formulation (``np.linalg.norm`` of a 2-vector is ``sqrt(x * x + y * y)``) in one
    compiled pass, as numpy calls it was a tenth of a PDM-Closed plan."""
    keep = np.ones(len(line), np.bool_)
    for i in range(1, len(line) - 1):
        ux, uy = line[i, 0] - line[i - 1, 0], line[i, 1] - line[i - 1, 1]
        wx, wy = line[i + 1, 0] - line[i, 0], line[i + 1, 1] - line[i, 1]
        cross = ux * wy - uy * wx
        straight = abs(cross) <= 1e-9 * math.sqrt(ux * ux + uy * uy) * math.sqrt(wx * wx + wy * wy) and ux * wx + uy * wy > 0
        keep[i] = not straight
    return line[keep]


@dataclass(frozen=True)
class PDMPath:
    """Vertex poses ``poses`` ``(C, 3)`` (heading unwrapped) and their arc lengths ``progress`` ``(C,)`` [m]."""

    poses: np.ndarray
    progress: np.ndarray

    @classmethod
    def from_poses(cls, poses: np.ndarray) -> PDMPath:
        """A path through vertex poses ``(C, 3)``; consecutive repeated points are dropped (a zero-length segment
        has no direction, and NAVSIM's interpolator turns it into NaN)."""
        poses = _distinct(np.asarray(poses, dtype=np.float64)).copy()
        if len(poses) < 2:
            raise ValueError(f"PDMPath: expected at least two distinct points, got {len(poses)}")
        poses[:, 2] = np.unwrap(poses[:, 2])
        progress = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1))])
        return cls(poses, progress)

    @classmethod
    def from_points(cls, points: np.ndarray, spacing: float | None = VERTEX_SPACING) -> PDMPath:
        """A path along a centreline ``(C, 2)``, resampled every ``spacing`` metres (None: as given), vertex
        headings as nuPlan's baseline paths."""
        points = _distinct(np.asarray(points, dtype=np.float64))
        if len(points) < 2:
            raise ValueError(f"PDMPath: expected a centreline of at least two distinct points, got {len(points)}")
        if spacing is not None:
            points = resample(points, spacing)
        return cls.from_poses(np.column_stack([points, vertex_headings(points)]))

    @property
    def length(self) -> float:
        return float(self.progress[-1])

    @property
    def points(self) -> np.ndarray:
        return self.poses[:, :2]

    def parallel(self, offset: float) -> PDMPath:
        """The path moved ``offset`` metres to the left of each vertex's heading, keeping the vertex headings."""
        normal = self.poses[:, 2] + np.pi / 2
        moved = self.poses.copy()
        moved[:, 0] += np.cos(normal) * offset
        moved[:, 1] += np.sin(normal) * offset
        return PDMPath.from_poses(moved)

    def interpolate(self, distances) -> np.ndarray:
        """Poses ``(..., 3)`` at arc lengths ``distances`` [m], clipped to the path; heading in [-pi, pi]."""
        d = np.clip(np.asarray(distances, dtype=np.float64), MIN_DISTANCE, self.length)
        out = np.stack([np.interp(d, self.progress, column) for column in self._pose_columns], axis=-1)
        out[..., 2] = wrap_angle(out[..., 2])
        return out

    def project(self, points: np.ndarray) -> np.ndarray:
        """Arc length [m] of the nearest point of the path to each of ``points`` ``(..., 2)`` (shapely's ``project``),
        on the line without its collinear vertices (the same line and arc lengths, far fewer segments)."""
        arc, _ = self.outline_index.project(np.asarray(points, dtype=np.float64))
        return arc

    @functools.cached_property
    def outline_index(self) -> PolylineIndex:
        """The :class:`PolylineIndex` of :attr:`outline`, built once: a route's paths outlive an episode's replans
        (``proposals.route_paths``), and each replan projects hundreds of obstacle centroids on each (bit for bit what
        :func:`polyline_project` gives)."""
        return PolylineIndex.build(self.outline)

    @functools.cached_property
    def outline(self) -> np.ndarray:
        """The path's points ``(L, 2)`` without the vertices inside straight runs (resampling adds many)."""
        return drop_collinear(self.points)

    def substring(self, start: float, end: float) -> np.ndarray:
        """The polyline ``(M, 2)`` between arc lengths ``start`` and ``end`` (clipped to the path), its ends interpolated.

        NAVSIM's fast path keeps only the vertices inside the interval, which on nuPlan's dense baseline paths
        is within a vertex spacing; on SUMO's sparse centrelines it could start the corridor tens of metres
        ahead, so the exact cut (NAVSIM's fallback, ``shapely.ops.substring``) is taken.
        """
        start, end = np.clip([start, end], 0.0, self.length)
        # The vertices with start < progress < end: progress increases, so a slice (a mask would scan every vertex).
        inner = slice(np.searchsorted(self.progress, start, side="right"), np.searchsorted(self.progress, end, side="left"))
        ends = self.interpolate(np.array([start, end]))[:, :2]  # both ends in one call (interpolate is elementwise)
        return np.vstack([ends[:1], self.points[inner], ends[1:]])

    @functools.cached_property
    def _pose_columns(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """x, y and heading of the vertices as contiguous arrays (np.interp copies a strided column on every call)."""
        return tuple(np.ascontiguousarray(self.poses[:, k]) for k in range(3))


__all__ = ["MIN_DISTANCE", "VERTEX_SPACING", "PDMPath", "resample", "vertex_headings"]
