"""Compiling a ScenarioSpec into SUMO files (net, routes, config), cached by content hash.

The built folder holds ``net.net.xml``, ``routes.rou.xml`` and ``scenario.sumocfg`` and opens as it
is in SUMO's own tools (``sumo-gui -c scenario.sumocfg``, ``netedit net.net.xml``); there the ego is an
ordinary SUMO vehicle, i.e. the ``expert`` policy.

The spec's ``traffic_lights`` become static programmes with programID ``simbench`` in ``net.net.xml``
for every network kind: netconvert reads them with the plain network, and for a grid or file network a
second netconvert pass adds them to the net, after the net's own programmes, so that SUMO runs them
(it runs a traffic light's last loaded programme).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path
from xml.sax.saxutils import quoteattr

import sumo  # the eclipse-sumo wheel; importing it also sets SUMO_HOME for the tools
import sumolib

from simbench.sim.route_draw import draw_route, lanes_through, route_rng
from simbench.sim.scenario import DEFAULT_TYPES, EGO_ID, ScenarioSpec, VehicleType
from simbench.states import PACIFICA, STEP

BUILD_VERSION = 16  # bump when the generated files or the maps made from them change (16: gradual route lane changes;
# 15: swept-path areas on curved lanes; 14: routes pass no node twice)
TLS_PROGRAM = "simbench"  # programID of the spec's traffic-light programmes
EGO_TYPE = "simbench_ego"
EGO_ACCEL = 1.5  # [m/s^2] the ego type's IDM acceleration
EGO_MAX_SPEED = 40.0  # [m/s] the ego type's own cap (the expert's is lowered ahead of curves: sim/expert_speed.py)
#: Options shared by libsumo runs and the generated .sumocfg (SUMO's sumo options: https://sumo.dlr.de/docs/sumo.html).
SUMO_OPTIONS = {
    "step-length": str(STEP),  # SUMO steps at the agent frame rate
    "collision.action": "warn",
    "collision.check-junctions": "true",
    "collision.mingap-factor": "0",
    "time-to-teleport": "-1",
    # Lane changes move a vehicle sideways over 3 s (SUMO's continuous lane-change model) instead of in one
    # step; a scripted cut_in sets its own duration through the vehicle's maxSpeedLat (sumo_world.SumoWorld._act).
    # Not the sublane model (--lateral-resolution): that swaps in another lane-change model (SL2015) for all
    # traffic, and SUMO still does not register a moveToXY ego on a second lane, so the shadow stays needed.
    "lanechange.duration": "3.0",
    "no-step-log": "true",
    "no-warnings": "true",
}


DRAWN_ROUTE_FILE = "ego_route.json"  # the ego route drawn at build time (ego.draw_route)
#: netconvert options for OpenStreetMap, as SUMO's osmWebWizard imports a map: roads only, traffic
#: lights where OSM tags signals (joined per junction), clusters of OSM nodes joined into one junction.
OSM_IMPORT = (
    "--keep-edges.by-vclass", "passenger", "--geometry.remove", "true",
    "--ramps.guess", "true", "--roundabouts.guess", "true", "--junctions.join", "true",
    "--tls.guess-signals", "true", "--tls.discard-simple", "true", "--tls.join", "true",
)


#: netconvert's lanes through junctions, for every network kind (a file network gets a netconvert pass of its own):
#: 20 intermediate points (SUMO: 5), and a speed limit for an average lateral acceleration of 3 m/s^2 (SUMO: 5.5).
#: SUMO moves a vehicle along the polyline and takes its angle from the chord between its front and back: on a 5-point
#: left turn the segments (~9 m) are longer than a car, so the heading holds still, then turns at ~1 rad/s for 0.5 s
#: at each vertex, and the expert failed comfort in an ordinary protected left turn. At 5.5 m/s^2 SUMO's driver takes
#: a 4 m corner at 6 m/s (1.5 rad/s); people keep to ~3 m/s^2 in town.
JUNCTION_LANES = ("--junctions.internal-link-detail", "20", "--junctions.limit-turn-speed", "3.0")


def default_cache_dir() -> Path:
    """``$SIMBENCH_CACHE`` or ``~/.cache/simbench``."""
    return Path(os.environ.get("SIMBENCH_CACHE", Path.home() / ".cache" / "simbench"))


@dataclass(frozen=True, slots=True)
class BuiltScenario:
    spec: ScenarioSpec
    folder: Path

    @property
    def net_file(self) -> Path:
        return self.folder / "net.net.xml"

    @property
    def route_file(self) -> Path:
        return self.folder / "routes.rou.xml"

    @property
    def config_file(self) -> Path:
        return self.folder / "scenario.sumocfg"


def sumo_home() -> Path:
    return Path(sumo.SUMO_HOME)


def sumo_version() -> str:
    return getattr(sumolib, "__version__", "unknown")


def build(spec: ScenarioSpec, spec_dir: Path, cache_dir: Path | None = None) -> BuiltScenario:
    """The built scenario for ``spec``, compiling it (netconvert, randomTrips) unless cached."""
    cache_dir = cache_dir or default_cache_dir()
    key = f"{spec.scenario_id}-{spec.content_hash()}-v{BUILD_VERSION}-{sumo_version()}"
    folder = cache_dir / "built" / key
    if (folder / "scenario.sumocfg").exists():
        return BuiltScenario(_with_drawn_route(spec, folder), folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix=f".{key}."))
    try:
        _write_network(spec, spec_dir, tmp)
        if spec.ego.draw_route is not None:
            net = sumolib.net.readNet(str(tmp / "net.net.xml"), withInternal=True)
            route = draw_route(net, spec.ego.draw_route, route_rng(spec.family, spec.seed), spec.ego.position)
            lane = _start_lane(net, route, spec.ego.lane)
            (tmp / DRAWN_ROUTE_FILE).write_text(json.dumps({"route": list(route), "lane": lane}) + "\n")
        _write_routes(_with_drawn_route(spec, tmp), tmp)
        _write_config(tmp)
        try:
            tmp.rename(folder)
        except OSError:  # another process built it first
            shutil.rmtree(tmp, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return BuiltScenario(_with_drawn_route(spec, folder), folder)


def _start_lane(net, route: tuple[str, ...], wanted: int) -> int:
    """The lane of the route's first edge to start on: a car lane (lane 0 may be a sidewalk) from which the route is
    driven without a lane change where there is one (else one that reaches the second edge); ``wanted`` or the next up."""
    lanes = sorted(lanes_through(net, route, lambda ln: ln.allows("passenger"))[0])
    return min((k for k in lanes if k >= wanted), default=lanes[-1])


def _with_drawn_route(spec: ScenarioSpec, folder: Path) -> ScenarioSpec:
    """``spec`` with the ego route drawn at build time (``ego.draw_route``) written in as ``ego.route``."""
    if spec.ego.draw_route is None:
        return spec
    drawn = json.loads((folder / DRAWN_ROUTE_FILE).read_text())
    return replace(spec, ego=replace(spec.ego, route=tuple(drawn["route"]), lane=drawn["lane"], draw_route=None))


def _run(cmd: list[str], what: str) -> None:
    env = dict(os.environ, SUMO_HOME=str(sumo_home()))
    result = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if result.returncode != 0:
        raise RuntimeError(f"{what} failed ({' '.join(cmd[:2])} ...):\n{result.stderr.strip()[-2000:]}")


def _write_network(spec: ScenarioSpec, spec_dir: Path, out: Path) -> None:
    bin_dir = sumo_home() / "bin"
    net = out / "net.net.xml"
    common = ["--offset.disable-normalization", "true", "--no-turnarounds", "true", *JUNCTION_LANES, "-o", str(net)]
    n = spec.network
    if n.plain is not None:
        nodes = "".join(f'  <node id={quoteattr(x.id)} x="{x.x}" y="{x.y}" type="{x.type}"/>\n' for x in n.plain.nodes)
        (out / "plain.nod.xml").write_text(f"<nodes>\n{nodes}</nodes>\n")
        edges = ""
        for e in n.plain.edges:
            shape = f' shape="{" ".join(f"{x},{y}" for x, y in e.shape)}"' if e.shape else ""
            sidewalk = f' sidewalkWidth="{e.sidewalk}"' if e.sidewalk > 0 else ""
            edges += (f'  <edge id={quoteattr(e.id)} from={quoteattr(e.from_)} to={quoteattr(e.to)} numLanes="{e.lanes}" '
                      f'speed="{e.speed}" width="{e.width}" priority="{e.priority}"{shape}{sidewalk}/>\n')
        (out / "plain.edg.xml").write_text(f"<edges>\n{edges}</edges>\n")
        cons = ""
        for c in n.plain.connections:
            lanes = f' fromLane="{c.from_lane}" toLane="{c.to_lane}"' if c.from_lane >= 0 else ""
            cons += f"  <connection from={quoteattr(c.from_)} to={quoteattr(c.to)}{lanes}/>\n"
        for x in n.plain.crossings if isinstance(n.plain.crossings, tuple) else ():  # a zebra: priority="true"
            cons += (f'  <crossing node={quoteattr(x.node)} edges={quoteattr(" ".join(x.edges))} '
                     f'priority="{str(x.priority).lower()}" width="{x.width}"/>\n')
        (out / "plain.con.xml").write_text(f"<connections>\n{cons}</connections>\n")
        cmd = [str(bin_dir / "netconvert"), "-n", str(out / "plain.nod.xml"), "-e", str(out / "plain.edg.xml"),
               "-x", str(out / "plain.con.xml")]
        if n.plain.crossings is True:
            cmd += ["--crossings.guess", "true"]
        cmd += ["--default.junctions.radius", str(n.plain.junction_radius)]
        if spec.traffic_lights:
            _write_tls(spec, out)
            cmd += ["--tllogic-files", str(out / "tls.tll.xml")]
        _run(cmd + common, "netconvert")
        _check_traffic_lights(spec, net)  # netconvert has read the programmes with the nodes and edges
    elif n.grid is not None:
        g = n.grid
        cmd = [str(bin_dir / "netgenerate"), "--grid", "--grid.number", str(g.number), "--grid.length", str(g.length),
               "-L", str(g.lanes), "--default.speed", str(g.speed), "--default.junctions.radius", str(g.junction_radius),
               "--no-turnarounds", "true", *JUNCTION_LANES,
               "-o", str(net)]
        if g.traffic_lights:
            cmd += ["--tls.guess", "true"]
        _run(cmd, "netgenerate")
    else:
        source = (spec_dir / n.file).resolve()
        if not source.exists():
            raise FileNotFoundError(f"network.file: {source} does not exist")
        if source.name.endswith((".net.xml", ".net.xml.gz")):  # netconvert reads both; it rebuilds the junction lanes
            _run([str(bin_dir / "netconvert"), "-s", str(source), "--offset.disable-normalization", "true",
                  *JUNCTION_LANES, "-o", str(net)], "netconvert (SUMO network)")
        elif source.suffix == ".osm":
            _run([str(bin_dir / "netconvert"), "--osm-files", str(source), *OSM_IMPORT] + common, "netconvert (OpenStreetMap)")
        elif source.suffix == ".xodr":
            _run([str(bin_dir / "netconvert"), "--opendrive-files", str(source)] + common, "netconvert (OpenDRIVE)")
        else:
            raise ValueError(f"network.file: expected a .net.xml, .osm or .xodr file, got {source.name}")
    if spec.traffic_lights and n.plain is None:
        _add_traffic_lights(spec, out)


def _add_traffic_lights(spec: ScenarioSpec, out: Path) -> None:
    """Add the spec's programmes to a grid or file network (a second netconvert pass over ``net.net.xml``)."""
    net, base = out / "net.net.xml", out / "base.net.xml"
    net.rename(base)
    _check_traffic_lights(spec, base)  # netconvert's own errors name link indices, not the spec's fields
    _write_tls(spec, out)
    _run([str(sumo_home() / "bin" / "netconvert"), "-s", str(base), "--tllogic-files", str(out / "tls.tll.xml"),
          "--offset.disable-normalization", "true", *JUNCTION_LANES, "-o", str(net)], "netconvert (traffic lights)")
    base.unlink()


