"""Scenario specs: typed records parsed from the YAML files under ``scenarios/`` (``docs/scenario-format.md``).

A family file is a template: values written ``$name`` are drawn from ``parameters`` with the
scenario seed, so ``family-SEED`` is one distinct, reproducible scenario. Units: metres, seconds,
m/s, vehicles per hour; positions along an edge are metres from its start.

Every value SUMO would refuse when it loads the compiled files (a zero flow rate aside, which means
no flow) is refused here, when the file is parsed: the only error is :class:`SpecError`, naming the
file and the field.
"""

from __future__ import annotations

import ast
import hashlib
import json
import math
import operator
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from simbench.util.typed_yaml import FieldError, SpecError, field_path, parse, read_yaml_mapping, show_value

FAMILY_NAME = re.compile(r"^[A-Za-z0-9_]+$")  # a family's name is its file name; ids are FAMILY-SEED
EGO_ID = "ego"  # the ego's SUMO vehicle id, so no actor may take it
_SUMO_ID_FORBIDDEN = " \t\n\r|\\'\";,<>&"  # SUMO refuses ids with these characters (SUMOXMLDefinitions::isValidNetID)
_SIGNAL_STATES = "rygGsuoO"  # SUMO's link states: red, yellow, green minor/major, right-turn arrow, red-yellow, off
DEPART_LANES = ("random", "free", "allowed", "best", "best_prob", "first")  # or a lane index
DEPART_SPEEDS = ("random", "max", "desired", "speedLimit", "last", "avg")  # or a speed [m/s]
MAX_FLOW_RATE = 3.6e6  # [veh/h] one vehicle per millisecond, SUMO's time resolution (higher rates: "invalid repetition rate")
NETWORK_FILE_SUFFIXES = (".net.xml", ".net.xml.gz", ".osm", ".xodr")
MAX_WALKING_SPEED = 6.0  # [m/s] a running pedestrian


def _check_sumo_id(field: str, value: str) -> None:
    if not value or value.startswith(":") or any(c in _SUMO_ID_FORBIDDEN for c in value):
        expected = f"a SUMO id (not empty, not starting with ':', none of {_SUMO_ID_FORBIDDEN!r})"
        raise FieldError(field, f"expected {expected}, got {show_value(value)}")


def _check_ids(field: str, values: tuple[str, ...]) -> None:
    if not values:
        raise FieldError(field, "expected a non-empty list of edge ids, got []")
    for i, value in enumerate(values):
        _check_sumo_id(f"{field}[{i}]", value)


def _check_range(record, field: str, low: float | None = None, high: float | None = None, low_open: bool = False,
                 unit: str = "") -> None:
    """Refuse ``record.field`` outside ``[low, high]`` (``(low, high]`` when ``low_open``)."""
    value = getattr(record, field)
    if value is None:
        return
    too_low = low is not None and (value <= low if low_open else value < low)
    if too_low or (high is not None and value > high):
        lower = "" if low is None else (f"> {low:g}" if low_open else f">= {low:g}")
        upper = "" if high is None else f"<= {high:g}"
        bounds = " and ".join(b for b in (lower, upper) if b)
        raise FieldError(field, f"expected a value {bounds}{' ' + unit if unit else ''}, got {value:g}")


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

    def __post_init__(self) -> None:
        _check_sumo_id("id", self.id)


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

    def __post_init__(self) -> None:
        _check_sumo_id("id", self.id)
        _check_range(self, "lanes", 1)
        _check_range(self, "speed", 0.0, low_open=True, unit="m/s")
        _check_range(self, "width", 0.0, low_open=True, unit="m")
        _check_range(self, "sidewalk", 0.0, unit="m")


@dataclass(frozen=True, slots=True)
class Connection:
    from_: str
    to: str
    from_lane: int = -1  # -1 (both): let netconvert decide which lanes connect
    to_lane: int = -1

    def __post_init__(self) -> None:
        _check_range(self, "from_lane", -1)
        _check_range(self, "to_lane", -1)
        if (self.from_lane < 0) != (self.to_lane < 0):
            raise FieldError("to_lane" if self.from_lane >= 0 else "from_lane",
                             f"expected from_lane and to_lane both >= 0 or both -1, got {self.from_lane} and {self.to_lane}")


