"""Reward specs: which scorer preset a GRPO reward is, optionally with the caller's weights.

A reward is a :class:`simbench.Preset` and nothing more: its total is ``simbench.combine``, the one score
formula, so a reward can never drift from the benchmark's score.

- ``pdms``: the WAM-Flow paper's Eq. 9, ``NC * DAC * (5*EP + 5*TTC + 2*C) / 12``, which is NAVSIM v1.1's
  PDMS (preset ``navsim-v1.1``; its DDC weight is 0).
- ``epdms``: NAVSIM v2.2's EPDMS (preset ``navsim-v2.2``).
- ``reward_spec("pdms", {"ep": 5, "ttc": 20, "c": 2})``: the same preset with its weighted metrics and
  their weights replaced (the paper's Table 3 ablation); the multipliers stay.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass

from rewards.errors import RewardInputError
from simbench import PRESETS, Preset, preset


@dataclass(frozen=True, slots=True)
class RewardSpec:
    """A named reward: ``preset`` scores the plans and ``combine(filtered, preset)`` is the reward."""

    name: str
    preset: Preset

    @property
    def weights(self) -> tuple[tuple[str, float], ...]:
        """The weighted metrics and their weights: the preset's own (one source of truth)."""
        return self.preset.weights


REWARDS: dict[str, RewardSpec] = {
    "pdms": RewardSpec("pdms", preset("navsim-v1.1")),
    "epdms": RewardSpec("epdms", preset("navsim-v2.2")),
}


def reward_spec(name: str | RewardSpec = "pdms", weights: Mapping[str, float] | None = None) -> RewardSpec:
    """The reward ``name`` (one of ``REWARDS``, or a preset's name such as ``navsim-v1.1``), with ``weights``
    (metric -> non-negative weight, e.g. ``{"ep": 5, "ttc": 20, "c": 2}``) in place of its weighted metrics.

    Errors are :class:`RewardInputError` (a ``ValueError``) naming the unknown reward or metric, or the bad
    weight, and listing what is known.
    """
    base = _base_spec(name)
    if weights is None:
        return base
    if not isinstance(weights, Mapping):
        raise RewardInputError(f"weights: expected a mapping of metric name to weight, got {type(weights).__name__}")
    try:  # the types join the cache key: True == 1 and both hash alike, but only 1 is a weight
        key = tuple((k, type(k), w, type(w)) for k, w in weights.items())
        hash(key)
    except TypeError:  # an unhashable key or weight: the checks name it
        return _with_weights(base, tuple(weights.items()))
    return _cached_with_weights(base, key)


@functools.lru_cache(maxsize=256)
def _cached_with_weights(base: RewardSpec, key: tuple) -> RewardSpec:
    """Cached: a trainer sends the same weights on every call, and checking them builds a Preset per metric."""
    return _with_weights(base, tuple((k, w) for k, _, w, _ in key))


def _with_weights(base: RewardSpec, pairs: tuple) -> RewardSpec:
    """``base`` with its weighted metrics replaced by ``pairs`` ``(name, weight)``, each checked."""
    checked = tuple((_metric_name(k, base), _weight(k, w)) for k, w in pairs)
    if not checked or sum(w for _, w in checked) <= 0.0:
        raise RewardInputError(f"weights: expected at least one positive weight, got {dict(pairs)}")
    label = ",".join(f"{k}={w:g}" for k, w in checked)
    new_preset = dataclasses.replace(base.preset, name=f"{base.preset.name}[{label}]", weights=checked)
    return RewardSpec(f"{base.name}[{label}]", new_preset)


def _base_spec(name: str | RewardSpec) -> RewardSpec:
    if isinstance(name, RewardSpec):
        return name
    if isinstance(name, str):
        if name in REWARDS:
            return REWARDS[name]
        if name in PRESETS:
            return RewardSpec(name, PRESETS[name])
    known = ", ".join([*REWARDS, *PRESETS])
    raise RewardInputError(f"reward: unknown reward {name!r}; known: {known}")


def _metric_name(name: object, base: RewardSpec) -> str:
    if not isinstance(name, str):
        raise RewardInputError(f"weights: expected metric names as keys, got {name!r:.80}")
    if name in base.preset.multipliers:
        raise RewardInputError(
            f"weights[{name!r}]: {name} multiplies the {base.name} reward (multipliers: {', '.join(base.preset.multipliers)}); "
            "it takes no weight"
        )
    try:  # the preset's own check names the unknown metric and lists the known ones
        dataclasses.replace(base.preset, weights=((name, 1.0),))
    except ValueError as e:
        raise RewardInputError(f"weights[{name!r}]: {e}") from None
    return name


def _weight(name: str, weight: object) -> float:
    if isinstance(weight, bool) or not isinstance(weight, numbers.Real):
        raise RewardInputError(f"weights[{name!r}]: expected a number, got {weight!r:.80}")
    try:
        value = float(weight)
    except OverflowError:  # an int past float range
        value = math.inf
    if not (math.isfinite(value) and value >= 0.0):
        raise RewardInputError(f"weights[{name!r}]: expected a finite non-negative number, got {weight!r}")
    return value


__all__ = ["REWARDS", "RewardSpec", "reward_spec"]
