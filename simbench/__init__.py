"""simbench: closed-loop and NAVSIM-style benchmarking of driving planners on SUMO."""

from simbench.presets import NAVSIM_V1_1, NAVSIM_V2_2, PRESETS, Preset
from simbench.scene import (
    AgentTracks,
    AgentType,
    AreaKind,
    EgoHistory,
    EgoState,
    MapGeometry,
    NavigationCommand,
    Scene,
)
from simbench.scene_index import SceneIndex
from simbench.scoring import Scores, score_trajectories
from simbench.states import PACIFICA, StateIndex, VehicleParameters
from simbench.tracking import Tracker, initial_state
from simbench.trajectory import Trajectory

__version__ = "0.1.0"

__all__ = [
    "NAVSIM_V1_1",
    "NAVSIM_V2_2",
    "PACIFICA",
    "PRESETS",
    "AgentTracks",
    "AgentType",
    "AreaKind",
    "EgoHistory",
    "EgoState",
    "MapGeometry",
    "NavigationCommand",
    "Preset",
    "Scene",
    "SceneIndex",
    "Scores",
    "StateIndex",
    "Tracker",
    "Trajectory",
    "VehicleParameters",
    "initial_state",
    "score_trajectories",
]
