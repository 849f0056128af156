"""What a built scenario holds, as ``simbench scenarios show`` reports it: the ego's route (its length,
the junctions it crosses, its turns) and the traffic (how many vehicles enter the network by the end)."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import asdict, dataclass

import sumolib

from simbench.sim.route_draw import route_facts
from simbench.sim.sumo_build import BuiltScenario


@dataclass(frozen=True, slots=True)
class TrafficFacts:
    """Vehicles other than the ego that depart by the scenario's end (warm-up included): from random trips,
    from flows (their expected count), scripted actors; ``per_km`` is all of them per km of passenger lane."""

    random_trips: int
    flows: float
    actors: int
    lane_km: float

    @property
    def total(self) -> float:
        return self.random_trips + self.flows + self.actors

    @property
    def per_km(self) -> float:
        return self.total / self.lane_km if self.lane_km > 0 else 0.0


@dataclass(frozen=True, slots=True)
class ScenarioFacts:
    route: tuple[str, ...]
    route_length: float  # [m] from the ego's start to its goal
    junctions: tuple[str, ...]
    turns: tuple[tuple[str, str], ...]
    traffic: TrafficFacts

    def as_dict(self) -> dict:
        out = asdict(self)
        out["junctions_crossed"] = len(self.junctions)
        out["traffic"] |= {"total": round(self.traffic.total, 1), "per_km": round(self.traffic.per_km, 2)}
        return out


def scenario_facts(built: BuiltScenario) -> ScenarioFacts:
    spec = built.spec
    net = sumolib.net.readNet(str(built.net_file), withInternal=True)
    route = route_facts(net, spec.ego.route, spec.ego.position, spec.ego.goal)
    end = spec.background.warmup + spec.duration
    trips = 0
    trips_file = built.folder / "trips.rou.xml"
    if trips_file.exists():
        for _, element in ET.iterparse(trips_file):
            if element.tag in ("vehicle", "trip") and float(element.get("depart", "0")) <= end:
                trips += 1
            element.clear()
    flows = sum(f.rate * max(min(f.end, spec.duration) - f.begin, 0.0) / 3600.0 for f in spec.background.flows)
    lane_km = sum(ln.getLength() for e in net.getEdges() if not e.getFunction() for ln in e.getLanes()
                  if ln.allows("passenger")) / 1000.0
    traffic = TrafficFacts(trips, round(flows, 1), len(spec.actors), round(lane_km, 3))
    return ScenarioFacts(spec.ego.route, route.length, route.junctions, route.turns, traffic)
