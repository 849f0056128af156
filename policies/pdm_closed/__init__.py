"""PDM-Closed (Dauner et al., as NAVSIM runs it): 15 IDM proposals along the route, each simulated with
the tracker and scored by the preset's own scorer against a constant-velocity forecast; the best wins.

It is the EP reference NAVSIM normalises against, and a strong rule-based baseline. It follows NAVSIM's
``AbstractPDMClosedPlanner._get_closed_loop_trajectory``, quirks included (``proposals.NAVSIM``);
``pdm_closed_corrected`` is the same planner with the three quirks that look like bugs corrected.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from policies.pdm_closed.forecast import forecast_scene
from policies.pdm_closed.map_cache import MapIndexCache
from policies.pdm_closed.proposals import CORRECTED, LATERAL_OFFSETS, NAVSIM, SPEED_FRACTIONS, Quirks, proposals
from simbench import PRESETS, STEP, Observation, ScenarioInfo, Scene, Trajectory, polyline_project, score_scenes

__all__ = ["LATERAL_OFFSETS", "PDMClosed", "PDMClosedCorrected", "PDMClosedOptions", "SPEED_FRACTIONS", "current_speed_limit"]


@dataclass(frozen=True, slots=True)
class PDMClosedOptions:
    """``preset``: the scorer that picks among the proposals (NAVSIM's metric cache uses the version's own:
    navsim-v1.1 for PDMS, navsim-v2.2 for EPDMS). ``num_poses``: poses per proposal, at 0.1 s (40: 4 s)."""

    preset: str = "navsim-v1.1"
    num_poses: int = 40

    def __post_init__(self) -> None:
        if self.preset not in PRESETS:
            raise ValueError(f"preset: expected one of {', '.join(sorted(PRESETS))}, got {self.preset!r}")
        if self.num_poses < 1:
            raise ValueError(f"num_poses: expected at least 1, got {self.num_poses}")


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
    """``options``: :class:`PDMClosedOptions` (the preset that picks, the proposals' length). ``quirks``: which NAVSIM
    bugs to reproduce."""

    name = "pdm_closed"
    version = "2"
    Options = PDMClosedOptions

    def __init__(self, options: PDMClosedOptions | None = None, quirks: Quirks = NAVSIM):
        if options is not None and not isinstance(options, PDMClosedOptions):
            raise TypeError(f"{type(self).__name__}: options: expected PDMClosedOptions (e.g. PDMClosed.Options(preset=...)), "
                            f"got {type(options).__name__}")
        self.options = options if options is not None else PDMClosedOptions()
        self.preset, self.num_poses, self.quirks = self.options.preset, self.options.num_poses, quirks
        self.last_scores = None  # the Scores of the latest call, for inspection
        self._maps = MapIndexCache()  # the map index of the latest call, reused while the observed map stays the same

    def reset(self, scenario: ScenarioInfo) -> None:
        self.last_scores = None
        self._maps = MapIndexCache()

    def candidates(self, observation: Observation) -> Trajectory:
        """All 15 proposals ``(15, num_poses, 3)`` at 0.1 s, each with its own t0 pose (``Trajectory.start``):
        path-major (offsets 0, -1, +1 m) x speed fractions."""
        local = self._proposals(observation)[1]
        return Trajectory(local[:, 1:], STEP, start=local[:, 0])

    def _proposals(self, observation: Observation) -> tuple[Scene, np.ndarray]:
        """The forecast scene and the 15 proposals' poses ``(15, num_poses + 1, 3)`` in the ego frame (t0 first)."""
        scene = forecast_scene(observation)
        local = proposals(scene, current_speed_limit(observation), self.num_poses, self.quirks).in_ego_frame(scene.ego.pose)
        return scene, local

    def plan(self, observation: Observation) -> Trajectory:
        return self.plan_under(observation, (self.preset,))[self.preset]

    def plan_under(self, observation: Observation, presets: tuple[str, ...]) -> dict[str, Trajectory]:
        """The plan each preset's scorer picks among the same 15 proposals (they do not depend on the preset), so
        that references for several presets cost one proposal generation."""
        return self.plan_under_batch([observation], presets)[0]

    def plan_batch(self, observations: list[Observation]) -> list[Trajectory]:
        """:meth:`plan` of each observation (in order: the map index of one is reused by the next, as in a run); what
        ``simbench eval`` plans a scenario's scenes with."""
        return [plans[self.preset] for plans in self.plan_under_batch(observations, (self.preset,))]

    def plan_under_batch(self, observations: list[Observation], presets: tuple[str, ...]) -> list[dict[str, Trajectory]]:
        """:meth:`plan_under` of each observation, bit-identical to it, with every observation's proposals scored in
        one :func:`~simbench.scoring.score_scenes` call per preset (the tracker and the per-call bookkeeping once)."""
        if not observations:
            return []
        locals_, candidates, indexes = [], [], []
        for observation in observations:
            scene, local = self._proposals(observation)
            locals_.append(local)
            candidates.append(Trajectory(local[:, 1:], STEP, start=local[:, 0]))
            indexes.append(self._maps.index(scene))  # once for every preset's scoring
        out: list[dict[str, Trajectory]] = [{} for _ in observations]
        for preset in presets:
            scores = score_scenes(indexes, candidates, preset, ep_normalisation="batch")
            for b, best in enumerate(np.argmax(scores.score, axis=1)):
                out[b][preset] = Trajectory(locals_[b][best, 1:], STEP, start=locals_[b][best, :1])
            self.last_scores = scores.of_scene(len(observations) - 1)  # the latest observation's
        return out


class PDMClosedCorrected(PDMClosed):
    """PDM-Closed with NAVSIM's three bug-like behaviours corrected (``proposals.CORRECTED``)."""

    name = "pdm_closed_corrected"

    def __init__(self, options: PDMClosedOptions | None = None):
        super().__init__(options, CORRECTED)
