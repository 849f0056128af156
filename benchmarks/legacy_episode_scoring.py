"""An episode's plans scored one at a time, as before the batched scorer (issue 14): per plan a SceneIndex, PDM-Closed's
references from its observation, and one ``score_trajectories`` call per preset. Kept only as the baseline that
benchmarks/bench_closed_loop.py times the batched :func:`simbench.sim.episode_scoring.score_episode_plans` against
(and checks bit for bit); tests/test_pdm_closed_references.py checks the batched path against the same rule.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from policies.pdm_closed import PDMClosed
from simbench import SceneIndex, Trajectory, observation_from_scene, score_trajectories
from simbench.sim.episode import EpisodeLog
from simbench.sim.episode_scoring import PLAN_PRESETS, scene_at


def score_plans_one_at_a_time(log: EpisodeLog, same_map: SceneIndex | None, planner: PDMClosed) -> dict[str, np.ndarray]:
    """Each preset's score of every plan of ``log``, in plan order, scored alone (``planner`` plans the references)."""
    totals = {name: [] for name in PLAN_PRESETS}
    previous = None
    for plan in log.plans:
        scene = scene_at(log, plan.step)
        index = SceneIndex.build(scene, same_map=same_map)
        same_map = same_map or index
        refs = planner.plan_under(observation_from_scene(scene), PLAN_PRESETS)
        for preset in totals:
            scored = dataclasses.replace(index, scene=dataclasses.replace(scene, reference=refs[preset]))
            prev = previous[None] if previous is not None else None
            scores = score_trajectories(scored, Trajectory(plan.poses, plan.interval), preset, previous_states=prev,
                                        previous_shift=log.replan_steps)
            totals[preset].append(float(scores.score[0]))
        previous = plan.states
    return {k: np.array(v) for k, v in totals.items()}
