"""Scoring G trajectories of one scene in one vectorised call (NAVSIM's PDMS / EPDMS pipeline).

The pipeline, whose order the data dependencies fix:

1. resample the G plans, the reference (PDM-Closed) plan and, for a preset with the human filter,
   the human's future onto 41 states, and simulate all of them in one tracker call;
2. derive the ego areas and compute every registered sub-metric per row;
3. normalise EP **pairwise**: each plan against the reference only, so a plan scores exactly what it
   would scored alone with the reference (NAVSIM normalises by the max over the whole call);
4. EC against the previous plans' simulated states, when given;
5. the human filter, then ``prod(multipliers) * weighted mean``.

A :class:`PreparedScene` runs steps 1-3 for the reference and human rows once; scoring with it then
simulates only the plan rows, with bit-identical results.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from simbench.metrics import METRICS, SCENE_BATCH_METRICS, MetricResult, extended_comfort, raw_progress
from simbench.metrics.rollout import STATE_METRICS, EgoRollout, box_geometry
from simbench.presets import Preset
from simbench.presets import preset as get_preset
from simbench.scene.index import SceneIndex
from simbench.scene.record import Scene
from simbench.states import STATE_SIZE
from simbench.tracking import Tracker, initial_state
from simbench.trajectory import NUM_STATES, Trajectory, resample_plan, resample_poses

EC_SHIFT = 5  # steps between consecutive plans (0.5 s), NAVSIM's and the default
#: Preset fields that may differ between a PreparedScene's preset and the one it scores under.
_FREE_FIELDS = ("name", "score_name", "weights")


@dataclass(frozen=True, slots=True)
class Scores:
    """Sub-scores and totals for G plans. Arrays are ``(G,)`` unless noted.

    ``raw``: each sub-metric as computed; ``filtered``: after the human filter (equal to ``raw`` for
    presets without it); ``first_step``: state index of each metric's first violation (-1: none);
    ``progress``: raw progress [m]; ``states``: simulated states ``(G, 41, 11)``. Metrics that could
    not be computed (EC without previous plans) are absent and their weight is dropped.
    """

    preset: str
    raw: dict[str, np.ndarray]
    filtered: dict[str, np.ndarray]
    first_step: dict[str, np.ndarray]
    score: np.ndarray
    progress: np.ndarray
    states: np.ndarray

    def __len__(self) -> int:
        return len(self.score)

    def filtered_first_step(self) -> dict[str, np.ndarray]:
        """``first_step`` with the human filter applied: -1 (no violation) where the filtered value is 1."""
        names = [k for k in self.first_step if k in self.filtered]
        out = dict(self.first_step)
        if names:  # one where for every metric: per metric, it is most of a small batch's bookkeeping
            kept = np.where(np.array([self.filtered[k] for k in names]) >= 1.0, -1, np.array([self.first_step[k] for k in names]))
            out.update(zip(names, kept))
        return out

    def of_scene(self, b: int) -> "Scores":
        """Scene ``b``'s plans ``(G,)`` of a batch's ``(B, G)`` scores (:func:`score_prepared`, :func:`score_scenes`)."""
        if self.score.ndim != 2:
            raise ValueError(f"Scores.of_scene: expected a batch's (B, G) scores, got shape {self.score.shape}")

        def pick(values: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
            return {k: v[b] for k, v in values.items()}

        return Scores(self.preset, pick(self.raw), pick(self.filtered), pick(self.first_step), self.score[b],
                      self.progress[b], self.states[b])

    def rows(self) -> list[dict]:
        """One plain dict per plan: ``score``, every filtered sub-score, and ``raw_<name>`` where filtering changed it."""
        out = []
        for i in range(len(self)):
            row = {"score": float(self.score[i])}
            row.update({k: float(v[i]) for k, v in self.filtered.items()})
            row.update({f"raw_{k}": float(v[i]) for k, v in self.raw.items() if v[i] != self.filtered[k][i]})
            row["progress_m"] = float(self.progress[i])
            out.append(row)
        return out


@dataclass(frozen=True, slots=True)
class _Rows:
    """Per-row results of step 2 for R simulated rows: sub-metrics, first steps, raw progress [m], the
    product of the multipliers ``(R,)`` and the states ``(R, 41, 11)``."""

    raw: dict[str, np.ndarray]
    first: dict[str, np.ndarray]
    progress: np.ndarray
    multiplier: np.ndarray
    states: np.ndarray

    def take(self, rows: slice) -> "_Rows":
        return _Rows(
            {k: v[rows] for k, v in self.raw.items()}, {k: v[rows] for k, v in self.first.items()},
            self.progress[rows], self.multiplier[rows], self.states[rows],
        )


@dataclass(frozen=True, slots=True, eq=False)
class PreparedScene:
    """One scene made ready to score many plan groups under one preset: the reference (PDM-Closed) row
    and, for a preset with the human filter, the human row are simulated and scored once, here.

    ``reference_progress``: the reference's masked progress (raw progress [m] times the product of the
    multipliers; NAVSIM's EP denominator), ``None`` for a scene without a reference. ``human``: the
    human row's raw sub-scores (the human filter's input), ``None`` when the filter does not apply.
    Build it with :meth:`build`; :func:`score_trajectories` accepts it in place of the scene.
    """

    index: SceneIndex
    preset: Preset
    reference_progress: float | None
    human: dict[str, float] | None
    _human_rows: dict = dataclasses.field(default_factory=dict, init=False, repr=False, compare=False)

    @staticmethod
    def build(scene: Scene | SceneIndex, preset: Preset | str = "navsim-v1.1") -> "PreparedScene":
        """Index ``scene`` (unless given a SceneIndex), then simulate and score its reference and human rows."""
        p = get_preset(preset)
        index = scene if isinstance(scene, SceneIndex) else SceneIndex.build(scene)
        s = index.scene
        extras = [t for t in (s.reference, s.human if _uses_human(p, s) else None) if t is not None]
        if not extras:
            return PreparedScene(index, p, None, None)
        names = tuple(dict.fromkeys(p.metric_names + p.filterable))
        rows = _score_rows(index, p, _simulate(index, extras), names)
        reference = None
        if s.reference is not None:
            reference = float(rows.progress[0] * rows.multiplier[0])
        human = None
        if _uses_human(p, s):
            human = _human_raw(rows, p)
        return PreparedScene(index, p, reference, human)

    def human_row(self, names: tuple[str, ...]) -> np.ndarray:
        """The human row's raw sub-scores ``names`` ``(F,)`` (NaN without a human row), made once per ``names``."""
        row = self._human_rows.get(names)
        if row is None:
            row = np.array([np.nan if self.human is None else self.human[n] for n in names])
            row.setflags(write=False)
            self._human_rows[names] = row
        return row

    def _check_preset(self, preset: Preset) -> None:
        """Raise ValueError unless ``preset`` scores rows as this scene's preset does (weights and names may differ)."""
        if preset is not self.preset and not _scores_rows_alike(self.preset, preset):
            raise ValueError(
                f"preset: this PreparedScene was built for {self.preset.name!r}, which scores the reference and human "
                f"rows differently from {preset.name!r} (only weights and names may differ); build one per preset"
            )


