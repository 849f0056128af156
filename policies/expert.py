"""Expert: SUMO's own driver model drives the ego (the human reference and the source of demonstrations).

The closed loop never calls ``plan``: it sees ``drives_in_sumo`` and leaves the ego to SUMO.
"""

from __future__ import annotations

from simbench import Observation, ScenarioInfo, Trajectory


class ExpertPolicy:
    name = "expert"
    version = "1"
    drives_in_sumo = True

    def reset(self, scenario: ScenarioInfo) -> None:
        pass

    def plan(self, observation: Observation) -> Trajectory:
        raise RuntimeError("the expert is driven by SUMO itself; the closed loop does not ask it for plans")
