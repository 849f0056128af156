"""Scenario specs: typed records parsed from the YAML files under ``scenarios/`` (``docs/scenario-format.md``).

A family file is a template: values written ``$name`` are drawn from ``parameters`` with the
scenario seed, so ``family-SEED`` is one distinct, reproducible scenario. Units: metres, seconds,
m/s, vehicles per hour; positions along an edge are metres from its start.
"""

from __future__ import annotations

import ast
import hashlib
import json
import operator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from simbench.util.typed_yaml import SpecError, parse, read_yaml_mapping


def _require_exactly_one(record, fields: tuple[str, ...]) -> None:
    """Refuse a record that sets none or several of ``fields`` (alternatives such as a network's plain/grid/file)."""
    given = [k for k in fields if getattr(record, k) is not None]
    if len(given) != 1:
        raise ValueError(f"expected exactly one of {', '.join(fields)}; got {given or 'none'}")


@dataclass(frozen=True, slots=True)
class Node:
    id: str
    x: float
    y: float
    type: Literal["priority", "traffic_light", "right_before_left", "priority_stop", "allway_stop", "unregulated"] = "priority"


@dataclass(frozen=True, slots=True)
class Edge:
    id: str
    from_: str
    to: str
    lanes: int = 1
    speed: float = 13.89  # [m/s]
    width: float = 3.2  # [m] per lane (SUMO's default)
    priority: int = 1
    shape: tuple[tuple[float, float], ...] = ()
    sidewalk: float = 0.0  # [m] sidewalk width; 0 = none


@dataclass(frozen=True, slots=True)
class Connection:
    from_: str
    to: str
    from_lane: int = -1  # -1: let netconvert decide which lanes connect
    to_lane: int = -1


@dataclass(frozen=True, slots=True)
class PlainNetwork:
    nodes: tuple[Node, ...]
    edges: tuple[Edge, ...]
    connections: tuple[Connection, ...] = ()
    crossings: bool = False  # pedestrian crossings at junctions (netconvert --crossings.guess)
    junction_radius: float = 10.0  # [m] netconvert's turning radius at junctions (its default, 4 m, makes
    # junction shapes so tight that a 5.2 m car's corner leaves them in an ordinary left turn)


@dataclass(frozen=True, slots=True)
class GridNetwork:
    number: int = 3  # junctions per side
    length: float = 150.0  # [m] block length
    lanes: int = 1
    speed: float = 13.89
    traffic_lights: bool = True


@dataclass(frozen=True, slots=True)
class NetworkSpec:
    """Exactly one of ``plain`` (nodes, edges, connections), ``grid`` (netgenerate) or ``file``
    (a ``.net.xml``, OpenStreetMap ``.osm`` or OpenDRIVE ``.xodr`` path relative to the spec)."""

    plain: PlainNetwork | None = None
    grid: GridNetwork | None = None
    file: str | None = None

    def __post_init__(self) -> None:
        _require_exactly_one(self, ("plain", "grid", "file"))


@dataclass(frozen=True, slots=True)
class Phase:
    duration: float  # [s]
    state: str  # SUMO link states, one character per controlled link (r, y, g, G, ...)


@dataclass(frozen=True, slots=True)
class TrafficLight:
    junction: str
    phases: tuple[Phase, ...]
    offset: float = 0.0  # [s]


@dataclass(frozen=True, slots=True)
class VehicleType:
    id: str
    length: float = 4.6
    width: float = 1.9
    accel: float = 2.6  # [m/s^2]
    decel: float = 4.5
    max_speed: float = 33.0
    sigma: float = 0.5  # Krauss driver imperfection
    tau: float = 1.0  # [s] desired headway
    min_gap: float = 2.5  # [m]
    speed_factor: float = 1.0
    vclass: Literal["passenger", "truck", "bus", "bicycle"] = "passenger"


@dataclass(frozen=True, slots=True)
class Flow:
    id: str
    route: tuple[str, ...]  # edge ids
    rate: float  # [veh/h]
    begin: float = 0.0
    end: float = 3600.0
    type: str = "car"
    depart_lane: str = "best"
    depart_speed: str = "max"


