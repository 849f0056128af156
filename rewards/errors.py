"""The reward service's input errors: each names the field, what was expected and what was given."""

from __future__ import annotations


class RewardInputError(ValueError):
    """A request field is malformed (shape, type, NaN or inf, an unknown reward, metric or advantage kind)."""


class UnknownScene(ValueError):
    """A scene id that the cache does not hold. ``scene_id`` is the id asked for."""

    def __init__(self, scene_id: str, detail: str = ""):
        self.scene_id = scene_id
        super().__init__(f"scene_ids: unknown scene id {scene_id!r}{detail}")


__all__ = ["RewardInputError", "UnknownScene"]
