"""Scoring G trajectories of one scene in one vectorised call (NAVSIM's PDMS / EPDMS pipeline).

The pipeline, whose order the data dependencies fix:

1. resample the G plans, the reference (PDM-Closed) plan and, for a preset with the human filter,
   the human's future onto 41 states, and simulate all of them in one tracker call;
2. derive the ego areas and compute every registered sub-metric per row;
3. normalise EP **pairwise**: each plan against the reference only, so a plan scores exactly what it
   would scored alone with the reference (NAVSIM normalises by the max over the whole call);
4. EC against the previous plans' simulated states, when given;
5. the human filter, then ``prod(multipliers) * weighted mean``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from simbench.metrics import METRICS, extended_comfort, raw_progress
from simbench.metrics.rollout import EgoRollout
from simbench.presets import Preset
from simbench.presets import preset as get_preset
from simbench.scene.index import SceneIndex
from simbench.scene.record import Scene
from simbench.tracking import Tracker, initial_state
from simbench.trajectory import NUM_STATES, Trajectory, resample_plan

EC_SHIFT = 5  # steps between consecutive plans (0.5 s), NAVSIM's and the default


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
        return {k: np.where(self.filtered[k] >= 1.0, -1, v) if k in self.filtered else v for k, v in self.first_step.items()}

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


def score_trajectories(
    scene: Scene | SceneIndex,
    trajectories: Trajectory,
    preset: Preset | str = "navsim-v1.1",
    *,
    previous_states: np.ndarray | None = None,
    previous_shift: int = EC_SHIFT,
    ep_normalisation: str = "reference",
) -> Scores:
    """Score plans ``(G, K, 3)`` (rear axle, ego frame at t0) in ``scene`` under ``preset``.

    ``previous_states`` ``(G, 41, 11)`` or ``(1, 41, 11)``: the simulated states of the plans made
    ``previous_shift`` steps (0.1 s each; NAVSIM: 5) earlier (``Scores.states`` of that call), for EC.
    ``ep_normalisation``: ``"reference"``
    (each plan against the reference alone: the value it would get scored alone) or ``"batch"``
    (NAVSIM's scorer on a set of proposals: against the best of all plans and the reference, as
    PDM-Closed selects among its proposals).
    """
    if ep_normalisation not in ("reference", "batch"):
        raise ValueError(f"ep_normalisation: expected 'reference' or 'batch', got {ep_normalisation!r}")
    p = get_preset(preset)
    index = scene if isinstance(scene, SceneIndex) else SceneIndex.build(scene)
    g = trajectories.num_trajectories
    s = index.scene
    tracker = _tracker_for(s.ego.vehicle.wheel_base)
    use_human = p.human_filter and s.human is not None
    start = initial_state(s.ego.pose, s.ego.velocity[0], s.ego.acceleration[0], s.ego.velocity[1], s.ego.acceleration[1])
    plans = [resample_plan(trajectories, s.ego.pose, NUM_STATES, tracker.step)]
    for extra in (s.reference, s.human if use_human else None):
        if extra is not None:
            plans.append(resample_plan(extra, s.ego.pose, NUM_STATES, tracker.step))
    states = tracker.simulate(np.concatenate(plans), start)
    rollout = EgoRollout.build(states, index)

    names = [n for n in p.metric_names if n in METRICS]
    results = {n: METRICS[n](rollout, index, p) for n in names}
    raw = {n: r.value for n, r in results.items()}
    first = {n: r.first_step for n, r in results.items()}
    progress = raw_progress(rollout, index)
    multiplier = np.prod([raw[n] for n in p.multipliers], axis=0)
    ref = g if s.reference is not None else None
    raw["ep"] = _normalised_progress(progress, multiplier, ref, g, p, batch=ep_normalisation == "batch")
    if previous_states is not None and "ec" in dict(p.weights):
        ec = extended_comfort(states[:g], np.broadcast_to(previous_states, states[:g].shape), previous_shift)
        raw["ec"], first["ec"] = ec.value, ec.first_step
    agent = {n: v[:g] for n, v in raw.items()}
    first = {n: v[:g] for n, v in first.items()}
    filtered = _human_filter(agent, raw, p, human_row=len(states) - 1 if use_human else None)
    return Scores(p.name, agent, filtered, first, combine(filtered, p), progress[:g], states[:g])


@functools.lru_cache(maxsize=8)
def _tracker_for(wheel_base: float) -> Tracker:
    """The scorer's tracker for the scene's vehicle (one per wheel base: its filters are built once)."""
    return Tracker(wheel_base=wheel_base)


def _normalised_progress(
    progress: np.ndarray, multiplier: np.ndarray, ref: int | None, g: int, p: Preset, batch: bool = False
) -> np.ndarray:
    """EP for all rows; plan rows ``0..g-1`` against the reference row ``ref`` only (or alone without
    one), or with ``batch`` against the best of the plans and the reference."""
    masked = progress * multiplier
    if batch:
        best = np.full_like(masked, masked[: g + (ref is not None)].max())
    else:
        best = masked if ref is None else np.maximum(masked, masked[ref])
    best[g:] = masked[g:]  # reference and human rows normalise against themselves
    above = best > p.progress_threshold
    with np.errstate(invalid="ignore", divide="ignore"):
        if p.ep_masked:
            ep = np.where(above, masked / best, np.where(multiplier == 0.0, 0.0, 1.0))
        else:
            ep = np.where(above, np.clip(progress / best, 0.0, 1.0), 1.0)
    return ep


def _human_filter(agent: dict, raw: dict, p: Preset, human_row: int | None) -> dict:
    if human_row is None:
        return dict(agent)
    return {n: np.where(raw[n][human_row] == 0.0, 1.0, v) if n in p.filterable else v for n, v in agent.items()}


def combine(sub: dict[str, np.ndarray], p: Preset) -> np.ndarray:
    """``prod(multipliers) * weighted mean`` over the sub-scores present (a missing metric's weight is dropped)."""
    product = np.prod([sub[n] for n in p.multipliers], axis=0)
    weighted = [(sub[n], w) for n, w in p.weights if n in sub]
    total = sum(w for _, w in weighted)
    return product * sum(v * w for v, w in weighted) / total
