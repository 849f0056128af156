"""PDM-Closed's compiled unroll gives the very plans of the numpy leader search it replaced (kept in
benchmarks/legacy_pdm_closed.py): the same proposals bit for bit, under NAVSIM's quirks and corrected, on random
two-lane scenes and on a curved, signalised fixture scene; and the map-index cache reuses only an equal map."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest
from test_pdm_closed_navsim import _random_scene

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from legacy_pdm_closed import corridor_hits as legacy_corridor_hits  # noqa: E402
from legacy_pdm_closed import legacy_proposals  # noqa: E402

from policies.pdm_closed import PDMClosed  # noqa: E402
from policies.pdm_closed.forecast import forecast_scene  # noqa: E402
from policies.pdm_closed.map_cache import MapIndexCache, same_records  # noqa: E402
from policies.pdm_closed.obstacles import Polygons, corridor_hits  # noqa: E402
from policies.pdm_closed.proposals import CORRECTED, NAVSIM, proposals  # noqa: E402
from simbench import Ragged, RedLights, observation_from_scene  # noqa: E402
from simbench.scene.builder import agent, make_scene, straight_road  # noqa: E402


def _curved_scene():
    """A red light ahead and slower cars on a road that bends: sparse centreline vertices, leaders on both offsets."""
    scene = make_scene(straight_road(length=200, lanes=2), ego_speed=11.0, agents=[
        agent("lead", x=30.0, y=0.2, speed=6.0), agent("left", x=18.0, y=3.4, speed=9.0, heading=0.05),
        agent("oncoming", x=70.0, y=3.5, speed=8.0, heading=np.pi)])
    s = np.linspace(0, 200, 9)
    bend = np.column_stack([s, 6 * np.sin(s / 60)])
    ring = np.array([[45.0, -2.0], [49.0, -2.0], [49.0, 2.0], [45.0, 2.0]])
    red = RedLights(("tl",), Ragged.from_rows([ring]), np.ones((51, 1), bool))
    return dataclasses.replace(scene, map=dataclasses.replace(scene.map, centerline=bend), red_lights=red)


@pytest.mark.parametrize("quirks", [NAVSIM, CORRECTED], ids=["navsim", "corrected"])
def test_proposals_are_bit_identical_to_the_numpy_leader_search(quirks):
    scenes = [_random_scene(seed) for seed in range(12)] + [_curved_scene()]
    led = 0
    for scene in scenes:
        obs = observation_from_scene(scene)
        forecast = forecast_scene(obs)
        got = proposals(forecast, obs.speed_limit, 40, quirks).poses
        expected = legacy_proposals(forecast, obs.speed_limit, 40, quirks).poses
        np.testing.assert_array_equal(got, expected)
        led += not np.allclose(np.diff(got[:, :, 0], axis=1).std(axis=0), 0.0)  # the five profiles did not all run free
    assert led > 3  # leaders shaped many of these proposals, so the search was exercised


def test_corridor_hits_are_the_numpy_ones():
    rng = np.random.default_rng(3)
    line = np.column_stack([np.linspace(0, 60, 13), 4 * np.sin(np.linspace(0, 3, 13))])
    rings = [np.array([[0, 0], [4, 0], [4, 2], [0, 2]]) + rng.uniform([-5, -6], [70, 6]) for _ in range(200)]
    rings += [np.array([[60.5, -0.5], [61.5, -0.5], [61.5, 0.5]]) + [0.0, 4 * np.sin(3)]]  # only the square end cap holds it
    polygons = Polygons.from_rings(rings)
    got, expected = corridor_hits(polygons, line, 1.15), legacy_corridor_hits(polygons, line, 1.15)
    np.testing.assert_array_equal(got, expected)
    assert got.any() and not got.all() and got[-1]


def test_map_index_cache_reuses_only_an_equal_map():
    obs = observation_from_scene(_random_scene(1))
    scene = forecast_scene(obs)
    cache = MapIndexCache()
    first = cache.index(scene)
    again = cache.index(forecast_scene(observation_from_scene(_random_scene(1))))  # new records, same values
    assert again.lanes is first.lanes and again.drivable is first.drivable
    lanes = scene.map.lanes
    wider = dataclasses.replace(lanes, width=lanes.width + 0.5)
    assert not same_records(lanes, wider)
    other = cache.index(dataclasses.replace(scene, map=dataclasses.replace(scene.map, lanes=wider)))
    assert other.lanes is not first.lanes and other.scene.map.lanes is wider


def test_replans_with_the_cache_plan_what_a_fresh_planner_plans():
    observations = [observation_from_scene(_random_scene(seed)) for seed in (2, 2, 5, 2)]
    warm = PDMClosed()
    for obs in observations:
        np.testing.assert_array_equal(warm.plan(obs).poses, PDMClosed().plan(obs).poses)