def _check_traffic_lights(spec: ScenarioSpec, net_file: Path) -> None:
    """Each programme names a traffic light of the net and has one state character per link it controls."""
    if not spec.traffic_lights:
        return
    net = sumolib.net.readNet(str(net_file), withPrograms=True, withPedestrianConnections=True)  # crossings are links too
    lights = {t.getID(): t for t in net.getTrafficLights()}
    for i, tl in enumerate(spec.traffic_lights):
        if tl.junction not in lights:
            raise ValueError(f"{spec.family}: traffic_lights[{i}].junction: expected a traffic light of the network "
                             f"({', '.join(sorted(lights)) or 'it has none'}), got {tl.junction!r}")
        links = max(lights[tl.junction].getLinks(), default=-1) + 1
        for k, phase in enumerate(tl.phases):
            if len(phase.state) != links:
                raise ValueError(f"{spec.family}: traffic_lights[{i}].phases[{k}].state: expected {links} link states "
                                 f"(one per link of {tl.junction!r}), got {len(phase.state)} ({phase.state!r})")


def _write_tls(spec: ScenarioSpec, out: Path) -> None:
    logics = ""
    for tl in spec.traffic_lights:
        phases = "".join(f'    <phase duration="{p.duration}" state="{p.state}"/>\n' for p in tl.phases)
        logics += f'  <tlLogic id={quoteattr(tl.junction)} type="static" programID="{TLS_PROGRAM}" offset="{tl.offset}">\n'
        logics += f"{phases}  </tlLogic>\n"
    (out / "tls.tll.xml").write_text(f"<tlLogics>\n{logics}</tlLogics>\n")