def score_trajectories(
    scene: Scene | SceneIndex | PreparedScene,
    trajectories: Trajectory,
    preset: Preset | str | None = None,
    *,
    previous_states: np.ndarray | None = None,
    previous_shift: int = EC_SHIFT,
    ep_normalisation: str = "reference",
) -> Scores:
    """Score plans ``(G, K, 3)`` (rear axle, ego frame at t0) in ``scene`` under ``preset``.

    ``preset`` defaults to a PreparedScene's own, else ``"navsim-v1.1"``. Given a
    :class:`PreparedScene`, only the G plan rows are simulated; the results are bit-identical to
    scoring with the Scene or its SceneIndex (where the reference and human rows join the plans in one
    tracker call).
    ``previous_states`` ``(G, 41, 11)`` or ``(1, 41, 11)``: the simulated states of the plans made
    ``previous_shift`` steps (0.1 s each; NAVSIM: 5) earlier (``Scores.states`` of that call), for EC.
    ``ep_normalisation``: ``"reference"``
    (each plan against the reference alone: the value it would get scored alone) or ``"batch"``
    (NAVSIM's scorer on a set of proposals: against the best of all plans and the reference, as
    PDM-Closed selects among its proposals).

    Rows are independent: a plan gets the same states, sub-scores and first steps whatever else is in
    the call, with one exception, EP under ``ep_normalisation="batch"`` (the maximum over the call's
    plans). The collision broad phase bounds all plans of a time step together, but it only prunes
    candidates and every surviving pair is decided per plan, so NC and TTC stay per plan.
    """
    if ep_normalisation not in ("reference", "batch"):
        raise ValueError(f"ep_normalisation: expected 'reference' or 'batch', got {ep_normalisation!r}")
    batch = ep_normalisation == "batch"
    if isinstance(scene, PreparedScene):
        p = scene.preset if preset is None else get_preset(preset)
        scene._check_preset(p)
        index = scene.index
        rows = _score_rows(index, p, _simulate(index, [trajectories]), p.metric_names)
        reference, human = scene.reference_progress, scene.human
    else:
        p = get_preset("navsim-v1.1" if preset is None else preset)
        index = scene if isinstance(scene, SceneIndex) else SceneIndex.build(scene)
        rows, reference, human = _score_with_extras(index, p, trajectories)
    raw, first = dict(rows.raw), dict(rows.first)
    raw["ep"] = _normalised_progress(rows.progress, rows.multiplier, reference, p, batch=batch)
    if previous_states is not None and "ec" in dict(p.weights):
        ec = extended_comfort(rows.states, np.broadcast_to(previous_states, rows.states.shape), previous_shift)
        raw["ec"], first["ec"] = ec.value, ec.first_step
    filtered = _human_filter(raw, human, p)
    return Scores(p.name, raw, filtered, first, combine(filtered, p), rows.progress, rows.states)


