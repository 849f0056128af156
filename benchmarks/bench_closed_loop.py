"""Closed-loop speed: SUMO's step cost, what the loop and its scoring add to it, and PDM-Closed's plan cost.

Run: ``python benchmarks/bench_closed_loop.py [--scenarios N] [--period S] [--passes K]``. Two traffic settings:
the test suite's first N scenarios (one per family by default: its own light traffic) and a real network, SUMO's
DRT map (``tools/game/DRT/osm.net.xml``, 2.6 x 3.3 km, 21 traffic lights) filled by randomTrips to about 100
vehicles. For each: SUMO ms per step, the snapshot (recording agents and lights), the observation and the scoring
(the run's metrics and every plan's NAVSIM score with its PDM-Closed references), the ratio (snapshot + scoring) /
SUMO step and the real-time factor with scoring, each also without the plans' PDM-Closed references (``simbench run
--no-plan-references``), the factor also counting each run's start-up (loading the network and SUMO's warm-up, 300 s
simulated on DRT); the DRT run is made K times (3) from a cold start and each part's least cost is reported, as
another process on the host only ever slows a part down. PDM-Closed's plan cost is timed on the runs' own
observations, against the numpy leader search it replaced (benchmarks/legacy_pdm_closed.py), and the runs' plans
scored in batches against one at a time (benchmarks/legacy_episode_scoring.py), in the same run: machines here are
shared and noisy, so the ratios are what to read.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, os.path.dirname(__file__))

import libsumo  # noqa: E402
import numpy as np  # noqa: E402
import sumolib  # noqa: E402
from legacy_episode_scoring import score_plans_one_at_a_time  # noqa: E402
from legacy_pdm_closed import legacy_proposals  # noqa: E402

import policies.pdm_closed as pdm_closed  # noqa: E402
import simbench.scene.polygon_index as polygon_index  # noqa: E402
from policies.pdm_closed import PDMClosed  # noqa: E402
from policies.pdm_closed.proposals import clear_route_caches  # noqa: E402
from simbench.policy import make_policy  # noqa: E402
from simbench.scene.index import SceneIndex  # noqa: E402
from simbench.scene.observation import observation_from_scene  # noqa: E402
from simbench.sim import episode as episode_module  # noqa: E402
from simbench.sim.episode import run_episode  # noqa: E402
from simbench.sim.episode_scoring import episode_metrics, scene_at, score_episode, score_episode_plans  # noqa: E402
from simbench.sim.scenario import Background, Ego, GridNetwork, NetworkSpec, RandomTrips, ScenarioSpec  # noqa: E402
from simbench.sim.suites import load_scenario, load_suite  # noqa: E402
from simbench.sim.sumo_build import build, sumo_home  # noqa: E402
from simbench.sim.sumo_world import SumoWorld  # noqa: E402
from simbench.tracking import Tracker  # noqa: E402

DRT = sumo_home() / "tools" / "game" / "DRT" / "osm.net.xml"


class Timers:
    """Cumulative wall time of wrapped functions, by label."""

    def __init__(self):
        self.total = defaultdict(float)

    def wrap(self, label, fn):
        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.total[label] += time.perf_counter() - t0

        return timed


def step_cost(period: float, cache: Path) -> tuple[float, float]:
    """Mean vehicles and ms per SUMO step on a 5x5 grid with a trip every ``period`` seconds (after warm-up)."""
    spec = ScenarioSpec(
        family="bench_grid", description="", tests="", duration=60.0,
        network=NetworkSpec(grid=GridNetwork(number=5, length=150.0, lanes=2, traffic_lights=True)),
        ego=Ego(route=("A0A1",), position=20.0, speed=5.0),
        background=Background(random_trips=RandomTrips(period=period, end=400.0, fringe_factor=1.0, min_distance=200.0)),
    )
    built = build(spec, Path(tempfile.gettempdir()), cache)
    with SumoWorld(built, expert=True) as world:
        sumo = world.sumo
        for _ in range(1200):  # 120 s warm-up
            sumo.simulationStep()
        t0, counts = time.perf_counter(), []
        for _ in range(300):
            sumo.simulationStep()
            counts.append(sumo.vehicle.getIDCount())
        return sum(counts) / len(counts), (time.perf_counter() - t0) / 300 * 1e3


def drt_spec(period: float, duration: float) -> ScenarioSpec:
    """The ego across SUMO's DRT network (a fringe-to-fringe shortest path of passenger edges), among random trips."""
    net = sumolib.net.readNet(str(DRT))
    sources = sorted((e for e in net.getEdges() if e.is_fringe() and e.allows("passenger") and not e.getIncoming()),
                     key=lambda e: e.getID())
    sinks = sorted((e for e in net.getEdges() if e.is_fringe() and e.allows("passenger") and not e.getOutgoing()),
                   key=lambda e: e.getID())
    routes = [net.getShortestPath(a, b, vClass="passenger") for a in sources for b in sinks]
    path, _ = max((r for r in routes if r[0]), key=lambda r: r[1])  # the longest of them: the ego never runs out of route
    lane = next(k for k, lane in enumerate(path[0].getLanes()) if lane.allows("passenger"))
    return ScenarioSpec(
        family="bench_drt", description="", tests="", duration=duration, seed=7,
        network=NetworkSpec(file=DRT.name),
        ego=Ego(route=tuple(e.getID() for e in path), position=5.0, speed=8.0, lane=lane),
        background=Background(random_trips=RandomTrips(period=period, end=duration + 400.0), warmup=300.0),
    )