@dataclass(frozen=True, slots=True)
class RandomTrips:
    """SUMO's randomTrips.py, seeded with the scenario seed: a trip every ``period`` seconds."""

    period: float
    end: float = 300.0
    fringe_factor: float = 5.0
    min_distance: float = 100.0
    type: str = "car"


@dataclass(frozen=True, slots=True)
class Background:
    flows: tuple[Flow, ...] = ()
    random_trips: RandomTrips | None = None


@dataclass(frozen=True, slots=True)
class Trigger:
    """When a scripted action fires: at ``time``, when the ego's box centre comes within ``distance``
    metres of the actor, or when the time to collision along the ego's heading drops below ``ttc``."""

    time: float | None = None
    distance: float | None = None
    ttc: float | None = None

    def __post_init__(self) -> None:
        _require_exactly_one(self, ("time", "distance", "ttc"))


@dataclass(frozen=True, slots=True)
class Action:
    """``brake`` to ``speed`` at ``decel``; ``cut_in`` to ``lane`` over ``duration``; ``set_speed``;
    ``run_red_light`` (ignore signals and right of way from now on)."""

    kind: Literal["brake", "cut_in", "set_speed", "run_red_light"]
    speed: float = 0.0
    decel: float = 6.0
    lane: int = 0
    duration: float = 2.0


@dataclass(frozen=True, slots=True)
class ScriptedEvent:
    when: Trigger
    do: Action


@dataclass(frozen=True, slots=True)
class Actor:
    """A scripted vehicle, a vehicle parked on its lane (``parked``: it blocks the lane), or a
    pedestrian walking ``route`` (edges with sidewalks) from ``depart``."""

    id: str
    kind: Literal["vehicle", "parked", "pedestrian"]
    route: tuple[str, ...]
    position: float = 0.0
    lane: int = 0
    speed: float = 0.0
    depart: float = 0.0
    type: str = "car"
    events: tuple[ScriptedEvent, ...] = ()


@dataclass(frozen=True, slots=True)
class Ego:
    route: tuple[str, ...]  # edge ids through every junction the ego will cross
    position: float  # [m] along the first edge (rear axle)
    lane: int = 0
    speed: float = 10.0
    goal: float | None = None  # [m] along the last edge; None = its end


@dataclass(frozen=True, slots=True)
class Parameter:
    """A value drawn per seed: ``uniform: [lo, hi]`` or ``choice: [a, b, ...]``."""

    uniform: tuple[float, float] | None = None
    choice: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        _require_exactly_one(self, ("uniform", "choice"))


@dataclass(frozen=True, slots=True)
class ScenarioSpec:
    family: str
    description: str
    tests: str
    network: NetworkSpec
    ego: Ego
    duration: float = 20.0  # [s]
    traffic_lights: tuple[TrafficLight, ...] = ()
    vehicle_types: tuple[VehicleType, ...] = ()
    background: Background = field(default_factory=Background)
    actors: tuple[Actor, ...] = ()
    parameters: dict[str, Parameter] = field(default_factory=dict)
    seed: int = 0
    reference_policy: str = "pdm_closed"  # whose closed-loop run normalises EP (NAVSIM: PDM-Closed)
    replan_interval: float = 0.5  # [s]

    @property
    def scenario_id(self) -> str:
        return f"{self.family}-{self.seed:04d}"

    def content_hash(self) -> str:
        """Hash of everything that defines the scenario (its compiled SUMO files and its runs)."""
        blob = json.dumps(asdict(self), sort_keys=True, default=str).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


DEFAULT_TYPES = (VehicleType("car"),)


_OPERATORS = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul, ast.Div: operator.truediv}