@functools.lru_cache(maxsize=64)
def _scores_rows_alike(mine: Preset, other: Preset) -> bool:
    """Whether ``other`` equals ``mine`` but for the free fields (cached: checked on every PreparedScene call)."""
    return dataclasses.replace(mine, **{f: getattr(other, f) for f in _FREE_FIELDS}) == other


def score_prepared(
    scenes: Sequence[PreparedScene], plans: np.ndarray, preset: Preset | str | None = None, interval: float = 0.5
) -> Scores:
    """Score ``plans`` ``(B, G, K, 3)`` (rear axle, each scene's ego frame at t0, ``interval`` seconds apart) on
    ``B`` prepared scenes under ``preset`` (default: the scenes' own), EP against each scene's reference.

    Returns a :class:`Scores` whose arrays carry a leading batch axis, ``(B, G)`` (states ``(B, G, 41, 11)``),
    each row bit-identical to ``score_trajectories(scenes[b], Trajectory(plans[b], interval), preset)``: the
    plans are checked once, the rows of all scenes are simulated in one tracker call (one per wheel base), the
    metrics are measured scene by scene, and the rest (EP, the human filter, the total) is done for the whole
    batch at once; for small groups each of these per-call costs is as large as a scene's metrics.
    """
    if len(scenes) != len(plans):
        raise ValueError(f"plans: expected {len(scenes)} groups for {len(scenes)} scenes, got {len(plans)}")
    if not scenes:
        raise ValueError("scenes: expected at least one PreparedScene")
    p = scenes[0].preset if preset is None else get_preset(preset)
    for scene in scenes:
        scene._check_preset(p)
    groups = _checked_groups(plans)
    checked = Trajectory(groups.reshape((-1,) + groups.shape[2:]), interval)  # one check for every group
    indexes = [s.index for s in scenes]
    states = _simulate_groups(indexes, groups, checked.interval)
    batched = {n: SCENE_BATCH_METRICS[n](states, indexes, p) for n in p.metric_names if n in SCENE_BATCH_METRICS}
    geometry = _geometry_of_scenes(states, indexes)
    rows = [_score_rows(index, p, states[b], p.metric_names, {n: r.row(b) for n, r in batched.items()}, geometry[b])
            for b, index in enumerate(indexes)]
    # No reference: each row against itself, as -inf leaves np.maximum(masked, reference) at masked.
    reference = np.array([[-np.inf if s.reference_progress is None else s.reference_progress] for s in scenes])
    names = tuple(n for n in p.filterable if n in rows[0].raw)
    human = np.array([s.human_row(names) for s in scenes]) if names and any(s.human is not None for s in scenes) else None
    return _batch_scores(p, rows, reference, human)