def instrument(timers: Timers) -> None:
    """Wrap the loop's parts (SUMO step, snapshot, observation, tracker) so that their time adds up in ``timers``."""
    world = episode_module.SumoWorld
    libsumo.simulationStep = timers.wrap("simulation", libsumo.simulationStep)  # SUMO's own step, within world.step
    enter = world.__enter__

    def entered(self):  # SUMO's steps while the world starts (the warm-up) are not the loop's steps
        before, t0 = timers.total["simulation"], time.perf_counter()
        out = enter(self)
        timers.total["warm-up"] += timers.total["simulation"] - before
        timers.total["simulation"] = before
        timers.total["start"] += time.perf_counter() - t0  # loading the network and the warm-up, once per run
        return out

    world.__enter__ = entered
    world.step = timers.wrap("step", world.step)
    world._record = timers.wrap("snapshot", world._record)
    episode_module.observe = timers.wrap("observation", episode_module.observe)
    Tracker.simulate_plan = timers.wrap("tracker", Tracker.simulate_plan)


def closed_loop(label: str, scenarios: list, timers: Timers, cache: Path, passes: int = 1) -> list:
    """Run and score each ``(spec, folder)`` with constant_velocity, ``passes`` times, each pass starting as a process
    does (no triangulations or route paths kept); print each part's per-step cost, the least over the passes (the host
    is shared: another process slows a pass, never speeds it up); return the last pass's logs."""
    policy = make_policy("constant_velocity")
    best: dict[str, float] = {}
    for _ in range(passes):
        polygon_index._ring_faces.cache_clear()
        clear_route_caches()
        timers.total.clear()
        simulated = wall_episodes = wall_scoring = wall_unreferenced = 0.0
        vehicles, logs = [], []
        for spec, folder in scenarios:
            built = build(spec, folder, cache)
            t0 = time.perf_counter()
            log = run_episode(built, policy)
            t1 = time.perf_counter()
            score_episode(log, reference_progress=100.0)
            t2 = time.perf_counter()
            score_episode(log, reference_progress=100.0, plan_references=False)  # simbench run --no-plan-references
            wall_scoring += t2 - t1
            wall_unreferenced += time.perf_counter() - t2
            simulated, wall_episodes = simulated + log.duration, wall_episodes + t1 - t0
            vehicles.append(log.agents.valid.sum(axis=1).mean())
            logs.append(log)
        steps = simulated / 0.1
        snapshot, sumo = timers.total["snapshot"], timers.total["simulation"]
        sample = {  # [ms] per step
            "sumo": sumo, "snapshot": snapshot, "observation": timers.total["observation"], "scoring": wall_scoring,
            "unreferenced": wall_unreferenced,
            "world": timers.total["step"] - snapshot - sumo,  # step() includes the recording and SUMO's own step
            "loop": wall_episodes - timers.total["start"], "start": timers.total["start"],
        }
        sample = {k: v / steps * 1e3 for k, v in sample.items()}
        best = {k: min(v, best.get(k, np.inf)) for k, v in sample.items()}
    print(f"\n{label}: {len(logs)} runs, {simulated:.0f} s simulated, {sum(vehicles) / len(vehicles):.0f} agents on average"
          f" (per step, the least of {passes} pass{'es' if passes > 1 else ''})")
    print(f"  per step: SUMO simulationStep {best['sumo']:.3f} ms, the world's own work (moveToXY, shadow, events) "
          f"{best['world']:.3f} ms, snapshot {best['snapshot']:.3f} ms, observation {best['observation']:.3f} ms, "
          f"scoring {best['scoring']:.3f} ms")
    print(f"  (snapshot + scoring) / SUMO step = {(best['snapshot'] + best['scoring']) / best['sumo']:.2f}; without the plans' "
          f"PDM-Closed references (--no-plan-references: scoring {best['unreferenced']:.3f} ms) "
          f"{(best['snapshot'] + best['unreferenced']) / best['sumo']:.2f}")
    loop, scored, started = best["loop"], best["loop"] + best["scoring"], best["loop"] + best["scoring"] + best["start"]
    print(f"  real-time factor {100.0 / loop:.0f}x without scoring, {100.0 / scored:.0f}x with scoring "  # 100 ms a step
          f"({100.0 / (loop + best['unreferenced']):.0f}x without the references); {100.0 / started:.0f}x counting each "
          f"run's start-up (loading the network, SUMO's warm-up: {best['start'] * steps / len(logs) / 1e3:.2f} s a run)")
    return logs


