"""Batched GRPO rewards: B scenes x G plans scored in one call, from a scene cache.

Each scene is made ready once per reward preset and kept in an LRU (:class:`RewardScorer`): its indexes
are built, and its reference (PDM-Closed) and human rows simulated and scored, once, not once per call.
EP is normalised pairwise (each plan against the reference only), so a plan's reward is exactly what it
gets scored alone, whatever else is in its group or batch.
"""

from __future__ import annotations

import dataclasses
import functools
import threading
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rewards.advantages import ADVANTAGES, group_advantages
from rewards.errors import RewardInputError, UnknownScene
from rewards.specs import RewardSpec, reward_spec
from simbench import STEP, PreparedScene, Preset, SceneCache, Scores, score_prepared

NUM_POSES = 8  # NAVSIM's plan: 8 rear-axle poses at 0.5 s
POSE_INTERVAL = 0.5  # [s]


@dataclass(frozen=True, slots=True)
class RewardBatch:
    """Rewards of B scenes x G plans. Every array is ``(B, G)`` float64.

    ``sub_scores``: each sub-score after the human filter (``nc``, ``dac``, ``ep``, ``ttc``, ``c``, ...);
    ``first_violation_s``: seconds from t0 of each metric's first violation after the human filter
    (NaN: none; the scored states are 0.1 s apart, so values are multiples of 0.1).
    """

    rewards: np.ndarray
    advantages: np.ndarray
    sub_scores: dict[str, np.ndarray]
    first_violation_s: dict[str, np.ndarray]


class RewardScorer:
    """Scores plan groups on the scenes of ``cache`` (a folder or an open :class:`simbench.SceneCache`).

    Holds up to ``max_scenes`` :class:`simbench.PreparedScene`, one per (scene id, reward preset), least
    recently used evicted first. An ``OrderedDict`` rather than ``functools.lru_cache``: the cache belongs to this
    scorer (a decorated method would pin ``self`` in a module-level cache), its size is set per scorer,
    and a scene prepared under one preset lends its index to the same scene under another. Safe to call
    from several threads: the LRU is guarded by a lock, scoring runs outside it. ``hits`` and ``misses``
    count the LRU's lookups.
    """

    def __init__(self, cache: str | Path | SceneCache, max_scenes: int = 256):
        if isinstance(max_scenes, bool) or not isinstance(max_scenes, int) or max_scenes < 1:
            raise RewardInputError(f"max_scenes: expected a positive integer, got {max_scenes!r:.80}")
        self.cache = cache if isinstance(cache, SceneCache) else SceneCache(cache)
        self.max_scenes = max_scenes
        self._known = frozenset(e.scene_id for e in self.cache.entries)
        self._prepared: OrderedDict[tuple[str, Preset], PreparedScene] = OrderedDict()
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0

    @property
    def scene_ids(self) -> list[str]:
        """The cache's scene ids, in its index order."""
        return [e.scene_id for e in self.cache.entries]

    def score_batch(
        self,
        scene_ids: Sequence[str],
        trajectories: np.ndarray,
        reward: str | RewardSpec = "pdms",
        weights: Mapping[str, float] | None = None,
        advantage: str = "mean",
    ) -> RewardBatch:
        """Rewards of ``trajectories`` ``(B, G, 8, 3)`` (rear-axle x, y, heading in each scene's ego frame at t0,
        at 0.5 s) on scenes ``scene_ids`` (B), under ``reward`` with ``weights`` replaced, and their group
        ``advantage`` (one of ``ADVANTAGES``). Every input is checked before any scene is scored."""
        spec = reward_spec(reward, weights)
        if advantage not in ADVANTAGES:
            raise RewardInputError(f"advantage: unknown kind {advantage!r}; known: {', '.join(ADVANTAGES)}")
        ids = self._check_ids(scene_ids)
        plans = _check_trajectories(trajectories, len(ids))
        if not ids:
            empty = np.zeros(plans.shape[:2])
            return RewardBatch(empty, empty.copy(), {}, {})
        scores = score_prepared(self.prepared_many(ids, spec.preset), plans, spec.preset, POSE_INTERVAL)
        return RewardBatch(scores.score, group_advantages(scores.score, advantage), scores.filtered,
                           _first_violation_s(scores))

    def prepared_many(self, scene_ids: Sequence[str], preset: Preset) -> list[PreparedScene]:
        """:meth:`prepared` for each of ``scene_ids``: the LRU's hits taken under one lock, the misses built after."""
        base = _without_weights(preset)
        out: list[PreparedScene | None] = []
        with self._lock:
            for i in scene_ids:
                entry = self._prepared.get((i, base))
                if entry is not None:
                    self._prepared.move_to_end((i, base))
                    self.hits += 1
                out.append(entry)
        return [self.prepared(i, preset) if e is None else e for i, e in zip(scene_ids, out)]

    def prepared(self, scene_id: str, preset: Preset) -> PreparedScene:
        """The scene ``scene_id`` made ready to score under ``preset`` (from the LRU, or built and added). Presets
        that differ only in their weights share one: the reference and human rows do not depend on them."""
        key = (scene_id, _without_weights(preset))
        with self._lock:
            entry = self._prepared.get(key)
            if entry is not None:
                self._prepared.move_to_end(key)
                self.hits += 1
                return entry
            self.misses += 1
            same_scene = next((e for (i, _), e in self._prepared.items() if i == scene_id), None)
        entry = PreparedScene.build(self.cache.load(scene_id) if same_scene is None else same_scene.index, preset)
        with self._lock:
            self._prepared[key] = entry
            self._prepared.move_to_end(key)
            while len(self._prepared) > self.max_scenes:
                self._prepared.popitem(last=False)
        return entry

    def _check_ids(self, scene_ids: Sequence[str]) -> list[str]:
        if isinstance(scene_ids, (str, bytes)) or not isinstance(scene_ids, Sequence):
            raise RewardInputError(f"scene_ids: expected a list of scene id strings, got {type(scene_ids).__name__}")
        for k, i in enumerate(scene_ids):
            if not isinstance(i, str):
                raise RewardInputError(f"scene_ids[{k}]: expected a scene id string, got {i!r:.80}")
            if i not in self._known:
                raise UnknownScene(i, f" ({len(self._known)} scenes in {self.cache.folder})")
        return list(scene_ids)


