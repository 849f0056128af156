"""Closed-loop speed: real-time factor, SUMO's step cost by vehicle count, and where the wall time goes.

Run: ``python benchmarks/bench_closed_loop.py [--scenarios N]``. Ratios are against SUMO's own step
cost measured in the same run (machines here are shared and noisy).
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

from simbench.policy import make_policy  # noqa: E402
from simbench.sim import episode as episode_module  # noqa: E402
from simbench.sim.episode import run_episode  # noqa: E402
from simbench.sim.episode_scoring import score_episode  # noqa: E402
from simbench.sim.scenario import Background, Ego, GridNetwork, NetworkSpec, RandomTrips, ScenarioSpec  # noqa: E402
from simbench.sim.suites import load_scenario, load_suite  # noqa: E402
from simbench.sim.sumo_build import build  # noqa: E402
from simbench.sim.sumo_world import SumoWorld  # noqa: E402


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


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--scenarios", type=int, default=0, help="first N scenarios of the test suite (0 = all)")
    args = parser.parse_args()
    cache = Path(tempfile.mkdtemp(prefix="simbench-bench-"))

    print("SUMO step cost (libsumo, 0.1 s steps, 5x5 grid, 2 lanes, traffic lights):")
    unit = None
    for period in (2.0, 0.5, 0.22):  # about 50, 200 and 500 vehicles
        vehicles, ms = step_cost(period, cache)
        unit = unit or ms / max(vehicles, 1)
        print(f"  {vehicles:6.0f} vehicles: {ms:6.2f} ms/step ({ms / max(vehicles, 1) * 1e3:.1f} us per vehicle)")

    timers = Timers()
    world = episode_module.SumoWorld
    world.step = timers.wrap("sumo step (moveToXY, step, setPreviousSpeed)", world.step)
    world._record = timers.wrap("snapshot (recording agents, lights)", world._record)
    episode_module.observe = timers.wrap("observation", episode_module.observe)
    policy = make_policy("constant_velocity")
    policy.plan = timers.wrap("planning", policy.plan)
    from simbench.tracking import Tracker

    Tracker.simulate_plan = timers.wrap("tracker", Tracker.simulate_plan)

    ids = load_suite("test").scenario_ids
    ids = ids[: args.scenarios] if args.scenarios else ids
    simulated, wall_episodes, wall_scoring, vehicles = 0.0, 0.0, 0.0, []
    for scenario_id in ids:
        spec, folder = load_scenario(scenario_id)
        built = build(spec, folder, cache)
        t0 = time.perf_counter()
        log = run_episode(built, policy)
        t1 = time.perf_counter()
        score_episode(log, reference_progress=100.0)
        t2 = time.perf_counter()
        simulated += log.duration
        wall_episodes += t1 - t0
        wall_scoring += t2 - t1
        vehicles.append(log.agents.valid.sum(axis=1).mean())
    record = timers.total.pop("snapshot (recording agents, lights)", 0.0)
    timers.total["sumo step (moveToXY, step, setPreviousSpeed)"] -= record  # step() includes the recording
    total = wall_episodes + wall_scoring
    print(f"\nconstant_velocity on {len(ids)} test scenarios ({sum(vehicles) / len(vehicles):.0f} agents on average):")
    print(
        f"  simulated {simulated:.0f} s in {wall_episodes:.1f} s of episodes: real-time factor {simulated / wall_episodes:.0f}x "
        f"({simulated / total:.0f}x including scoring)"
    )
    print("  share of wall time:")
    timers.total["scoring (episode and every plan)"] = wall_scoring
    timers.total["snapshot (recording agents, lights)"] = record
    for label, seconds in sorted(timers.total.items(), key=lambda kv: -kv[1]):
        print(f"    {label:48} {seconds:7.2f} s  {seconds / total:6.1%}")
    sumo = timers.total["sumo step (moveToXY, step, setPreviousSpeed)"]
    steps = simulated / 0.1
    print(
        f"  per step: SUMO {sumo / steps * 1e3:.3f} ms, snapshot {record / steps * 1e3:.3f} ms, "
        f"scoring {wall_scoring / steps * 1e3:.3f} ms; (snapshot + scoring) / SUMO = {(record + wall_scoring) / sumo:.2f}"
    )


if __name__ == "__main__":
    main()