@dataclass(frozen=True, slots=True)
class Crossing:
    """A pedestrian crossing at ``node`` over ``edges`` (edges of that node, each with a sidewalk beside it), ``width``
    metres wide. ``priority``: a zebra, where vehicles yield to pedestrians; without it pedestrians wait for a gap."""

    node: str
    edges: tuple[str, ...]
    priority: bool = True
    width: float = 4.0  # [m]

    def __post_init__(self) -> None:
        _check_sumo_id("node", self.node)
        _check_ids("edges", self.edges)
        _check_range(self, "width", 0.0, low_open=True, unit="m")


@dataclass(frozen=True, slots=True)
class PlainNetwork:
    nodes: tuple[Node, ...]
    edges: tuple[Edge, ...]
    connections: tuple[Connection, ...] = ()
    # true: netconvert guesses crossings at junctions (--crossings.guess; pedestrians there yield to vehicles);
    # a list: exactly these crossings (a zebra is one with priority)
    crossings: bool | tuple[Crossing, ...] = False
    junction_radius: float = 10.0  # [m] netconvert's turning radius at junctions (its default, 4 m, makes
    # junction shapes so tight that a 5.2 m car's corner leaves them in an ordinary left turn)

    def __post_init__(self) -> None:
        for name in ("nodes", "edges"):
            if not getattr(self, name):
                raise FieldError(name, f"expected a non-empty list of {name}, got []")
        _check_range(self, "junction_radius", 0.0, unit="m")


@dataclass(frozen=True, slots=True)
class GridNetwork:
    number: int = 3  # junctions per side
    length: float = 150.0  # [m] block length
    lanes: int = 1
    speed: float = 13.89
    traffic_lights: bool = True
    # [m] netgenerate's default. urban_grid's test seeds at 10 m (PlainNetwork's) against 4 m, with the expert that
    # slows for curves: the tracked human future leaves the road in 53 against 30 of 330 scenes, PDM-Closed's
    # open-loop DAC is 0.980 against 0.982, the expert's closed-loop EPDMS 0.990 against 0.979: no clear winner
    junction_radius: float = 4.0

    def __post_init__(self) -> None:
        _check_range(self, "number", 2)
        _check_range(self, "length", 0.0, low_open=True, unit="m")
        _check_range(self, "lanes", 1)
        _check_range(self, "speed", 0.0, low_open=True, unit="m/s")
        _check_range(self, "junction_radius", 0.0, unit="m")


@dataclass(frozen=True, slots=True)
class NetworkSpec:
    """Exactly one of ``plain`` (nodes, edges, connections), ``grid`` (netgenerate) or ``file``
    (a ``.net.xml``, OpenStreetMap ``.osm`` or OpenDRIVE ``.xodr`` path relative to the spec)."""

    plain: PlainNetwork | None = None
    grid: GridNetwork | None = None
    file: str | None = None

    def __post_init__(self) -> None:
        _require_exactly_one(self, ("plain", "grid", "file"))
        if self.file is not None and not self.file.endswith(NETWORK_FILE_SUFFIXES):
            raise FieldError("file", f"expected a {', '.join(NETWORK_FILE_SUFFIXES)} file, got {self.file!r}")


@dataclass(frozen=True, slots=True)
class Phase:
    duration: float  # [s]
    state: str  # SUMO link states, one character per controlled link (r, y, g, G, ...)

    def __post_init__(self) -> None:
        _check_range(self, "duration", 0.0, low_open=True, unit="s")
        if not self.state or any(c not in _SIGNAL_STATES for c in self.state):
            raise FieldError("state", f"expected one SUMO link state ({', '.join(_SIGNAL_STATES)}) per controlled link, "
                                      f"got {self.state!r}")


