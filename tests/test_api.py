"""Public API hygiene: star imports, registries that fail loudly, preset construction checks."""

from __future__ import annotations

import importlib

import numpy as np
import pytest

from simbench.metrics import METRICS, metric
from simbench.presets import NAVSIM_V1_1, NAVSIM_V2_2, Preset, preset
from simbench.scene_builder import constant_speed_plan, make_scene, straight_road
from simbench.scoring import score_trajectories


@pytest.mark.parametrize("module", ["simbench", "simbench.metrics", "simbench.tracking", "simbench.collision"])
def test_star_import_exports_exist(module):
    mod = importlib.import_module(module)
    for name in getattr(mod, "__all__", []):
        assert hasattr(mod, name), f"{module}.__all__ names {name!r}, which is not defined"
    namespace: dict = {}
    exec(f"from {module} import *", namespace)


def test_unknown_names_list_the_known_ones():
    with pytest.raises(ValueError, match="known: .*nc"):
        metric("ncc")
    with pytest.raises(ValueError, match="known: navsim-v1.1, navsim-v2.2"):
        preset("navsim-v3")


def test_preset_rejects_unknown_metrics_and_negative_weights():
    with pytest.raises(ValueError, match="unknown metrics \\['speed'\\]"):
        Preset("x", ("nc", "speed"), (("ep", 1.0),), True, 0, False, False, False)
    with pytest.raises(ValueError, match="non-negative"):
        Preset("x", ("nc",), (("ep", -1.0),), True, 0, False, False, False)


def test_preset_weights_are_navsims():
    assert dict(NAVSIM_V1_1.weights) == {"ep": 5.0, "ttc": 5.0, "c": 2.0, "ddc": 0.0}
    assert NAVSIM_V1_1.multipliers == ("nc", "dac")
    assert dict(NAVSIM_V2_2.weights) == {"ep": 5.0, "ttc": 5.0, "lk": 2.0, "hc": 2.0, "ec": 2.0}
    assert NAVSIM_V2_2.multipliers == ("nc", "dac", "ddc", "tlc")


@pytest.mark.parametrize("name", sorted(METRICS))
def test_every_metric_agrees_between_g1_and_g64(name):
    scene = make_scene(straight_road(lanes=2), ego_speed=8.0)
    rng = np.random.default_rng(3)
    poses = constant_speed_plan(8.0).poses.repeat(64, axis=0)
    poses[..., 1] += rng.uniform(-2, 2, size=(64, 1)) * np.linspace(0.2, 1, 8)
    poses[..., 0] *= rng.uniform(0.2, 1.5, size=(64, 1))
    from simbench.trajectory import Trajectory

    batch = score_trajectories(scene, Trajectory(poses), NAVSIM_V2_2 if name in ("tlc", "lk", "hc") else NAVSIM_V1_1)
    for i in (0, 17, 63):
        alone = score_trajectories(scene, Trajectory(poses[i : i + 1]), NAVSIM_V2_2 if name in ("tlc", "lk", "hc") else NAVSIM_V1_1)
        assert alone.raw[name][0] == batch.raw[name][i]
