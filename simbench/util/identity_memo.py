"""Values computed from objects that cannot be hashed (arrays, records of arrays), kept by the objects' identity."""

from __future__ import annotations

from typing import Callable, Hashable, TypeVar

T = TypeVar("T")


class IdentityMemo:
    """The last ``size`` values of ``make()``, keyed by the identity of ``objects`` and a hashable ``extra``. Each entry
    holds its objects, so that no other object can take their ids while it is kept; oldest evicted first. For inputs
    that stay the same objects across many calls (an episode's map, asked at every replan)."""

    def __init__(self, size: int = 16) -> None:
        self.size = size
        self._entries: dict[tuple, tuple] = {}

    def get(self, objects: tuple, extra: Hashable, make: Callable[[], T]) -> T:
        key = (tuple(id(o) for o in objects), extra)
        hit = self._entries.get(key)
        if hit is not None and all(a is b for a, b in zip(hit[0], objects)):
            return hit[1]
        value = make()
        if len(self._entries) >= self.size:
            self._entries.pop(next(iter(self._entries)))
        self._entries[key] = (objects, value)
        return value

    def peek(self, objects: tuple, extra: Hashable) -> T | None:
        """The value kept for ``objects`` and ``extra``, or None (nothing is made)."""
        hit = self._entries.get((tuple(id(o) for o in objects), extra))
        return hit[1] if hit is not None and all(a is b for a, b in zip(hit[0], objects)) else None

    def clear(self) -> None:
        self._entries.clear()