@dataclass(frozen=True, slots=True)
class TrafficLight:
    """A static programme (SUMO programID ``simbench``, the active one) for the traffic light ``junction``
    (its node id in a plain network; the net's traffic-light id in a grid or file network)."""

    junction: str
    phases: tuple[Phase, ...]
    offset: float = 0.0  # [s]

    def __post_init__(self) -> None:
        _check_sumo_id("junction", self.junction)
        if not self.phases:
            raise FieldError("phases", "expected a non-empty list of phases, got []")
        lengths = {len(p.state) for p in self.phases}
        if len(lengths) > 1:
            raise FieldError("phases", f"expected states of one length (one character per link), got lengths {sorted(lengths)}")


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

    def __post_init__(self) -> None:
        _check_sumo_id("id", self.id)
        for name, unit in (("length", "m"), ("width", "m"), ("accel", "m/s^2"), ("decel", "m/s^2"), ("max_speed", "m/s"),
                           ("tau", "s"), ("speed_factor", "")):
            _check_range(self, name, 0.0, low_open=True, unit=unit)
        _check_range(self, "sigma", 0.0, 1.0)
        _check_range(self, "min_gap", 0.0, unit="m")


@dataclass(frozen=True, slots=True)
class Flow:
    """Vehicles at ``rate`` per hour along ``route`` from ``begin`` to ``end`` [s]; rate 0 means no flow
    (so a parameter may switch a flow off). ``depart_lane``: one of DEPART_LANES or a lane index;
    ``depart_speed``: one of DEPART_SPEEDS or a speed [m/s]."""

    id: str
    route: tuple[str, ...]  # edge ids
    rate: float  # [veh/h]
    begin: float = 0.0
    end: float = 3600.0
    type: str = "car"
    depart_lane: str = "best"
    depart_speed: str = "max"

    def __post_init__(self) -> None:
        _check_sumo_id("id", self.id)
        _check_ids("route", self.route)
        _check_range(self, "rate", 0.0, MAX_FLOW_RATE, unit="veh/h (0: no flow)")
        _check_range(self, "begin", 0.0, unit="s")
        if self.end < self.begin:
            raise FieldError("end", f"expected a time >= begin ({self.begin:g} s), got {self.end:g}")
        if self.depart_lane not in DEPART_LANES and not self.depart_lane.isdigit():
            expected = f"one of {', '.join(DEPART_LANES)} or a lane index"
            raise FieldError("depart_lane", f"expected {expected}, got {show_value(self.depart_lane)}")
        if self.depart_speed not in DEPART_SPEEDS and not _is_speed(self.depart_speed):
            expected = f"one of {', '.join(DEPART_SPEEDS)} or a speed >= 0 [m/s]"
            raise FieldError("depart_speed", f"expected {expected}, got {show_value(self.depart_speed)}")


def _is_speed(text: str) -> bool:
    try:
        return 0.0 <= float(text) < float("inf")
    except ValueError:
        return False


@dataclass(frozen=True, slots=True)
class RandomTrips:
    """SUMO's randomTrips.py, seeded with the scenario seed: a trip every ``period`` seconds, or
    ``density`` trips per hour and kilometre of lane (randomTrips' ``--insertion-density``)."""

    period: float | None = None
    density: float | None = None  # [veh/h/km]
    end: float = 300.0
    fringe_factor: float = 5.0
    min_distance: float = 100.0
    type: str = "car"

    def __post_init__(self) -> None:
        _require_exactly_one(self, ("period", "density"))
        _check_range(self, "period", 0.0, low_open=True, unit="s")
        _check_range(self, "density", 0.0, low_open=True, unit="veh/h/km")
        _check_range(self, "end", 0.0, low_open=True, unit="s")
        _check_range(self, "fringe_factor", 0.0)
        _check_range(self, "min_distance", 0.0, unit="m")


@dataclass(frozen=True, slots=True)
class Background:
    flows: tuple[Flow, ...] = ()
    random_trips: RandomTrips | None = None
    # [s] SUMO runs the background this long before the ego and the actors depart, so that a network
    # filled by random trips from its fringe is in a steady state when the scenario starts
    warmup: float = 0.0

    def __post_init__(self) -> None:
        _check_range(self, "warmup", 0.0, unit="s")


