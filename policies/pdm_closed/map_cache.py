"""Reusing the scoring index's map part between replans: the observation's lanes and areas (cropped around the ego)
are new records at every replan, but mostly the same ones, and triangulating them is most of an index's cost."""

from __future__ import annotations

import dataclasses

import numpy as np

from simbench import Ragged, Scene, SceneIndex


def same_records(a, b) -> bool:
    """Whether two map records (``Lanes``, ``Areas``: dataclasses of tuples, arrays and ``Ragged``) hold the same values."""
    if a is b:
        return True
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        if not (isinstance(a, np.ndarray) and isinstance(b, np.ndarray)) or a.shape != b.shape or a.dtype != b.dtype:
            return False
        return bool(np.array_equal(a, b, equal_nan=a.dtype.kind == "f"))
    if isinstance(a, Ragged) or dataclasses.is_dataclass(a):
        if type(a) is not type(b):
            return False
        return all(same_records(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))
    return a == b


class MapIndexCache:
    """The :class:`SceneIndex` of the latest scene, whose map polygon indexes the next scene reuses when its lanes and
    areas hold the same values (the next scene then carries the cached records, equal to its own)."""

    def __init__(self) -> None:
        self._last: SceneIndex | None = None

    def index(self, scene: Scene) -> SceneIndex:
        """``SceneIndex.build(scene)``, reusing the latest index's map part where the map is the same."""
        last = self._last
        if last is not None and same_records(last.scene.map.lanes, scene.map.lanes) and same_records(
            last.scene.map.areas, scene.map.areas
        ):
            cached = dataclasses.replace(scene.map, lanes=last.scene.map.lanes, areas=last.scene.map.areas)
            self._last = SceneIndex.build(dataclasses.replace(scene, map=cached), same_map=last)
        else:
            self._last = SceneIndex.build(scene)
        return self._last


__all__ = ["MapIndexCache", "same_records"]