def score_scenes(
    scenes: Sequence[SceneIndex],
    trajectories: Sequence[Trajectory],
    preset: Preset | str | None = None,
    *,
    previous_states: np.ndarray | None = None,
    previous_shift: int = EC_SHIFT,
    ep_normalisation: str = "reference",
) -> Scores:
    """Score each scene's plans ``trajectories[b]`` (G plans each, rear axle, that scene's ego frame at t0) on ``B``
    indexed scenes under ``preset`` (default ``"navsim-v1.1"``), each scene's reference and human rows included.

    Returns a :class:`Scores` with a leading batch axis, ``(B, G)`` (states ``(B, G, 41, 11)``), each row
    bit-identical to ``score_trajectories(scenes[b], trajectories[b], preset, previous_states=previous_states[b],
    ...)``: every row of every scene (plans, references, humans) is simulated in one tracker call per wheel base,
    C, HC and the box geometry are computed in one call per group of scenes with as many rows, and EP, EC, the
    human filter and the total for the batch at once; the map and agent metrics stay per scene. For the many small
    groups of one run (an episode's plans, PDM-Closed's proposals at each replan), the per-call costs this shares
    are as large as the metrics. ``previous_states`` ``(B, G, 41, 11)`` or ``(B, 1, 41, 11)``: EC's earlier plans,
    for every scene or none. ``ep_normalisation="batch"`` takes each scene's best over its own plans.
    """
    if ep_normalisation not in ("reference", "batch"):
        raise ValueError(f"ep_normalisation: expected 'reference' or 'batch', got {ep_normalisation!r}")
    if len(scenes) != len(trajectories):
        raise ValueError(f"trajectories: expected one Trajectory per scene ({len(scenes)}), got {len(trajectories)}")
    if not scenes:
        raise ValueError("scenes: expected at least one SceneIndex")
    g_count = trajectories[0].num_trajectories
    if any(t.num_trajectories != g_count for t in trajectories):
        counts = [t.num_trajectories for t in trajectories]
        raise ValueError(f"trajectories: expected {g_count} plans for every scene (as the first), got {counts}")
    if previous_states is not None:
        shape = np.shape(previous_states)
        if len(shape) != 4 or shape[0] != len(scenes) or shape[1] not in (1, g_count) or shape[2:] != (NUM_STATES, STATE_SIZE):
            raise ValueError(f"previous_states: expected shape ({len(scenes)}, {g_count} or 1, {NUM_STATES}, {STATE_SIZE}), "
                             f"got {shape}")
    p = get_preset("navsim-v1.1" if preset is None else preset)
    humans = [_uses_human(p, i.scene) for i in scenes]
    extras = [[t for t in (i.scene.reference, i.scene.human if h else None) if t is not None] for i, h in zip(scenes, humans)]
    states = _simulate_scenes(scenes, [[t] + e for t, e in zip(trajectories, extras)])
    given: list[dict] = [{} for _ in scenes]
    geometry: list[tuple | None] = [None] * len(scenes)
    by_rows: dict[int, list[int]] = {}
    for b, rows in enumerate(states):  # scenes with as many rows (v2.2: a scene near the log's end has no human row)
        by_rows.setdefault(len(rows), []).append(b)
    for members in by_rows.values():
        block, group = np.stack([states[b] for b in members]), [scenes[b] for b in members]
        batched = {n: SCENE_BATCH_METRICS[n](block, group, p) for n in p.metric_names if n in SCENE_BATCH_METRICS}
        for k, (b, parts) in enumerate(zip(members, _geometry_of_scenes(block, group))):
            given[b], geometry[b] = {n: r.row(k) for n, r in batched.items()}, parts
    full = [_score_rows(index, p, states[b], p.metric_names, given[b], geometry[b]) for b, index in enumerate(scenes)]
    reference = np.full((len(scenes), 1), -np.inf)  # no reference: each row against itself (see score_prepared)
    human = []
    for b, (index, rows) in enumerate(zip(scenes, full)):
        if index.scene.reference is not None:
            reference[b, 0] = rows.progress[g_count] * rows.multiplier[g_count]
        human.append(_human_raw(rows, p) if humans[b] else None)
    plan_rows = [rows.take(slice(0, g_count)) for rows in full]
    if ep_normalisation == "batch":  # each scene's best over its own plans and its reference
        masked = np.array([r.progress * r.multiplier for r in plan_rows])
        reference = np.maximum(reference, masked.max(axis=1, keepdims=True))
    names = tuple(n for n in p.filterable if n in plan_rows[0].raw)
    human_rows = None
    if names and any(h is not None for h in human):
        human_rows = np.array([[np.nan] * len(names) if h is None else [h[n] for n in names] for h in human])
    return _batch_scores(p, plan_rows, reference, human_rows, previous_states, previous_shift)