@dataclass(frozen=True, slots=True)
class Trigger:
    """When a scripted action fires: at ``time``, when the ego's box centre comes within ``distance``
    metres of the actor, or when the time to collision along the ego's heading drops below ``ttc``."""

    time: float | None = None
    distance: float | None = None
    ttc: float | None = None

    def __post_init__(self) -> None:
        _require_exactly_one(self, ("time", "distance", "ttc"))
        _check_range(self, "time", 0.0, unit="s")
        _check_range(self, "distance", 0.0, unit="m")
        _check_range(self, "ttc", 0.0, low_open=True, unit="s")


@dataclass(frozen=True, slots=True)
class Action:
    """``brake`` to ``speed`` at ``decel``; ``cut_in`` to ``lane`` over ``duration``; ``set_speed``;
    ``run_red_light`` (ignore signals and right of way from now on); ``jaywalk`` (pedestrians only): step off the
    sidewalk at right angles to the edge, across its carriageway, walking at ``speed`` for ``duration``, then stand."""

    kind: Literal["brake", "cut_in", "set_speed", "run_red_light", "jaywalk"]
    speed: float = 0.0
    decel: float = 6.0
    lane: int = 0
    duration: float = 2.0

    def __post_init__(self) -> None:
        _check_range(self, "speed", 0.0, unit="m/s")
        _check_range(self, "decel", 0.0, low_open=True, unit="m/s^2")
        _check_range(self, "lane", 0)
        _check_range(self, "duration", 0.0, low_open=True, unit="s")
        if self.kind == "jaywalk" and not 0.0 < self.speed <= MAX_WALKING_SPEED:
            raise FieldError("speed", f"expected a walking speed > 0 and <= {MAX_WALKING_SPEED:g} m/s for jaywalk, "
                                      f"got {self.speed:g}")


@dataclass(frozen=True, slots=True)
class ScriptedEvent:
    when: Trigger
    do: Action


@dataclass(frozen=True, slots=True)
class Actor:
    """A scripted vehicle, a vehicle parked on its lane (``parked``: it blocks the lane), a cyclist riding
    on the carriageway (``bicycle``: a vehicle of vClass bicycle), or a pedestrian walking ``route`` (edges with
    sidewalks) from ``depart``. A pedestrian with a ``jaywalk`` event stands at ``position`` on its sidewalk until
    the event fires. ``type``: a vehicle type, by default ``car`` (``bicycle`` for a cyclist); none for pedestrians."""

    id: str
    kind: Literal["vehicle", "parked", "bicycle", "pedestrian"]
    route: tuple[str, ...]
    position: float = 0.0
    lane: int = 0
    speed: float = 0.0
    depart: float = 0.0
    type: str | None = None
    events: tuple[ScriptedEvent, ...] = ()

    def __post_init__(self) -> None:
        _check_sumo_id("id", self.id)
        if self.id == EGO_ID:
            raise FieldError("id", f"expected an id other than {EGO_ID!r} (the ego's), got {self.id!r}")
        _check_ids("route", self.route)
        _check_range(self, "position", 0.0, unit="m")
        _check_range(self, "lane", 0)
        _check_range(self, "speed", 0.0, unit="m/s")
        _check_range(self, "depart", 0.0, unit="s")
        if self.kind == "pedestrian" and self.type is not None:
            raise FieldError("type", f"expected no type for a pedestrian (SUMO's default person), got {self.type!r}")
        if self.type is None and self.kind != "pedestrian":
            object.__setattr__(self, "type", BICYCLE_TYPE.id if self.kind == "bicycle" else "car")
        jaywalks = [k for k, e in enumerate(self.events) if e.do.kind == "jaywalk"]
        if self.kind == "pedestrian" and (len(jaywalks) != len(self.events) or len(jaywalks) > 1):
            raise FieldError("events", f"expected at most one event for a pedestrian, a jaywalk, got "
                                       f"{[e.do.kind for e in self.events]}")
        if self.kind != "pedestrian" and jaywalks:
            raise FieldError(f"events[{jaywalks[0]}].do.kind", f"expected a vehicle action (jaywalk is for pedestrians) "
                                                               f"for a {self.kind} actor, got 'jaywalk'")


