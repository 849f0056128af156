"""A scene file of either form, chosen by its name: ``*.json`` is the JSON form, anything else the binary form."""

from __future__ import annotations

import os
from pathlib import Path

from simbench.scene.binary_form import load_scene_binary, save_scene_binary
from simbench.scene.json_form import load_scene_json, save_scene_json
from simbench.scene.record import Scene


def load_scene(path: str | os.PathLike) -> Scene:
    """The scene in ``path``: the JSON form (:mod:`~simbench.scene.json_form`) for ``*.json``, else the binary form,
    memory-mapped (:mod:`~simbench.scene.binary_form`). Both are validated."""
    return load_scene_json(path) if Path(path).suffix == ".json" else load_scene_binary(path)


def save_scene(scene: Scene, path: str | os.PathLike) -> None:
    """Write ``scene`` atomically, in the JSON form for ``*.json``, else in the binary form."""
    if Path(path).suffix == ".json":
        save_scene_json(scene, path)
    else:
        save_scene_binary(scene, path)


__all__ = ["load_scene", "save_scene"]