def _vtype_xml(t: VehicleType) -> str:
    return (
        f'  <vType id={quoteattr(t.id)} length="{t.length}" width="{t.width}" accel="{t.accel}" decel="{t.decel}" '
        f'maxSpeed="{t.max_speed}" sigma="{t.sigma}" tau="{t.tau}" minGap="{t.min_gap}" speedFactor="{t.speed_factor}" '
        f'vClass="{t.vclass}"/>\n'
    )


def _used_types(spec: ScenarioSpec) -> dict[str, VehicleType]:
    """The spec's vehicle types, ``car``, and the other default types its actors and flows name."""
    used = {a.type for a in spec.actors} | {f.type for f in spec.background.flows} | {"car"}
    if spec.background.random_trips is not None:
        used.add(spec.background.random_trips.type)
    return {t.id: t for t in DEFAULT_TYPES if t.id in used} | {t.id: t for t in spec.vehicle_types}


def _write_routes(spec: ScenarioSpec, out: Path) -> None:
    types = _used_types(spec)
    xml = ["<routes>\n"] + [_vtype_xml(t) for t in types.values()]
    # The expert ego drives with SUMO's IDM (smooth accelerations: a human-like history for HC) rather
    # than Krauss, whose bang-bang accelerations fail every jerk bound; speedFactor 1: at the speed limit, not
    # SUMO's default draw around it (which let the expert take 4 m corners too fast for comfort); accel 1.5 m/s^2, as
    # people pull away (at 2.0 the expert failed v2.2's 2.4 m/s^2 bound accelerating out of every turn, where the
    # box centre adds 1.46 m x yaw rate^2). Ahead of curves the world lowers its maxSpeed: sim/expert_speed.py.
    xml.append(
        f'  <vType id="{EGO_TYPE}" length="{PACIFICA.length}" width="{PACIFICA.width}" minGap="2.0" accel="{EGO_ACCEL}" '
        f'decel="3.5" emergencyDecel="9.0" tau="1.2" maxSpeed="{EGO_MAX_SPEED}" speedFactor="1" carFollowModel="IDM" '
        f'delta="4"/>\n'
    )
    flows = [f for f in spec.background.flows if f.rate > 0]  # rate 0: no flow (SUMO refuses a zero rate)
    for f in flows:
        xml.append(f'  <route id="route_{f.id}" edges="{" ".join(f.route)}"/>\n')
    departures = []  # (depart, xml) sorted: SUMO reads route files in departure order
    ego, warmup = spec.ego, spec.background.warmup  # the scenario's t = 0 is SUMO's t = warmup
    # SUMO refuses a departSpeed above what the speed limits of the lanes ahead allow it to brake for ("slow lane
    # ahead"); on a real network a drawn route may start so. The ego departs at its speed all the same and brakes.
    checks = ' insertionChecks="collision leaderGap followerGap junction stop arrivalSpeed pedestrian"' if warmup > 0 else ""
    departures.append(
        (
            warmup,
            f'  <vehicle id="{EGO_ID}" type="{EGO_TYPE}" depart="{warmup}" departLane="{ego.lane}" '
            f'departPos="{ego.position + PACIFICA.front:.3f}" departSpeed="{ego.speed}"{checks}>\n'
            f'    <route edges="{" ".join(ego.route)}"/>\n  </vehicle>\n',
        )
    )
    for a in spec.actors:
        if a.kind == "pedestrian":
            departures.append(
                (
                    a.depart + warmup,
                    f'  <person id={quoteattr(a.id)} depart="{a.depart + warmup}" departPos="{a.position}">\n'
                    f'    <walk edges="{" ".join(a.route)}"/>\n  </person>\n',
                )
            )
            continue
        front = a.position + types[a.type].length / 2  # actor positions are box centres
        stop = checks = ""
        if a.kind == "parked":
            stop = f'    <stop lane="{a.route[0]}_{a.lane}" endPos="{front:.3f}" duration="100000"/>\n'
            # A standing car stands where the scenario puts it: SUMO's insertion checks would refuse it inside a
            # follower's secure gap (stationary_lead-0037: 65.2 m ahead of an ego at 13.8 m/s failed to build).
            checks = ' insertionChecks="none"'
        departures.append(
            (
                a.depart + warmup,
                f'  <vehicle id={quoteattr(a.id)} type="{a.type}" depart="{a.depart + warmup}" departLane="{a.lane}" '
                f'departPos="{front:.3f}" departSpeed="{a.speed}"{checks}>\n'
                f'    <route edges="{" ".join(a.route)}"/>\n{stop}  </vehicle>\n',
            )
        )
    for f in flows:
        departures.append(
            (
                f.begin + warmup,
                f'  <flow id={quoteattr(f.id)} type="{f.type}" route="route_{f.id}" begin="{f.begin + warmup}" '
                f'end="{f.end + warmup}" '
                f'vehsPerHour="{f.rate}" departLane="{f.depart_lane}" departSpeed="{f.depart_speed}"/>\n',
            )
        )
    departures.sort(key=lambda d: d[0])
    xml += [x for _, x in departures]
    xml.append("</routes>\n")
    (out / "routes.rou.xml").write_text("".join(xml))
    if spec.background.random_trips is not None:
        _random_trips(spec, out)


