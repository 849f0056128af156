"""Shape, dtype and value checks for a :class:`simbench.scene.record.Scene`; errors name the field."""

from __future__ import annotations

import numpy as np

from simbench.states import STATE_SIZE


def _check(name: str, array: np.ndarray, shape: tuple, dtype_kind: str, finite: bool = True) -> None:
    """``shape`` entries of None match any size."""
    if not isinstance(array, np.ndarray):
        raise ValueError(f"{name}: expected a numpy array, got {type(array).__name__}")
    if array.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, array.shape)):
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name}: expected shape {want}, got {array.shape}")
    if array.dtype.kind not in dtype_kind:
        raise ValueError(f"{name}: expected dtype kind {dtype_kind!r}, got {array.dtype}")
    if finite and array.dtype.kind == "f" and not np.all(np.isfinite(array)):
        raise ValueError(f"{name}: expected finite values, got NaN or inf")


def validate_scene(scene) -> None:
    ego = scene.ego
    _check("ego.pose", ego.pose, (3,), "f")
    _check("ego.velocity", ego.velocity, (2,), "f")
    _check("ego.acceleration", ego.acceleration, (2,), "f")
    h = scene.history
    _check("history.t", h.t, (None,), "f")
    _check("history.states", h.states, (len(h.t), STATE_SIZE), "f")
    if len(h.t) and (np.any(h.t[1:] <= h.t[:-1]) or h.t[-1] > 1e-9):  # compared, not subtracted: no overflow
        raise ValueError(f"history.t: expected strictly increasing times <= 0 s, got {h.t.tolist()}")
    _validate_agents(scene.agents)
    if scene.past_agents is not None:
        _validate_agents(scene.past_agents, "past_agents")
    _validate_map(scene.map)
    r = scene.red_lights
    r.polygons.validate("red_lights.polygons", min_length=3)
    _check("red_lights.active", r.active, (scene.agents.num_frames, len(r.ids)), "b")
    if len(r.polygons) != len(r.ids):
        raise ValueError(f"red_lights.polygons: expected {len(r.ids)} polygons (one per id), got {len(r.polygons)}")


def _validate_agents(a, field: str = "agents") -> None:
    t, n = a.valid.shape if a.valid.ndim == 2 else (None, None)
    _check(f"{field}.valid", a.valid, (None, None), "b")
    if len(a.ids) != n:
        raise ValueError(f"{field}.ids: expected {n} ids (one per agent column), got {len(a.ids)}")
    if len(set(a.ids)) != len(a.ids):
        raise ValueError(f"{field}.ids: expected unique ids, got duplicates")
    _check(f"{field}.kind", a.kind, (n,), "iu")
    if n and (a.kind.min() < 0 or a.kind.max() > 3):
        raise ValueError(f"{field}.kind: expected values in 0..3 (vehicle, pedestrian, bicycle, static), got {np.unique(a.kind)}")
    _check(f"{field}.length", a.length, (n,), "f")
    _check(f"{field}.width", a.width, (n,), "f")
    if n and (np.any(a.length <= 0) or np.any(a.width <= 0)):
        raise ValueError(f"{field}.length/width: expected positive box sizes [m]")
    _check(f"{field}.center", a.center, (t, n, 2), "f", finite=False)
    _check(f"{field}.heading", a.heading, (t, n), "f", finite=False)
    _check(f"{field}.velocity", a.velocity, (t, n, 2), "f", finite=False)
    for name, arr in (("center", a.center), ("heading", a.heading), ("velocity", a.velocity)):
        if not np.all(np.isfinite(arr[a.valid])):
            raise ValueError(f"{field}.{name}: expected finite values wherever valid, got NaN or inf")


def _validate_map(m) -> None:
    lanes = m.lanes
    count = len(lanes.ids)
    lanes.centerlines.validate("map.lanes.centerlines", min_length=2)
    lanes.polygons.validate("map.lanes.polygons", min_length=2)
    for i in np.flatnonzero(np.diff(lanes.polygons.offsets) < 3):  # a lane without length is its one point twice
        row = lanes.polygons[int(i)]
        if not np.array_equal(row[0], row[1]):
            raise ValueError(f"map.lanes.polygons[{i}]: expected a ring of at least 3 points (or a zero-length lane's "
                             f"one point twice), got {row.tolist()}")
    lanes.successors.validate("map.lanes.successors")
    for name, ragged in (("centerlines", lanes.centerlines), ("polygons", lanes.polygons), ("successors", lanes.successors)):
        if len(ragged) != count:
            raise ValueError(f"map.lanes.{name}: expected {count} rows (one per lane), got {len(ragged)}")
    _check("map.lanes.width", lanes.width, (count,), "f")
    _check("map.lanes.on_route", lanes.on_route, (count,), "b")
    _check("map.lanes.is_connector", lanes.is_connector, (count,), "b")
    _check("map.lanes.speed_limit", lanes.speed_limit, (count,), "f", finite=False)
    if len(lanes.successors.values) and (lanes.successors.values.min() < 0 or lanes.successors.values.max() >= count):
        raise ValueError(f"map.lanes.successors: expected lane indices in 0..{count - 1}")
    areas = m.areas
    areas.polygons.validate("map.areas.polygons", min_length=3)
    _check("map.areas.kind", areas.kind, (len(areas.ids),), "iu")
    _check("map.route", m.route, (None,), "iu")
    if len(m.route) and (m.route.min() < 0 or m.route.max() >= count):
        raise ValueError(f"map.route: expected lane indices in 0..{count - 1}, got {m.route.tolist()}")
    _check("map.centerline", m.centerline, (None, 2), "f")
