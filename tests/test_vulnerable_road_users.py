"""Vulnerable road users (issue 14): cyclists on the carriageway, zebra crossings where SUMO traffic gives way, and a
jaywalker stepping out between parked cars; the specs' errors, what SUMO does with them, and how pictures draw them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image

from simbench.media.palette import AGENT_COLORS
from simbench.media.top_view import PIXELS_PER_METRE, SIZE, draw_top_view
from simbench.policy import make_policy
from simbench.scene.record import AgentType
from simbench.sim.episode import run_episode
from simbench.sim.episode_scoring import episode_metrics
from simbench.sim.scenario import load_spec
from simbench.sim.sumo_build import build
from simbench.states import PACIFICA, rear_axle_to_center
from simbench.util.typed_yaml import SpecError

FAMILIES = Path(__file__).parents[1] / "scenarios" / "families"
STREET = {  # a two-way street with sidewalks (lane 0 of each edge), a node in the middle
    "family": "street", "description": "d", "tests": "t", "duration": 2.0,
    "network": {"plain": {
        "nodes": [{"id": "W", "x": 0.0, "y": 0.0}, {"id": "M", "x": 100.0, "y": 0.0}, {"id": "E", "x": 200.0, "y": 0.0}],
        "edges": [{"id": i, "from": a, "to": b, "sidewalk": 2.0}
                  for i, a, b in (("WM", "W", "M"), ("MW", "M", "W"), ("ME", "M", "E"), ("EM", "E", "M"))],
    }},
    "ego": {"route": ["WM", "ME"], "position": 10.0, "lane": 1},
}


def street(tmp_path: Path, change=None) -> Path:
    data = yaml.safe_load(yaml.safe_dump(STREET))
    if change:
        change(data)
    path = tmp_path / "street.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def actors(*items):
    return lambda d: d.__setitem__("actors", list(items))


def crossing(**fields):
    return lambda d: d["network"]["plain"].__setitem__("crossings", [{"node": "M", "edges": ["ME", "EM"]} | fields])


@pytest.mark.parametrize("change, message", [
    (actors({"id": "bike", "kind": "bicycle", "route": ["WM"], "type": "car", "lane": 1}),
     r"actors\[0\]\.type: expected a vehicle type of vclass bicycle for a bicycle actor \(bicycle\), got 'car' "
     r"\(vclass passenger\)"),
    (actors({"id": "p", "kind": "pedestrian", "route": ["WM"], "type": "car"}),
     r"actors\[0\]\.type: expected no type for a pedestrian \(SUMO's default person\), got 'car'"),
    (actors({"id": "p", "kind": "pedestrian", "route": ["WM"], "events": [{"when": {"time": 1.0}, "do": {"kind": "brake"}}]}),
     r"actors\[0\]\.events: expected at most one event for a pedestrian, a jaywalk, got \['brake'\]"),
    (actors({"id": "car", "kind": "vehicle", "route": ["WM"], "lane": 1,
             "events": [{"when": {"time": 1.0}, "do": {"kind": "jaywalk", "speed": 1.5}}]}),
     r"actors\[0\]\.events\[0\]\.do\.kind: expected a vehicle action \(jaywalk is for pedestrians\) for a vehicle actor"),
    (actors({"id": "p", "kind": "pedestrian", "route": ["WM"],
             "events": [{"when": {"time": 1.0}, "do": {"kind": "jaywalk", "speed": 0.0}}]}),
     r"actors\[0\]\.events\[0\]\.do\.speed: expected a walking speed > 0 and <= 6 m/s for jaywalk, got 0"),
    (crossing(node="X"), r"network\.plain\.crossings\[0\]\.node: expected a node id, got 'X'"),
    (lambda d: d["network"]["plain"].__setitem__("crossings", [{"node": "W", "edges": ["ME"]}]),
     r"network\.plain\.crossings\[0\]\.edges\[0\]: expected an edge of node 'W' \(MW, WM\), got 'ME'"),
    (crossing(width=0.0), r"network\.plain\.crossings\[0\]\.width: expected a value > 0 m, got 0"),
    (lambda d: [e.__setitem__("sidewalk", 0.0) for e in d["network"]["plain"]["edges"]] and crossing()(d),
     r"network\.plain\.crossings\[0\]\.edges: expected an edge with a sidewalk among \['ME', 'EM'\] .*got none"),
])
def test_bad_vulnerable_road_user_specs_name_the_field(tmp_path, change, message):
    with pytest.raises(SpecError, match=message):
        load_spec(street(tmp_path, change))


def test_a_bicycle_actor_takes_the_bicycle_type_and_a_vehicle_the_car_type(tmp_path):
    spec = load_spec(street(tmp_path, actors({"id": "bike", "kind": "bicycle", "route": ["WM"], "lane": 1},
                                             {"id": "car", "kind": "vehicle", "route": ["WM"], "lane": 1})))
    assert [a.type for a in spec.actors] == ["bicycle", "car"]


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    return tmp_path_factory.getbasetemp() / "sumo-cache"


def episode(family: str, seed: int, policy: str, cache: Path, path: Path | None = None):
    path = path or FAMILIES / f"{family}.yaml"
    return run_episode(build(load_spec(path, seed), path.parent, cache), make_policy(policy))


def column(log, agent_id: str) -> int:
    return log.agents.ids.index(agent_id)


def test_a_cyclist_is_observed_as_a_bicycle_of_its_size_and_speed(cache):
    log = episode("cyclist", 9000, "idm", cache)
    a, n = log.agents, column(log, "cyclist")
    assert a.kind[n] == AgentType.BICYCLE and (a.length[n], a.width[n]) == (1.75, 0.65)
    speed = np.hypot(*a.velocity[a.valid[:, n], n].T)
    assert 4.0 <= speed.min() and speed.max() <= 6.5 + 1e-6
    assert episode_metrics(log).results["nc"].value[0] == 1.0  # idm follows it


def _oncoming_min_speed(log) -> float:
    """[m/s] the slowest the oncoming car went while a walker was on the zebra (x 148..152) in the oncoming lane."""
    a, car = log.agents, column(log, "oncoming")
    walkers = [column(log, w) for w in ("walker_near", "walker_second", "walker_far")]
    on_zebra = np.zeros(a.num_frames, bool)
    for w in walkers:
        x, y = a.center[:, w].T
        on_zebra |= a.valid[:, w] & (np.abs(x - 150.0) < 2.0) & (y > 0.0) & (y < 3.2)
    speeds = np.hypot(*a.velocity[:, car].T)
    return float(speeds[on_zebra & a.valid[:, car]].min())


def test_sumo_traffic_stops_at_a_zebra_and_not_at_a_plain_crossing(cache, tmp_path):
    zebra = episode("zebra_crossing", 1000, "expert", cache)
    assert _oncoming_min_speed(zebra) < 0.1  # it waited at the zebra while a pedestrian crossed its lane
    # so did the expert: down to walking pace (0.54 m/s in this seed), where it keeps above 3 m/s at a plain crossing
    assert zebra.ego_states[:, 3].min() < 1.0 and episode_metrics(zebra).results["nc"].value[0] == 1.0
    data = yaml.safe_load((FAMILIES / "zebra_crossing.yaml").read_text())
    data["network"]["plain"]["crossings"][0]["priority"] = False  # the same crossing, unprioritised: people wait
    plain = tmp_path / "families" / "zebra_crossing.yaml"
    plain.parent.mkdir()
    plain.write_text(yaml.safe_dump(data))
    assert episode("zebra_crossing", 1000, "expert", cache, plain).ego_states[:, 3].min() > 3.0


def test_a_jaywalker_steps_out_between_parked_cars_into_the_ego_lane(cache):
    log = episode("jaywalker", 1000, "constant_velocity", cache)
    a, n = log.agents, column(log, "jaywalker")
    x, y = a.center[:, n].T
    speed = np.hypot(*a.velocity[:, n].T)
    out = int(np.argmax(speed > 0))
    assert out > 10 and np.all(speed[:out] == 0) and np.ptp(y[:out]) == 0  # it stood on the sidewalk until then
    assert y[0] < -6.4 and np.ptp(x) == 0  # south of the parking lane (y -6.4 .. -3.2), then straight north
    gap = [a.center[0, column(log, p), 0] for p in ("parked_2", "parked_3")]
    assert gap[0] + 2.3 < x[0] < gap[1] - 2.3  # between the two parked cars' bumpers
    in_lane = np.flatnonzero((y > -3.2) & (y < 0.0))  # the ego's lane, lane 2
    assert len(in_lane) and speed[in_lane].min() > 1.0
    assert episode_metrics(log).results["nc"].value[0] == 0.0  # the ego that holds its speed hits it
    expert = episode("jaywalker", 1000, "expert", cache)  # SUMO's ego brakes for the jaywalker's shadow
    assert expert.ego_states[:, 3].min() < 6.0 and episode_metrics(expert).results["nc"].value[0] == 1.0


def test_pictures_draw_each_kind_in_its_own_colour_and_pedestrians_big_enough_to_see(cache, tmp_path):
    colors = {AGENT_COLORS[k] for k in (AgentType.VEHICLE, AgentType.PEDESTRIAN, AgentType.BICYCLE)}
    assert len(colors) == 3
    log = episode("jaywalker", 1000, "constant_velocity", cache)
    step = 20
    image = np.asarray(Image.open(draw_top_view(log, step, tmp_path / "jaywalker.png")).convert("RGB"))
    center = rear_axle_to_center(log.ego_states[step, :3], PACIFICA)
    d = (log.agents.center[step, column(log, "jaywalker")] - center[:2]) * PIXELS_PER_METRE
    px, py = int(round(SIZE[0] / 2 + d[0])), int(round(SIZE[1] / 2 - d[1]))
    pedestrian = np.all(image == AGENT_COLORS[AgentType.PEDESTRIAN], axis=-1)
    assert pedestrian[py, px] and pedestrian.sum() >= 0.8 * np.pi * (0.4 * PIXELS_PER_METRE) ** 2  # a disc, not 2 x 4 px
    assert np.all(image == AGENT_COLORS[AgentType.VEHICLE], axis=-1).sum() > 100  # the parked cars