def _random_trips(spec: ScenarioSpec, out: Path) -> None:
    rt = spec.background.random_trips
    types = {t.id: t for t in DEFAULT_TYPES} | {t.id: t for t in spec.vehicle_types}
    (out / "trip_types.add.xml").write_text(
        "<additional>\n" + _vtype_xml(types[rt.type]).replace(f'id="{rt.type}"', 'id="trip_type"') + "</additional>\n"
    )
    script = sumo_home() / "tools" / "randomTrips.py"
    _run(
        [
            sys.executable,
            str(script),
            "-n",
            str(out / "net.net.xml"),
            "-r",
            str(out / "trips.rou.xml"),
            "-o",
            str(out / "trips.trips.xml"),
            "--seed",
            str(spec.seed),
            *(("-p", str(rt.period)) if rt.period is not None else ("--insertion-density", str(rt.density))),
            "-e",
            str(rt.end),
            "--fringe-factor",
            str(rt.fringe_factor),
            "--min-distance",
            str(rt.min_distance),
            "--prefix",
            "bg",
            "--validate",
            "--trip-attributes",
            'type="trip_type"',
            "--additional-file",
            str(out / "trip_types.add.xml"),
        ],
        "randomTrips.py",
    )


def route_files(built: BuiltScenario) -> list[Path]:
    """The route files to load: the scenario's, then the random trips' (which carry their vehicle type)."""
    files = [built.route_file]
    if (built.folder / "trips.rou.xml").exists():
        files.append(built.folder / "trips.rou.xml")
    return files


def _write_config(out: Path) -> None:
    routes = ["routes.rou.xml"] + (["trips.rou.xml"] if (out / "trips.rou.xml").exists() else [])
    adds = ""
    options = "".join(f'    <{k} value="{v}"/>\n' for k, v in SUMO_OPTIONS.items() if k not in ("no-step-log", "no-warnings"))
    (out / "scenario.sumocfg").write_text(
        '<configuration>\n  <input>\n    <net-file value="net.net.xml"/>\n'
        f'    <route-files value="{",".join(routes)}"/>\n{adds}  </input>\n'
        f"  <processing>\n{options}  </processing>\n</configuration>\n"
    )
