"""The Scene and everything that reads, writes, indexes or observes one.

- :mod:`~simbench.scene.record`: the frozen :class:`Scene` record (ego, agents, map, lights, plans) and its parts;
- :mod:`~simbench.scene.checks`: shape, dtype and finiteness checks, run by the loaders;
- :mod:`~simbench.scene.json_form`, :mod:`~simbench.scene.binary_form`: the hand-writable JSON form and the
  memory-mapped binary form; :mod:`~simbench.scene.files`: ``load_scene``/``save_scene`` for either;
- :mod:`~simbench.scene.builder`: small scenes written in code (tests, examples);
- :mod:`~simbench.scene.polygon_index`: :class:`PolygonIndex`, point-in-polygon over many triangulated polygons;
- :mod:`~simbench.scene.index`: :class:`SceneIndex`, a scene with the polygon indexes and collision models the
  metrics query (lanes, drivable area, intersections);
- :mod:`~simbench.scene.observation` (+ ``observation_json``): what a planner sees;
- :mod:`~simbench.scene.cache`: the scene cache, read side;
- :mod:`~simbench.scene.trajectory_json`: plans read from JSON files.
"""

from simbench.scene.binary_form import load_scene_binary, save_scene_binary
from simbench.scene.cache import SceneCache, write_scene_cache
from simbench.scene.files import load_scene, save_scene
from simbench.scene.index import SceneIndex
from simbench.scene.json_form import SceneFormatError, load_scene_json, save_scene_json
from simbench.scene.observation import Observation, observation_from_scene
from simbench.scene.perturbation import perturbed_scene
from simbench.scene.polygon_index import PolygonIndex
from simbench.scene.record import (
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
    Ragged,
    RedLights,
    Scene,
    SceneMeta,
)
from simbench.scene.trajectory_json import TrajectoryFormatError, load_trajectories

__all__ = [
    "HISTORY_FRAMES",
    "NUM_AGENT_FRAMES",
    "AgentTracks",
    "AgentType",
    "AreaKind",
    "Areas",
    "EgoHistory",
    "EgoState",
    "Lanes",
    "MapGeometry",
    "NavigationCommand",
    "Observation",
    "PolygonIndex",
    "Ragged",
    "RedLights",
    "Scene",
    "SceneCache",
    "SceneFormatError",
    "SceneIndex",
    "SceneMeta",
    "TrajectoryFormatError",
    "load_scene",
    "load_scene_binary",
    "load_scene_json",
    "load_trajectories",
    "observation_from_scene",
    "perturbed_scene",
    "save_scene",
    "save_scene_binary",
    "save_scene_json",
    "write_scene_cache",
]