@dataclass(frozen=True, slots=True)
class RouteDraw:
    """The ego's route drawn per seed on the compiled network: from an edge where traffic enters the
    network (no passenger edge leads into it) to one where it leaves, the shortest path between them,
    crossing ``junctions`` junctions (nodes joining three or more roads) with at least one left or
    right turn where ``turn``, and ``length`` metres long from the ego's start."""

    junctions: tuple[int, int] = (2, 8)
    length: tuple[float, float] = (150.0, 600.0)  # [m]
    turn: bool = True

    def __post_init__(self) -> None:
        low, high = self.junctions
        if not 1 <= low <= high:
            raise FieldError("junctions", f"expected [min, max] with 1 <= min <= max, got {list(self.junctions)}")
        low, high = self.length
        if not (0.0 < low <= high and math.isfinite(high)):
            raise FieldError("length", f"expected [min, max] metres with 0 < min <= max, got {list(self.length)}")


@dataclass(frozen=True, slots=True)
class Ego:
    route: tuple[str, ...] = ()  # edge ids through every junction the ego will cross
    position: float = 0.0  # [m] along the first edge (rear axle)
    lane: int = 0
    speed: float = 10.0
    goal: float | None = None  # [m] along the last edge; None = its end
    draw_route: RouteDraw | None = None  # instead of ``route``: drawn per seed (file networks)

    def __post_init__(self) -> None:
        if bool(self.route) == (self.draw_route is not None):
            raise FieldError("route", "expected exactly one of route (a list of edge ids) and draw_route, "
                             f"got {'both' if self.route else 'neither'}")
        if self.route:
            _check_ids("route", self.route)
        _check_range(self, "position", 0.0, unit="m")  # SUMO reads a negative departPos from the edge's end
        _check_range(self, "lane", 0)
        _check_range(self, "speed", 0.0, unit="m/s")
        _check_range(self, "goal", 0.0, unit="m")


@dataclass(frozen=True, slots=True)
class Parameter:
    """A value drawn per seed: ``uniform: [lo, hi]`` or ``choice: [a, b, ...]``."""

    uniform: tuple[float, float] | None = None
    choice: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        _require_exactly_one(self, ("uniform", "choice"))
        low, high = self.uniform or (0.0, 0.0)
        if not (low <= high and math.isfinite(high - low)):
            raise FieldError("uniform", f"expected [low, high] with low <= high (a finite range), got {list(self.uniform)}")
        if self.choice is not None and not self.choice:
            raise FieldError("choice", "expected a non-empty list of values, got []")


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

    def __post_init__(self) -> None:
        _check_range(self, "duration", 0.0, low_open=True, unit="s")
        _check_range(self, "replan_interval", 0.0, low_open=True, unit="s")
        _check_range(self, "seed", 0)

    def content_hash(self) -> str:
        """Hash of everything that defines the scenario (its compiled SUMO files and its runs)."""
        blob = json.dumps(asdict(self), sort_keys=True, default=str).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


#: A cyclist: 1.75 m x 0.65 m, 7 m/s top speed, gentle accelerations (SUMO's bicycle defaults are 1.6 x 0.65, 5.56 m/s).
BICYCLE_TYPE = VehicleType("bicycle", length=1.75, width=0.65, accel=1.2, decel=3.0, max_speed=7.0, sigma=0.2, min_gap=1.0,
                           vclass="bicycle")
#: Types every spec may name; a routes file declares ``car`` always and the others where used.
DEFAULT_TYPES = (VehicleType("car"), BICYCLE_TYPE)


_OPERATORS = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul, ast.Div: operator.truediv}


def _evaluate(text: str, params: dict[str, float], source: str, path: str) -> float:
    """``$name`` or an arithmetic expression of parameters and numbers, e.g. ``$gap + 50``."""

    def walk(node):
        if isinstance(node, ast.Expression):
            return walk(node.body)
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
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
        raise SpecError(f"{source}: {path}: expected $parameter arithmetic (+ - * /), got {show_value(text)}")

    try:
        tree = ast.parse(text.replace("$", ""), mode="eval")
    except (SyntaxError, ValueError, RecursionError, MemoryError):  # ValueError: NUL characters
        raise SpecError(f"{source}: {path}: expected $parameter arithmetic (+ - * /), got {show_value(text)}") from None
    try:
        result = walk(tree)
    except ArithmeticError as e:  # division by zero, an integer beyond float range
        raise SpecError(f"{source}: {path}: cannot evaluate {show_value(text)} ({e})") from None
    except RecursionError:
        raise SpecError(f"{source}: {path}: expected a shorter $parameter expression, got {show_value(text)}") from None
    return round(result, 6) if isinstance(result, float) else result