def _batch_scores(p: Preset, rows: list[_Rows], reference: np.ndarray, human: np.ndarray | None,
                  previous_states: np.ndarray | None = None, previous_shift: int = EC_SHIFT) -> Scores:
    """Steps 3-5 for B scenes' plan rows at once: EP against each scene's ``reference`` ``(B, 1)`` (masked progress,
    -inf: none), EC against ``previous_states``, the human filter with each scene's raw sub-scores ``human``
    ``(B, F)`` of ``p.filterable``'s names present (NaN: no human row; None: none anywhere), the total."""
    raw, first = _stacked(rows, "raw"), _stacked(rows, "first")
    # np.array, not np.stack, on these short lists of equal shapes: the same result for a third of the cost.
    progress = np.array([r.progress for r in rows])
    multiplier = np.array([r.multiplier for r in rows])
    states = np.array([r.states for r in rows])
    raw["ep"] = _normalised_progress(progress, multiplier, reference, p)
    if previous_states is not None and "ec" in dict(p.weights):
        flat = (-1,) + states.shape[2:]
        ec = extended_comfort(states.reshape(flat), np.broadcast_to(previous_states, states.shape).reshape(flat), previous_shift)
        raw["ec"], first["ec"] = ec.value.reshape(progress.shape), ec.first_step.reshape(progress.shape)
    filtered = dict(raw)
    if human is not None:  # NaN (no human row) is never 0: nothing filtered
        names = tuple(n for n in p.filterable if n in raw)
        filtered.update(zip(names, np.where(human.T[:, :, None] == 0.0, 1.0, np.array([raw[n] for n in names]))))
    return Scores(p.name, raw, filtered, first, combine(filtered, p), progress, states)


def _human_raw(rows: _Rows, p: Preset) -> dict[str, float]:
    """The human row's (the last of ``rows``) raw sub-scores, EP against its own progress: the human filter's input."""
    raw = {n: float(v[-1]) for n, v in rows.raw.items()}
    raw["ep"] = float(_normalised_progress(rows.progress[-1:], rows.multiplier[-1:], None, p)[0])
    return raw


def _by_wheel_base(indexes: Sequence[SceneIndex]) -> dict[float, list[int]]:
    """The positions of ``indexes`` grouped by their ego's wheel base (one tracker per wheel base), in order."""
    out: dict[float, list[int]] = {}
    for b, index in enumerate(indexes):
        out.setdefault(float(index.scene.ego.vehicle.wheel_base), []).append(b)
    return out


def _simulate_scenes(scenes: Sequence[SceneIndex], groups: list[list[Trajectory]]) -> list[np.ndarray]:
    """Each scene's states ``(R_b, 41, 11)`` of its trajectories ``groups[b]`` (rows in order), as :func:`_simulate`
    gives them scene by scene, with every row of the scenes whose ego shares a wheel base in one tracker call."""
    out: list[np.ndarray] = [np.empty(0)] * len(scenes)
    for wheel_base, members in _by_wheel_base(scenes).items():
        tracker = _tracker_for(wheel_base)
        worlds = [np.concatenate([resample_plan(t, scenes[b].scene.ego.pose, NUM_STATES, tracker.step) for t in groups[b]])
                  for b in members]
        counts = [len(w) for w in worlds]
        starts = np.repeat(np.array([_start_state_of(scenes[b]) for b in members]), counts, axis=0)
        states = tracker.simulate(np.concatenate(worlds), starts)
        for b, rows in zip(members, np.split(states, np.cumsum(counts)[:-1])):
            out[b] = rows
    return out


def _stacked(rows: list[_Rows], field: str) -> dict[str, np.ndarray]:
    """Each name's ``(G,)`` arrays of ``rows`` (``raw`` or ``first``) as ``(B, G)``: one concatenation for every
    name (views of one block), not one ``np.stack`` per name, which for small groups costs several times more."""
    per_row = [getattr(r, field) for r in rows]
    names = list(per_row[0])
    block = np.concatenate([d[n] for n in names for d in per_row]).reshape(len(names), len(rows), -1)
    return dict(zip(names, block))


