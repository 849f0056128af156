"""Public API hygiene: star imports, registries that fail loudly, preset construction checks."""

from __future__ import annotations

import functools
import importlib

import numpy as np
import pytest

from simbench.metrics import METRICS, metric
from simbench.presets import NAVSIM_V1_1, NAVSIM_V2_2, Preset, preset
from simbench.scene.builder import agent, make_scene, straight_road, with_area
from simbench.scene.record import AgentType, Ragged, RedLights
from simbench.scoring import score_trajectories
from simbench.trajectory import Trajectory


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


def _box(x0, x1, y0, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


@functools.cache
def _busy_scene():
    # Lanes: east y = 0 (route) and 3.5, west (oncoming) y = 7; road y in [-1.75, 8.75]; a junction at x 40 ... 55.
    road = with_area(straight_road(lanes=2, oncoming_lanes=1), _box(40.0, 55.0, -1.75, 8.75))
    agents = [
        agent("lead", x=30.0, speed=2.0),  # slow car ahead in lane 0: NC and TTC for the faster plans
        agent("cone", x=20.0, y=-1.8, kind=AgentType.STATIC, length=0.5, width=0.5),  # road edge: NC 0.5 drifting right
    ]
    red = RedLights(("tl",), Ragged.from_rows([_box(20.0, 24.0, 1.75, 5.25)]), np.ones((51, 1), bool))  # in lane 1
    return make_scene(road, ego_speed=8.0, agents=agents, red_lights=red)


@functools.cache
def _plans():
    # Grid of 8 speeds (0 brakes hard from 8 m/s: C, HC) x 8 lateral targets reached by t = 2 s (-5: off the
    # road, DAC; 0.7 ... 3.5: off-centre, LK, lane 1's red light, TLC; 5.5, 7: oncoming lane, DDC), with noise.
    rng = np.random.default_rng(3)
    t = np.arange(1, 9) * 0.5
    speeds = np.array([0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 14.0])
    lateral = np.array([-5.0, -1.0, 0.0, 0.7, 2.0, 3.5, 5.5, 7.0])
    ramp = np.clip(t / 2.0, 0.0, 1.0)
    ramp = ramp * ramp * (3.0 - 2.0 * ramp)
    x = speeds[:, None, None] * t * rng.uniform(0.9, 1.1, size=(8, 8, 1))
    y = lateral[None, :, None] * ramp + rng.normal(0.0, 0.05, size=(8, 8, 1))
    return np.stack(np.broadcast_arrays(x, y, np.zeros_like(x)), axis=-1).reshape(64, 8, 3)


@functools.cache
def _scores(preset_name, i=None):
    """Scores of all 64 plans (``i`` None) or of plan ``i`` alone."""
    poses = _plans() if i is None else _plans()[i : i + 1]
    return score_trajectories(_busy_scene(), Trajectory(poses), preset(preset_name))


@pytest.mark.parametrize("name", sorted(METRICS))
def test_every_metric_agrees_between_g1_and_g64(name):
    presets = [p.name for p in (NAVSIM_V1_1, NAVSIM_V2_2) if name in p.metric_names]
    assert presets, f"no preset computes {name}"
    for p in presets:
        batch = _scores(p).raw[name]
        assert batch.shape == (64,)
        values = np.unique(batch)
        assert len(values) >= 2, f"{p}: {name} takes only the values {values.tolist()} over the 64 plans"
        # One plan of each value, plus a few fixed ones.
        indices = sorted({int(np.argmax(batch == v)) for v in values} | {0, 17, 63})
        for i in indices:
            alone = _scores(p, i).raw[name]
            assert alone[0] == batch[i], (p, name, i, alone[0], batch[i])
