"""The real-network families (scenarios/real/): maps in every source format, ego routes drawn per seed,
warmed-up random-trip traffic, the real and train-real suites, and what ``simbench scenarios show`` reports."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import sumolib
import yaml

from simbench.policy import make_policy
from simbench.sim.episode import run_episode
from simbench.sim.episode_scoring import episode_metrics
from simbench.sim.route_draw import (
    RouteDrawError,
    comes_near_itself,
    draw_route,
    junction_nodes,
    revisits_a_node,
    route_facts,
    route_rng,
)
from simbench.sim.scenario import RouteDraw, load_spec
from simbench.sim.scenario_facts import scenario_facts
from simbench.sim.suites import builtin_root, family_files, load_scenario, load_suite
from simbench.sim.sumo_build import build
from simbench.util.typed_yaml import SpecError

MAPS = builtin_root() / "maps"
REAL = builtin_root() / "real" / "families"
REAL_FAMILIES = sorted(p.stem for p in REAL.glob("*.yaml"))


@pytest.fixture(scope="module")
def ingolstadt():
    return sumolib.net.readNet(str(MAPS / "ingolstadt.net.xml.gz"), withInternal=True)


def test_every_real_family_names_a_shipped_map_with_attribution():
    readme = (MAPS / "README.md").read_text()
    assert len(REAL_FAMILIES) >= 3
    maps = set()
    for family in REAL_FAMILIES:
        spec = load_spec(REAL / f"{family}.yaml", seed=1000)
        maps.add((REAL / spec.network.file).resolve())
        assert spec.ego.draw_route is not None and spec.background.random_trips is not None
    assert len(maps) >= 3
    for path in MAPS.iterdir():
        if path.name != "README.md":
            assert f"`{path.name}`" in readme, f"{path.name} has no attribution in scenarios/maps/README.md"


def test_a_drawn_route_runs_from_an_entering_to_a_leaving_edge_through_junctions_with_a_turn(ingolstadt):
    draw = RouteDraw(junctions=(2, 6), length=(150.0, 450.0), turn=True)
    junctions = junction_nodes(ingolstadt)
    routes = set()
    for seed in range(12):
        route = draw_route(ingolstadt, draw, route_rng("real_ingolstadt", seed), position=10.0)
        assert route == draw_route(ingolstadt, draw, route_rng("real_ingolstadt", seed), position=10.0)
        edges = [ingolstadt.getEdge(e) for e in route]
        assert all(b in a.getOutgoing() for a, b in zip(edges[:-1], edges[1:]))  # a connected path
        # nothing leads into the first edge, nothing leads on from the last, but U-turns
        assert not any(a.allows("passenger") and any(c.getDirection() != "t" for c in a.getOutgoing()[edges[0]])
                       for a in edges[0].getIncoming())
        assert not any(b.allows("passenger") and any(c.getDirection() != "t" for c in cs)
                       for b, cs in edges[-1].getOutgoing().items())
        facts = route_facts(ingolstadt, route, 10.0, junctions=junctions)
        assert 2 <= len(facts.junctions) <= 6 and 150.0 <= facts.length <= 450.0 and facts.turns
        routes.add(route)
    assert len(routes) >= 4  # seeds give different routes


def test_route_facts_count_junctions_not_the_nodes_that_only_split_a_road(ingolstadt):
    junctions = junction_nodes(ingolstadt)
    for node in ingolstadt.getNodes():
        neighbours = {e.getToNode().getID() for e in node.getOutgoing() if e.allows("passenger")}
        neighbours |= {e.getFromNode().getID() for e in node.getIncoming() if e.allows("passenger")}
        assert (node.getID() in junctions) == (len(neighbours - {node.getID()}) >= 3)


def test_an_impossible_draw_is_a_clear_error(ingolstadt):
    with pytest.raises(RouteDrawError, match=r"crosses 30-40 junctions over 150-450 m with a turn"):
        draw_route(ingolstadt, RouteDraw(junctions=(30, 40), length=(150.0, 450.0)), route_rng("x", 0), 10.0)


@pytest.mark.parametrize(
    "ego, network, message",
    [
        ({"route": ["a"], "draw_route": {}, "position": 1.0}, None, "ego.route: expected exactly one of route"),
        ({"position": 1.0}, None, "ego.route: expected exactly one of route .* got neither"),
        ({"draw_route": {"junctions": [3, 1]}, "position": 1.0}, None, r"junctions: expected \[min, max\]"),
        ({"draw_route": {}, "position": 1.0}, {"grid": {"number": 3}}, "ego.draw_route: expected a file network"),
    ],
)
def test_bad_route_draws_are_spec_errors(tmp_path, ego, network, message):
    data = {"family": "bad", "description": "d", "tests": "t", "network": network or {"file": "n.net.xml"}, "ego": ego}
    (tmp_path / "n.net.xml").write_text("<net/>")
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(data))
    with pytest.raises(SpecError, match=message):
        load_spec(tmp_path / "bad.yaml")


def test_random_trips_take_a_period_or_a_density_not_both(tmp_path):
    for trips, message in (({"period": 1.0, "density": 5.0}, "exactly one of period, density"),
                           ({"density": -1.0}, "density")):
        data = {"family": "bad", "description": "d", "tests": "t", "network": {"grid": {}},
                "ego": {"route": ["A0A1"]}, "background": {"random_trips": trips}}
        (tmp_path / "bad.yaml").write_text(yaml.safe_dump(data))
        with pytest.raises(SpecError, match=message):
            load_spec(tmp_path / "bad.yaml")


def test_the_real_suites_hold_the_real_families_and_the_synthetic_ones_do_not():
    real, train_real = load_suite("real"), load_suite("train-real")
    assert sorted({i.rsplit("-", 1)[0] for i in real.scenario_ids}) == REAL_FAMILIES
    assert len(real.scenario_ids) == 20 * len(REAL_FAMILIES) and len(train_real.scenario_ids) == 50 * len(REAL_FAMILIES)
    seeds = lambda suite: {int(i.rsplit("-", 1)[1]) for i in suite.scenario_ids}  # noqa: E731
    assert not seeds(real) & seeds(train_real)
    for name in ("smoke", "test", "train", "val"):
        assert not any(i.startswith("real_") for i in load_suite(name).scenario_ids)
    assert set(REAL_FAMILIES) <= set(family_files())  # found by id along the search path


def test_an_openstreetmap_file_is_imported_with_netconvert(tmp_path):
    folder = tmp_path / "families"
    folder.mkdir()
    data = {"family": "osm_road", "description": "d", "tests": "t", "duration": 2.0,
            "network": {"file": str(MAPS / "spreewald.osm")},
            "ego": {"route": ["244341734#0"], "position": 20.0, "speed": 8.0}}
    (folder / "osm_road.yaml").write_text(yaml.safe_dump(data))
    built = build(load_spec(folder / "osm_road.yaml", seed=1), folder, tmp_path / "cache")
    net = sumolib.net.readNet(str(built.net_file))
    assert all(e.allows("passenger") for e in net.getEdges())  # footways and the raceway were left out
    assert {e.getID() for e in net.getEdges()} == {"244341734#0", "-244341734#2"}  # --geometry.remove joined each way
    facts = scenario_facts(built)
    assert facts.junctions == () and facts.route_length == pytest.approx(216.0 + 250.0 + 66.0 - 20.0, abs=15.0)


@pytest.fixture(scope="module")
def built_ingolstadt(tmp_path_factory):
    spec, folder = load_scenario("real_ingolstadt-1000")
    return build(spec, folder, tmp_path_factory.mktemp("cache"))


def test_a_built_real_scenario_carries_its_drawn_route_and_facts(built_ingolstadt):
    spec = built_ingolstadt.spec
    assert spec.ego.draw_route is None and len(spec.ego.route) >= 3
    routes = built_ingolstadt.route_file.read_text()
    assert f'edges="{" ".join(spec.ego.route)}"' in routes
    assert 'depart="60.0"' in routes and "speedLimit" not in routes.split("insertionChecks=")[1].split(">")[0]
    facts = scenario_facts(built_ingolstadt)
    assert len(facts.junctions) >= 2 and facts.turns and facts.traffic.random_trips > 0
    again = build(*load_scenario("real_ingolstadt-1000"), built_ingolstadt.folder.parent.parent)  # the cached build
    assert again.spec == spec


def test_scenarios_show_reports_route_length_junctions_and_traffic(built_ingolstadt):
    env = {**os.environ, "SIMBENCH_CACHE": str(built_ingolstadt.folder.parent.parent)}  # the build above, cached
    out = subprocess.run([sys.executable, "-m", "simbench.cli", "scenarios", "show", "real_ingolstadt-1000"],
                         capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr
    shown = json.loads(out.stdout)
    facts = shown["facts"]
    assert facts["junctions_crossed"] >= 2 and facts["route_length"] > 150.0 and facts["traffic"]["total"] > 0
    assert shown["spec"]["ego"]["route"] == list(built_ingolstadt.spec.ego.route)


def test_after_the_warm_up_the_network_is_full_and_the_expert_stays_on_the_road(built_ingolstadt):
    log = run_episode(built_ingolstadt, make_policy("expert"))
    assert np.count_nonzero(log.agents.valid[0]) >= 3  # background traffic present when the scenario starts
    # On the road to within 5 cm: DAC has no tolerance, and one corner of the slower (comfortable) expert grazes
    # SUMO's outline of a 4 m Ingolstadt corner by 2 cm for one step (docs/metrics.md, divergence 10).
    metrics = episode_metrics(log)
    corners = metrics.rollout.corners[0][metrics.rollout.non_drivable[0]].reshape(-1, 2)
    areas = log.map.areas.polygons
    outside = [areas.distances(c, closed=True).min() for c in corners if not metrics.index.drivable.contains_any(c[None])[0]]
    assert max(outside, default=0.0) < 0.05, outside


def test_a_drawn_route_never_passes_a_node_twice(tmp_path, monkeypatch):
    # Berlin's seed 1001 was drawn a route around a block that crosses a junction twice: its centreline crosses itself,
    # and PDM-Closed, projected onto the later pass, planned at 90 degrees to the road (DAC 0 in the scenes there).
    # The route is drawn again; the seeds whose first pick never looped keep their routes.
    built = build(*load_scenario("real_berlin_adlershof-1001"), tmp_path)
    net = sumolib.net.readNet(str(built.net_file), withInternal=True)
    spec, _ = load_scenario("real_berlin_adlershof-1001")
    route = built.spec.ego.route
    assert not revisits_a_node(net, route)
    drawn = {seed: draw_route(net, spec.ego.draw_route, route_rng(spec.family, seed), spec.ego.position) for seed in (1000, 1001)}
    assert drawn[1001] == route
    monkeypatch.setattr("simbench.sim.route_draw.revisits_a_node", lambda net, route: False)
    looping = draw_route(net, spec.ego.draw_route, route_rng(spec.family, 1001), spec.ego.position)
    assert revisits_a_node(net, looping) and looping != route
    assert draw_route(net, spec.ego.draw_route, route_rng(spec.family, 1000), spec.ego.position) == drawn[1000]


class _Shapes:
    """A stand-in network: edge id -> its shape, all sumolib's ``getEdge(id).getShape()`` gives."""

    def __init__(self, shapes: dict[str, list[tuple[float, float]]]):
        self.shapes = shapes

    def getEdge(self, edge):  # noqa: N802 (sumolib's name)
        shape = self.shapes[edge]
        return type("Edge", (), {"getShape": lambda self: shape})()


def test_a_route_over_a_bridge_across_itself_is_caught_and_a_hairpin_or_a_turn_is_not():
    # east 100 m, north 50 m, west 50 m, then south over the first edge (a bridge: no node in common)
    net = _Shapes({"e": [(0, 0), (100, 0)], "n": [(100, 0), (100, 50)], "w": [(100, 50), (50, 50)],
                   "s": [(50, 50), (50, -50)], "hairpin": [(100, 0), (110, 1.5), (100, 3.0)], "beside": [(50, 50), (50, 3.0)]})
    assert comes_near_itself(net, ("e", "n", "w", "s"))  # crosses (50, 0) at 50 m and again at 250 m
    assert comes_near_itself(net, ("e", "n", "w", "beside"))  # ends 3 m beside its start: within a lane's width
    assert not comes_near_itself(net, ("e", "n", "w"))  # a turn, never near itself
    assert not comes_near_itself(net, ("e", "hairpin"))  # 3 m across, but only 20 m apart along the route
    assert not comes_near_itself(net, ("e", "n", "w", "beside"), near=2.9)
