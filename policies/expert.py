"""Expert: SUMO's own driver model drives the ego (the human reference and the source of demonstrations).

The closed loop never calls ``plan``: it sees ``drives_in_sumo`` and leaves the ego to SUMO.
"""

from __future__ import annotations

from dataclasses import dataclass

from simbench import Observation, ScenarioInfo, Trajectory


@dataclass(frozen=True, slots=True)
class ExpertOptions:
    """None: SUMO's driver model is set by the scenario."""


class ExpertPolicy:
    name = "expert"
    version = "1"
    drives_in_sumo = True
    Options = ExpertOptions

    def __init__(self, options: ExpertOptions | None = None):
        self.options = options if options is not None else ExpertOptions()

    def reset(self, scenario: ScenarioInfo) -> None:
        pass

    def plan(self, observation: Observation) -> Trajectory:
        raise RuntimeError("the expert is driven by SUMO itself; the closed loop does not ask it for plans")