def _check_trajectories(trajectories: object, b: int) -> np.ndarray:
    """``trajectories`` as a finite float64 array ``(b, G, 8, 3)``, G >= 1 (any G when ``b`` is 0)."""
    try:
        given = np.asarray(trajectories)
    except (TypeError, ValueError):  # ragged nested lists
        raise RewardInputError(f"trajectories: expected numbers of shape ({b}, G, {NUM_POSES}, 3), got a ragged array") from None
    if given.dtype.kind not in "fiu":
        raise RewardInputError(f"trajectories: expected numbers of shape ({b}, G, {NUM_POSES}, 3), got dtype {given.dtype}")
    if b == 0 and given.size == 0:
        return np.zeros((0, given.shape[1] if given.ndim == 4 else 0, NUM_POSES, 3))
    if given.ndim != 4 or given.shape[0] != b or given.shape[1] < 1 or given.shape[2:] != (NUM_POSES, 3):
        raise RewardInputError(
            f"trajectories: expected shape ({b}, G, {NUM_POSES}, 3) for {b} scene ids with G >= 1, got {given.shape}"
        )
    plans = given.astype(np.float64, copy=False)
    if not np.all(np.isfinite(plans)):
        index = tuple(int(i) for i in np.argwhere(~np.isfinite(plans))[0])
        raise RewardInputError(f"trajectories[{', '.join(map(str, index))}]: expected a finite number, got {plans[index]}")
    return plans


def _first_violation_s(scores: Scores) -> dict[str, np.ndarray]:
    """Seconds from t0 of each metric's first violation ``(B, G)`` (NaN: none), after the human filter
    (:meth:`Scores.filtered_first_step`'s rule: no violation where the filter made the sub-score 1), in one block for
    every metric (one where per metric is most of a small batch's bookkeeping)."""
    per_second = round(1.0 / STEP)  # divide by the integer 10 so that step 33 is 3.3 s exactly, not 33 * 0.1
    names = list(scores.first_step)
    if not names:
        return {}
    steps = np.array([scores.first_step[k] for k in names])
    filtered = [k in scores.filtered for k in names]
    if all(filtered):
        steps = np.where(np.array([scores.filtered[k] for k in names]) >= 1.0, -1, steps)
    else:  # a name without a filtered sub-score keeps its raw first step (as filtered_first_step does)
        steps = np.array(list(scores.filtered_first_step().values()))
    return dict(zip(names, np.where(steps < 0, np.nan, steps / per_second)))


@functools.lru_cache(maxsize=64)
def _without_weights(preset: Preset) -> Preset:
    """``preset`` less what a PreparedScene does not depend on (its names and weights): the LRU's key."""
    return dataclasses.replace(preset, name="", score_name="", weights=())


@functools.lru_cache(maxsize=4)
def _scorer_for(cache: str | Path | SceneCache) -> RewardScorer:
    return RewardScorer(cache)


def score_batch(
    cache: str | Path | SceneCache,
    scene_ids: Sequence[str],
    trajectories: np.ndarray,
    reward: str | RewardSpec = "pdms",
    weights: Mapping[str, float] | None = None,
    advantage: str = "mean",
) -> RewardBatch:
    """:meth:`RewardScorer.score_batch` on ``cache``, with a scorer kept per cache (the last 4 used): a script's
    repeated calls reuse its prepared scenes. A cache rebuilt in place needs a new process or a RewardScorer."""
    key = cache if isinstance(cache, SceneCache) else str(Path(cache).resolve())
    return _scorer_for(key).score_batch(scene_ids, trajectories, reward, weights, advantage)


__all__ = ["RewardBatch", "RewardScorer", "score_batch"]