def _substitute(value, params: dict[str, float], source: str, path: str = ""):
    if isinstance(value, str) and "$" in value:
        return _evaluate(value, params, source, path)
    if isinstance(value, dict):
        return {k: _substitute(v, params, source, field_path(path, k)) for k, v in value.items()}
    if isinstance(value, list):
        return [_substitute(v, params, source, f"{path}[{i}]") for i, v in enumerate(value)]
    return value


def seeded_rng(name: str, seed: int) -> np.random.Generator:
    """A generator keyed by ``name`` and ``seed``: the same draws for the same pair in any process (no ``hash()``)."""
    return np.random.default_rng([int(hashlib.sha256(name.encode()).hexdigest()[:8], 16), seed])


def sample_parameters(parameters: dict[str, Parameter], family: str, seed: int) -> dict[str, float]:
    """Deterministic draws: the same (family, seed) always gives the same values, in any process."""
    rng = seeded_rng(family, seed)
    out = {}
    for name in sorted(parameters):
        p = parameters[name]
        if p.uniform is not None:
            out[name] = round(float(rng.uniform(*p.uniform)), 3)
        else:
            out[name] = p.choice[int(rng.integers(len(p.choice)))]
    return out


def load_spec(path: str | Path, seed: int = 0) -> ScenarioSpec:
    """Read a family file and instantiate it for ``seed``; any bad value raises :class:`SpecError`."""
    path = Path(path)
    source = str(path)
    raw = read_yaml_mapping(path)
    _check_family_name(raw, path)
    if "seed" in raw:
        raise SpecError(f"{source}: seed: unknown key 'seed'; the seed comes from the scenario id (FAMILY-SEED)")
    params = parse(dict[str, Parameter], raw.get("parameters", {}), source, "parameters")
    values = sample_parameters(params, path.stem, seed)
    resolved = _substitute({k: v for k, v in raw.items() if k != "parameters"}, values, source)
    resolved["parameters"] = raw.get("parameters", {})
    resolved["seed"] = seed
    spec = parse(ScenarioSpec, resolved, source)
    _check_references(spec, source)
    if spec.network.file is not None and not (path.parent / spec.network.file).is_file():
        raise SpecError(f"{source}: network.file: no such file {spec.network.file!r} (relative to {path.parent})")
    if spec.ego.draw_route is not None and spec.network.file is None:
        raise SpecError(f"{source}: ego.draw_route: expected a file network (network.file); plain and grid networks "
                        "name the ego's route (ego.route)")
    return spec


def _check_family_name(raw: dict, path: Path) -> None:
    """``family:`` must be the file's name, and a name that can stand in a scenario id."""
    if not FAMILY_NAME.match(path.stem):
        expected = "a file name of letters, digits and _ (ids read FAMILY-SEED)"
        raise SpecError(f"{path}: family: expected {expected}, got {path.stem!r}")
    if "family" in raw and raw["family"] != path.stem:
        raise SpecError(f"{path}: family: expected {path.stem!r} (the file's name), got {show_value(raw['family'])}")


