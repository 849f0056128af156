"""PDM-Closed (Dauner et al., as NAVSIM runs it): 15 IDM proposals along the route, each simulated with
the tracker and scored by the preset's own scorer against a constant-velocity forecast; the best wins.

It is the EP reference NAVSIM normalises against, and a strong rule-based baseline.
"""

from __future__ import annotations

import numpy as np

from policies.pdm_closed.forecast import forecast_scene
from policies.pdm_closed.proposals import LATERAL_OFFSETS, SPEED_FRACTIONS, STEP, proposals
from simbench import Observation, ScenarioInfo, Trajectory, polyline_project, score_trajectories

__all__ = ["LATERAL_OFFSETS", "PDMClosed", "SPEED_FRACTIONS", "current_speed_limit"]


def current_speed_limit(obs: Observation) -> float:
    """Speed limit [m/s] of the on-route lane nearest the ego's rear axle (NaN if none is known)."""
    lanes = obs.lanes
    best, limit = np.inf, float("nan")
    for i in np.flatnonzero(lanes.on_route):
        _, d = polyline_project(obs.ego.pose[:2], lanes.centerlines[i])
        if d < best and np.isfinite(lanes.speed_limit[i]):
            best, limit = float(d), float(lanes.speed_limit[i])
    return limit


class PDMClosed:
    name = "pdm_closed"
    version = "1"

    def __init__(self, preset: str = "navsim-v1.1", num_poses: int = 40):
        self.preset, self.num_poses = preset, num_poses
        self.last_scores = None  # the Scores of the latest call, for inspection

    def reset(self, scenario: ScenarioInfo) -> None:
        self.last_scores = None

    def candidates(self, observation: Observation) -> Trajectory:
        """All 15 proposals ``(15, num_poses, 3)`` at 0.1 s: path-major (offsets 0, -1, +1 m) x speed fractions."""
        scene = forecast_scene(observation)
        poses, _ = proposals(scene, current_speed_limit(observation), self.num_poses)
        return Trajectory(poses, STEP)

    def plan(self, observation: Observation) -> Trajectory:
        scene = forecast_scene(observation)
        poses, _ = proposals(scene, current_speed_limit(observation), self.num_poses)
        scores = score_trajectories(scene, Trajectory(poses, STEP), self.preset, ep_normalisation="batch")
        self.last_scores = scores
        return Trajectory(poses[int(np.argmax(scores.score))], STEP)
