"""simbench: closed-loop and NAVSIM-style benchmarking of driving planners on SUMO.

This module is the public API: what a policy, a reward service or a user script imports. Policies
(``policies/``) and rewards (``rewards/``) import from here and nowhere deeper; the subpackages
(``scene``, ``metrics``, ``tracking``, ``collision``, ``sim``, ``eval``, ``media``, ``report``,
``util``) are the harness's inside. ``docs/api.md`` lists every name with an example.
"""

from simbench.collision import BoxCollider
from simbench.geometry import (
    PolylineIndex,
    box_corners,
    polyline_poses,
    polyline_project,
    to_local,
    to_world,
    waypoint_headings,
    wrap_angle,
)
from simbench.policy import Policy, ScenarioInfo, drives_in_sumo, load_policy, make_policy, plan_batch
from simbench.presets import NAVSIM_V1_1, NAVSIM_V2_2, PRESETS, Preset, preset
from simbench.scene import (
    HISTORY_FRAMES,
    NUM_AGENT_FRAMES,
    AgentTracks,
    AgentType,
    AreaKind,
    Areas,
    EgoHistory,
    EgoState,
    Lanes,
    MapGeometry,
    NavigationCommand,
    Observation,
    PolygonIndex,
    Ragged,
    RedLights,
    Scene,
    SceneCache,
    SceneIndex,
    SceneMeta,
    load_scene,
    load_trajectories,
    observation_from_scene,
    perturbed_scene,
    save_scene,
    write_scene_cache,
)
from simbench.scene.observation_json import observation_to_json, trajectory_from_json
from simbench.scoring import PreparedScene, Scores, combine, score_prepared, score_scenes, score_trajectories
from simbench.states import PACIFICA, STEP, StateIndex, VehicleParameters, rear_axle_to_center
from simbench.tracking import Tracker, initial_state
from simbench.trajectory import DEFAULT_INTERVAL, NUM_STATES, Trajectory, resample_plan
from simbench.util.workers import exit_with_parent

__version__ = "0.1.0"

__all__ = [
    "DEFAULT_INTERVAL",
    "HISTORY_FRAMES",
    "NAVSIM_V1_1",
    "NAVSIM_V2_2",
    "NUM_AGENT_FRAMES",
    "NUM_STATES",
    "PACIFICA",
    "PRESETS",
    "STEP",
    "AgentTracks",
    "AgentType",
    "AreaKind",
    "Areas",
    "BoxCollider",
    "EgoHistory",
    "EgoState",
    "Lanes",
    "MapGeometry",
    "NavigationCommand",
    "Observation",
    "Policy",
    "PolygonIndex",
    "PolylineIndex",
    "PreparedScene",
    "Preset",
    "Ragged",
    "RedLights",
    "ScenarioInfo",
    "Scene",
    "SceneCache",
    "SceneIndex",
    "SceneMeta",
    "Scores",
    "StateIndex",
    "Tracker",
    "Trajectory",
    "VehicleParameters",
    "box_corners",
    "combine",
    "drives_in_sumo",
    "exit_with_parent",
    "initial_state",
    "load_policy",
    "load_scene",
    "load_trajectories",
    "make_policy",
    "observation_from_scene",
    "observation_to_json",
    "perturbed_scene",
    "plan_batch",
    "polyline_poses",
    "polyline_project",
    "preset",
    "rear_axle_to_center",
    "resample_plan",
    "save_scene",
    "score_prepared",
    "score_scenes",
    "score_trajectories",
    "to_local",
    "to_world",
    "trajectory_from_json",
    "waypoint_headings",
    "wrap_angle",
    "write_scene_cache",
]