def _check_references(spec: ScenarioSpec, source: str) -> None:
    """What no single record can check: ids unique and referred to, and traffic lights the network can honour."""
    _check_unique([t.id for t in spec.vehicle_types], "vehicle_types", "id", source)
    _check_unique([a.id for a in spec.actors], "actors", "id", source)
    _check_unique([f.id for f in spec.background.flows], "background.flows", "id", source)
    _check_unique([t.junction for t in spec.traffic_lights], "traffic_lights", "junction", source)
    types = {t.id for t in spec.vehicle_types} | {t.id for t in DEFAULT_TYPES}
    typed = [(f"actors[{i}].type", a.type) for i, a in enumerate(spec.actors) if a.kind != "pedestrian"]
    typed += [(f"background.flows[{i}].type", f.type) for i, f in enumerate(spec.background.flows)]
    if spec.background.random_trips is not None:
        typed.append(("background.random_trips.type", spec.background.random_trips.type))
    for where, name in typed:
        if name not in types:
            raise SpecError(f"{source}: {where}: expected one of the vehicle types {sorted(types)}, got {name!r}")
    classes = {t.id: t.vclass for t in DEFAULT_TYPES} | {t.id: t.vclass for t in spec.vehicle_types}
    for i, a in enumerate(spec.actors):
        if a.kind == "bicycle" and classes[a.type] != "bicycle":
            cycles = sorted(k for k, v in classes.items() if v == "bicycle")
            raise SpecError(f"{source}: actors[{i}].type: expected a vehicle type of vclass bicycle for a bicycle actor "
                            f"({', '.join(cycles)}), got {a.type!r} (vclass {classes[a.type]})")
    if spec.network.grid is not None and spec.traffic_lights and not spec.network.grid.traffic_lights:
        raise SpecError(f"{source}: traffic_lights: expected none, as the grid has no traffic lights to programme "
                        "(network.grid.traffic_lights: false)")
    if spec.network.plain is not None:
        _check_plain_references(spec, spec.network.plain, source)


def _check_unique(ids: list[str], where: str, field: str, source: str) -> None:
    seen: set[str] = set()
    for i, value in enumerate(ids):
        if value in seen:
            raise SpecError(f"{source}: {where}[{i}].{field}: expected a unique {field}, got {value!r} a second time")
        seen.add(value)


def _check_plain_references(spec: ScenarioSpec, plain: PlainNetwork, source: str) -> None:
    _check_unique([n.id for n in plain.nodes], "network.plain.nodes", "id", source)
    _check_unique([e.id for e in plain.edges], "network.plain.edges", "id", source)
    edges = {e.id for e in plain.edges}
    nodes = {n.id: n for n in plain.nodes}
    for i, e in enumerate(plain.edges):
        for end in ("from_", "to"):
            if getattr(e, end) not in nodes:
                where = f"network.plain.edges[{i}].{end.rstrip('_')}"
                raise SpecError(f"{source}: {where}: expected a node id, got {getattr(e, end)!r}")
    for i, c in enumerate(plain.connections):
        for end in ("from_", "to"):
            if getattr(c, end) not in edges:
                raise SpecError(
                    f"{source}: network.plain.connections[{i}].{end.rstrip('_')}: expected an edge id, got {getattr(c, end)!r}"
                )
    for i, crossing in enumerate(plain.crossings if isinstance(plain.crossings, tuple) else ()):
        where = f"{source}: network.plain.crossings[{i}]"
        if crossing.node not in nodes:
            raise SpecError(f"{where}.node: expected a node id, got {crossing.node!r}")
        touching = {e.id: e for e in plain.edges if crossing.node in (e.from_, e.to)}
        for k, edge in enumerate(crossing.edges):
            if edge not in touching:
                raise SpecError(f"{where}.edges[{k}]: expected an edge of node {crossing.node!r} "
                                f"({', '.join(sorted(touching)) or 'it has none'}), got {edge!r}")
        if not any(touching[edge].sidewalk > 0 for edge in crossing.edges):
            raise SpecError(f"{where}.edges: expected an edge with a sidewalk among {list(crossing.edges)} "
                            "(a crossing joins sidewalks), got none")
    for i, tl in enumerate(spec.traffic_lights):
        node = nodes.get(tl.junction)
        if node is None or node.type != "traffic_light":
            lights = sorted(n.id for n in plain.nodes if n.type == "traffic_light")
            raise SpecError(f"{source}: traffic_lights[{i}].junction: expected a node of type traffic_light "
                            f"({', '.join(lights) or 'none in this network'}), got {tl.junction!r}")
    routes = [("ego.route", spec.ego.route)] + [(f"actors[{i}].route", a.route) for i, a in enumerate(spec.actors)]
    routes += [(f"background.flows[{i}].route", f.route) for i, f in enumerate(spec.background.flows)]
    for where, route in routes:
        for k, edge in enumerate(route):
            if edge not in edges:
                raise SpecError(f"{source}: {where}[{k}]: expected an edge id of the network, got {edge!r}")