def _evaluate(text: str, params: dict[str, float], source: str, path: str) -> float:
    """``$name`` or an arithmetic expression of parameters and numbers, e.g. ``$gap + 50``."""

    def walk(node):
        if isinstance(node, ast.Expression):
            return walk(node.body)
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)):
            return node.value
        if isinstance(node, ast.Name):
            if node.id not in params:
                known = ", ".join(sorted(params)) or "none"
                raise SpecError(f"{source}: {path}: unknown parameter ${node.id}; parameters: {known}")
            return params[node.id]
        if isinstance(node, ast.BinOp) and type(node.op) in _OPERATORS:
            return _OPERATORS[type(node.op)](walk(node.left), walk(node.right))
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            return -walk(node.operand)
        raise SpecError(f"{source}: {path}: expected $parameter arithmetic (+ - * /), got {text!r}")

    try:
        tree = ast.parse(text.replace("$", ""), mode="eval")
    except SyntaxError:
        raise SpecError(f"{source}: {path}: expected $parameter arithmetic (+ - * /), got {text!r}") from None
    result = walk(tree)
    return round(result, 6) if isinstance(result, float) else result


def _substitute(value, params: dict[str, float], source: str, path: str = ""):
    if isinstance(value, str) and "$" in value:
        return _evaluate(value, params, source, path)
    if isinstance(value, dict):
        return {k: _substitute(v, params, source, f"{path}.{k}" if path else str(k)) for k, v in value.items()}
    if isinstance(value, list):
        return [_substitute(v, params, source, f"{path}[{i}]") for i, v in enumerate(value)]
    return value


def sample_parameters(parameters: dict[str, Parameter], family: str, seed: int) -> dict[str, float]:
    """Deterministic draws: the same (family, seed) always gives the same values, in any process."""
    family_key = int(hashlib.sha256(family.encode()).hexdigest()[:8], 16)
    rng = np.random.default_rng([family_key, seed])
    out = {}
    for name in sorted(parameters):
        p = parameters[name]
        if p.uniform is not None:
            out[name] = round(float(rng.uniform(*p.uniform)), 3)
        else:
            out[name] = p.choice[int(rng.integers(len(p.choice)))]
    return out


def load_spec(path: str | Path, seed: int = 0) -> ScenarioSpec:
    """Read a family file and instantiate it for ``seed``."""
    path = Path(path)
    source = str(path)
    raw = read_yaml_mapping(path)
    params = parse(dict[str, Parameter], raw.get("parameters", {}), source, "parameters")
    values = sample_parameters(params, str(raw.get("family", path.stem)), seed)
    resolved = _substitute({k: v for k, v in raw.items() if k != "parameters"}, values, source)
    resolved["parameters"] = raw.get("parameters", {})
    resolved["seed"] = seed
    spec = parse(ScenarioSpec, resolved, source)
    _check_references(spec, source)
    return spec


def _check_references(spec: ScenarioSpec, source: str) -> None:
    types = {t.id for t in spec.vehicle_types} | {t.id for t in DEFAULT_TYPES}
    for i, actor in enumerate(spec.actors):
        if actor.kind != "pedestrian" and actor.type not in types:
            raise SpecError(f"{source}: actors[{i}].type: expected one of the vehicle types {sorted(types)}, got {actor.type!r}")
    for i, flow in enumerate(spec.background.flows):
        if flow.type not in types:
            raise SpecError(
                f"{source}: background.flows[{i}].type: expected one of the vehicle types {sorted(types)}, got {flow.type!r}"
            )
    if spec.network.plain is not None:
        edges = {e.id for e in spec.network.plain.edges}
        nodes = {n.id for n in spec.network.plain.nodes}
        for i, e in enumerate(spec.network.plain.edges):
            for end in ("from_", "to"):
                if getattr(e, end) not in nodes:
                    raise SpecError(
                        f"{source}: network.plain.edges[{i}].{end.rstrip('_')}: expected a node id, got {getattr(e, end)!r}"
                    )
        routes = [("ego.route", spec.ego.route)] + [(f"actors[{i}].route", a.route) for i, a in enumerate(spec.actors)]
        routes += [(f"background.flows[{i}].route", f.route) for i, f in enumerate(spec.background.flows)]
        for where, route in routes:
            for k, edge in enumerate(route):
                if edge not in edges:
                    raise SpecError(f"{source}: {where}[{k}]: expected an edge id of the network, got {edge!r}")
    if spec.duration <= 0:
        raise SpecError(f"{source}: duration: expected a positive number of seconds, got {spec.duration}")