def _checked_groups(plans: np.ndarray) -> np.ndarray:
    """``plans`` as finite float64 ``(B, G, K, 3)``, or a ValueError naming the first bad element ``plans[b, g, k, j]``."""
    try:
        groups = np.asarray(plans, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise TypeError(f"plans: expected numbers of shape (B, G, K, 3), got {plans!r:.80}") from None
    if groups.ndim != 4 or groups.shape[-1] != 3:
        raise ValueError(f"plans: expected shape (B, G, K, 3), got {groups.shape}")
    if not np.all(np.isfinite(groups)):
        index = tuple(int(i) for i in np.argwhere(~np.isfinite(groups))[0])
        raise ValueError(f"plans[{', '.join(map(str, index))}]: expected a finite number, got {groups[index]}")
    return groups


def _uses_human(p: Preset, scene: Scene) -> bool:
    return p.human_filter and scene.human is not None


def _score_with_extras(index: SceneIndex, p: Preset, plans: Trajectory) -> tuple[_Rows, float | None, dict | None]:
    """The Scene path: plans, reference and human rows in one tracker call; the plan rows, the
    reference's masked progress and the human row's raw sub-scores."""
    s = index.scene
    g = plans.num_trajectories
    use_human = _uses_human(p, s)
    extras = [t for t in (s.reference, s.human if use_human else None) if t is not None]
    rows = _score_rows(index, p, _simulate(index, [plans] + extras), p.metric_names)
    reference = float(rows.progress[g] * rows.multiplier[g]) if s.reference is not None else None
    human = None
    if use_human:
        human = _human_raw(rows, p)
    return rows.take(slice(0, g)), reference, human


def _simulate(index: SceneIndex, plans: list[Trajectory]) -> np.ndarray:
    """States ``(R, 41, 11)`` of ``plans`` (ego frame at t0), all rows in one tracker call."""
    s = index.scene
    tracker = _tracker_for(s.ego.vehicle.wheel_base)
    start = _start_state(s.ego)
    world = [resample_plan(t, s.ego.pose, NUM_STATES, tracker.step) for t in plans]
    return tracker.simulate(world[0] if len(world) == 1 else np.concatenate(world), start)


def _simulate_groups(indexes: Sequence[SceneIndex], groups: np.ndarray, interval: float) -> np.ndarray:
    """States ``(B, G, 41, 11)`` of each scene's plans ``groups[b]`` ``(G, K, 3)`` (its ego frame at t0): the rows
    of all scenes whose ego shares a wheel base resampled and simulated in one call each, as :func:`_simulate`
    would give them one scene at a time (both kernels' rows are independent)."""
    b_count, g_count = groups.shape[:2]
    out = np.empty((b_count, g_count, NUM_STATES, STATE_SIZE))
    for wheel_base, members in _by_wheel_base(indexes).items():
        tracker = _tracker_for(wheel_base)
        starts = np.repeat([_start_state_of(indexes[b]) for b in members], g_count, axis=0)  # per row
        rows = groups[members].reshape((-1,) + groups.shape[2:])
        world = resample_poses(rows, interval, starts[:, :3], NUM_STATES, tracker.step)
        states = tracker.simulate(world, starts)
        out[members] = states.reshape(len(members), g_count, NUM_STATES, STATE_SIZE)
    return out


def _geometry_of_scenes(states: np.ndarray, indexes: Sequence[SceneIndex]) -> list[tuple | None]:
    """Each scene's :func:`~simbench.metrics.rollout.box_geometry` of its states ``states[b]``, computed in one call
    when every scene's ego has the same size (else None: each rollout computes its own)."""
    vehicles = {index.scene.ego.vehicle for index in indexes}
    if len(vehicles) != 1:
        return [None] * len(indexes)
    parts = box_geometry(states, vehicles.pop())
    return [tuple(a[b] for a in parts) for b in range(len(indexes))]


def _start_state(ego) -> np.ndarray:
    """The tracker's start state ``(11,)`` for a scene's ego (NAVSIM's: its pose, speeds and accelerations)."""
    return initial_state(ego.pose, ego.velocity[0], ego.acceleration[0], ego.velocity[1], ego.acceleration[1])


def _start_state_of(index: SceneIndex) -> np.ndarray:
    """:func:`_start_state` of the index's scene, made once per index and kept (read-only)."""
    memo = index._frames_memo
    start = memo.get("start_state")
    if start is None:
        start = _start_state(index.scene.ego)
        start.setflags(write=False)
        memo["start_state"] = start
    return start


def _score_rows(
    index: SceneIndex, p: Preset, states: np.ndarray, names: tuple[str, ...], given: dict[str, MetricResult] | None = None,
    geometry: tuple | None = None,
) -> _Rows:
    """Step 2 for every row of ``states``: the registered metrics among ``names`` (those in ``given`` as computed
    there), raw progress and the multiplier. ``geometry``: the rollout's box geometry, where the caller has it."""
    lk = "lk" in names
    rollout = EgoRollout.build(states, index, geometry, intersections=lk or (p.ddc_skip_intersections and "ddc" in names),
                               projection=lk, state_metrics=_state_metrics(names),
                               ddc_skip_intersections=p.ddc_skip_intersections)
    given = given or {}
    results = {n: given[n] if n in given else METRICS[n](rollout, index, p) for n in names if n in METRICS}
    raw = {n: r.value for n, r in results.items()}
    multiplier = _product([raw[n] for n in p.multipliers])
    return _Rows(raw, {n: r.first_step for n, r in results.items()}, raw_progress(rollout, index), multiplier, states)


@functools.lru_cache(maxsize=64)
def _state_metrics(names: tuple[str, ...]) -> frozenset[str]:
    """Those of ``names`` that :meth:`EgoRollout.build` computes in its own compiled call."""
    return frozenset(names) & STATE_METRICS


@functools.lru_cache(maxsize=8)
def _tracker_for(wheel_base: float) -> Tracker:
    """The scorer's tracker for the scene's vehicle (one per wheel base: its filters are built once)."""
    return Tracker(wheel_base=wheel_base)


def _normalised_progress(
    progress: np.ndarray, multiplier: np.ndarray, reference: float | None, p: Preset, batch: bool = False
) -> np.ndarray:
    """EP of rows with raw ``progress`` [m] and multiplier product ``multiplier``: each against the
    reference's masked progress ``reference`` only (or against itself without one; an array broadcasts,
    one reference per scene), or with ``batch`` against the best of all rows and the reference."""
    masked = progress * multiplier
    if batch:  # reference: a float here
        best = np.full_like(masked, masked.max() if reference is None else max(masked.max(), reference))
    else:
        best = masked if reference is None else np.maximum(masked, reference)
    above = best > p.progress_threshold
    # Divided only where above the threshold (no 0/0 to silence: np.errstate costs more than the rest here).
    if p.ep_masked:
        ep = np.where(multiplier == 0.0, 0.0, 1.0)
        np.divide(masked, best, out=ep, where=above)
    else:
        ep = np.ones(np.shape(above))
        np.divide(progress, best, out=ep, where=above)
        np.clip(ep, 0.0, 1.0, out=ep)
    return ep


def _product(factors: list[np.ndarray]) -> np.ndarray:
    """The element-wise product of ``factors`` (at least one), multiplied in order as ``np.prod(..., axis=0)`` does,
    without building the stacked array first (for small groups, most of its cost)."""
    out = factors[0]
    for f in factors[1:]:
        out = out * f
    return out


def _human_filter(raw: dict, human: dict | None, p: Preset) -> dict:
    """Sub-scores in ``p.filterable`` become 1 where the human's own (``human``, per name) is exactly 0."""
    if human is None:
        return dict(raw)
    return {n: np.where(human[n] == 0.0, 1.0, v) if n in p.filterable else v for n, v in raw.items()}


def combine(sub: dict[str, np.ndarray], p: Preset) -> np.ndarray:
    """``prod(multipliers) * weighted mean`` over the sub-scores present (a missing metric's weight is dropped)."""
    product = _product([sub[n] for n in p.multipliers])
    weighted = [(sub[n], w) for n, w in p.weights if n in sub]
    total = sum(w for _, w in weighted)
    return product * sum(v * w for v, w in weighted) / total