def pdm_plan_cost(logs: list, limit: int = 40, repeat: int = 3) -> tuple[float, float]:
    """PDM-Closed's ms per plan on up to ``limit`` observations of ``logs`` (replans in order): now and with the legacy
    proposals and no map cache, each the best of ``repeat`` passes that start as a run does (a new planner, no route
    paths kept from before); the plans must agree bit for bit."""
    observations = [observation_from_scene(scene_at(log, p.step)) for log in logs for p in log.plans][:limit]
    make_policy("pdm_closed").plan(observations[0])  # compile

    def one_pass() -> tuple[float, list]:
        clear_route_caches()
        planner = make_policy("pdm_closed")
        t0 = time.perf_counter()
        plans = [planner.plan(o).poses for o in observations]
        return (time.perf_counter() - t0) / len(observations), plans

    t_now, now = min(one_pass() for _ in range(repeat))
    saved = pdm_closed.proposals, pdm_closed.MapIndexCache.index
    pdm_closed.proposals = legacy_proposals
    pdm_closed.MapIndexCache.index = lambda self, scene: SceneIndex.build(scene)
    try:
        t_before, before = min(one_pass() for _ in range(repeat))
    finally:
        pdm_closed.proposals, pdm_closed.MapIndexCache.index = saved
    if any((a != b).any() for a, b in zip(now, before)):
        raise AssertionError("PDM-Closed's plans differ from the legacy proposals'")
    return t_now * 1e3, t_before * 1e3


def plan_scoring_cost(logs: list, repeat: int = 3) -> tuple[float, float]:
    """ms per plan of scoring ``logs``' plans (both presets, PDM-Closed references): batched, and one at a time as
    before (benchmarks/legacy_episode_scoring.py), each the best of ``repeat`` passes; the scores must agree bit for
    bit. The episode's own index is built once, outside the timing, as score_episode builds it for its metrics."""
    indexes = [episode_metrics(log).index for log in logs]
    plans = sum(len(log.plans) for log in logs)

    def timed(score) -> tuple[float, list]:
        t0 = time.perf_counter()
        out = [score(log, index) for log, index in zip(logs, indexes)]
        return (time.perf_counter() - t0) / plans * 1e3, out

    batched = min((timed(lambda log, index: score_episode_plans(log, same_map=index)) for _ in range(repeat)),
                  key=lambda r: r[0])
    alone = min((timed(lambda log, index: score_plans_one_at_a_time(log, index, PDMClosed())) for _ in range(repeat)),
                key=lambda r: r[0])
    for a, b in zip(batched[1], alone[1]):
        if any(a[k].tobytes() != b[k].tobytes() for k in a):
            raise AssertionError("the batched plan scores differ from the plans scored one at a time")
    return batched[0], alone[0]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--scenarios", type=int, default=12, help="first N test scenarios (0: all; 12: a family each)")
    parser.add_argument("--period", type=float, default=1.2, help="[s] between random trips on the DRT network (~100 vehicles)")
    parser.add_argument("--duration", type=float, default=40.0, help="[s] of the DRT run")
    parser.add_argument("--passes", type=int, default=3, help="DRT runs, each part's least cost reported")
    args = parser.parse_args()
    cache = Path(tempfile.mkdtemp(prefix="simbench-bench-"))

    print("SUMO step cost (libsumo, 0.1 s steps, 5x5 grid, 2 lanes, traffic lights):")
    for period in (2.0, 0.5, 0.22):  # about 50, 200 and 500 vehicles
        vehicles, ms = step_cost(period, cache)
        print(f"  {vehicles:6.0f} vehicles: {ms:6.2f} ms/step ({ms / max(vehicles, 1) * 1e3:.1f} us per vehicle)")

    timers = Timers()
    instrument(timers)
    ids = load_suite("test").scenario_ids
    ids = ids[: args.scenarios] if args.scenarios else ids
    suite = closed_loop(f"test suite, constant_velocity ({len(ids)} scenarios)", [load_scenario(i) for i in ids], timers, cache)
    drt = closed_loop(f"DRT network (randomTrips every {args.period:g} s), constant_velocity",
                      [(drt_spec(args.period, args.duration), DRT.parent)], timers, cache, passes=args.passes)
    print("\nPDM-Closed plan (15 proposals scored, from the runs' observations; best of 3 passes, each as a run starts),"
          " now vs the numpy leader search:")
    for label, logs in (("test suite", suite), ("DRT network", drt)):
        now, before = pdm_plan_cost(logs)
        print(f"  {label:12} {now:6.2f} ms/plan (before: {before:6.2f} ms, {before / now:.1f}x faster; plans identical)")
    print("\nScoring an episode's plans (both presets, each against PDM-Closed from its observation; best of 3),"
          " batched vs one plan at a time:")
    for label, logs in (("test suite", suite), ("DRT network", drt)):
        batched, alone = plan_scoring_cost(logs)
        print(f"  {label:12} {batched:6.2f} ms/plan (one at a time: {alone:6.2f} ms, {alone / batched:.2f}x faster; "
              "scores identical)")


if __name__ == "__main__":
    main()
