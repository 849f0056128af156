"""Scoring throughput: trajectories per second per core, split by stage, and scene load times.

Run: ``python benchmarks/bench_scoring.py [--only representative|grid]``.

- ``representative``: scenes shaped like real NAVSIM ones (``scenes.curved_scene``: a 721-point
  centreline, polygons of 200-1,500 vertices, 45 agents) at G = 1, 3, 64 under v1.1 and v2.2, per
  group and per trajectory, three ways measured side by side: the old code path (``legacy_scoring``:
  earcut slivers, numpy polygon queries and broad phase, brute-force projection, reference and human
  rows simulated on every call; it shares the compiled metric kernels, whose bit-identity with the
  numpy formulations tests/test_metric_kernels.py and tests/test_comfort_kernel.py check), the current
  Scene path (a SceneIndex; reference and human rows still simulated per call) and the PreparedScene
  path (those rows scored once). Ratios are old / new;
  times are process CPU time (best of several runs), which other processes on a shared machine inflate less.
- ``grid``: the synthetic grid scene of ``common.grid_scene``, split by stage.

Every figure is also printed as a ratio to a fixed numpy workload measured in the same run (``unit``),
because absolute times drift on shared machines.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from common import best_of, grid_scene, machine_unit, random_plans  # noqa: E402
from legacy_scoring import legacy_path  # noqa: E402
from scenes import curved_scene, road_plans  # noqa: E402

from simbench.metrics import METRICS, raw_progress  # noqa: E402
from simbench.metrics.rollout import EgoRollout  # noqa: E402
from simbench.presets import NAVSIM_V1_1, NAVSIM_V2_2  # noqa: E402
from simbench.scene.binary_form import load_scene_binary, save_scene_binary  # noqa: E402
from simbench.scene.index import SceneIndex  # noqa: E402
from simbench.scene.json_form import load_scene_json, save_scene_json  # noqa: E402
from simbench.scoring import PreparedScene, score_trajectories  # noqa: E402
from simbench.tracking import Tracker, initial_state  # noqa: E402
from simbench.trajectory import resample_plan  # noqa: E402

STAGES = {"collision": ("nc", "ttc"), "map": ("dac", "ddc", "tlc", "lk"), "comfort": ("c", "hc")}


def stage_times(index: SceneIndex, plans, preset) -> dict[str, float]:
    s = index.scene
    tracker = Tracker()
    start = initial_state(s.ego.pose, s.ego.velocity[0])
    ref = resample_plan(plans, s.ego.pose)
    out = {"tracker": best_of(lambda: tracker.simulate(resample_plan(plans, s.ego.pose), start))}
    states = tracker.simulate(ref, start)
    out["areas"] = best_of(lambda: EgoRollout.build(states, index))
    rollout = EgoRollout.build(states, index)
    for stage, names in STAGES.items():
        fns = [METRICS[n] for n in names if n in preset.metric_names]
        out[stage] = best_of(lambda: [f(rollout, index, preset) for f in fns])
    out["map"] += out.pop("areas")
    out["progress"] = best_of(lambda: raw_progress(rollout, index))
    return out


def cpu_best_of(fn, repeat: int = 7, number: int = 1) -> float:
    """Best process CPU time [s] of ``repeat`` runs of ``number`` calls, per call: on a shared machine the wall
    time counts other processes' turns on the cores, CPU time does not (the scorer runs on one thread)."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.process_time()
        for _ in range(number):
            fn()
        best = min(best, (time.process_time() - t0) / number)
    return best


def _identical(a, b) -> bool:
    same = [np.array_equal(a.score, b.score), np.array_equal(a.states, b.states), list(a.raw) == list(b.raw)]
    same += [np.array_equal(a.raw[k], b.raw[k]) and np.array_equal(a.filtered[k], b.filtered[k]) for k in a.raw]
    return all(same + [np.array_equal(a.first_step[k], b.first_step[k]) for k in a.first_step])


def representative(unit: float, repeat: int = 9) -> None:
    """Old path vs Scene path vs PreparedScene path on the representative scene, G = 1, 3, 64 (CPU time)."""
    scene = curved_scene(45)
    index = SceneIndex.build(scene)
    with legacy_path():
        old_index = SceneIndex.build(scene)
    m = scene.map
    print(f"representative scene: centreline {len(m.centerline)} points, {len(m.lanes.ids)} lanes "
          f"({len(m.lanes.polygons.values)} vertices), {len(m.areas.ids)} areas ({len(m.areas.polygons.values)} vertices), "
          f"{scene.agents.num_agents} agents; index build {best_of(lambda: SceneIndex.build(scene), repeat=3) * 1e3:.1f} ms")
    print(f"{'preset':12} {'G':>3} {'old ms':>9} {'scene ms':>9} {'prep ms':>9} {'prep us/traj':>12} {'x unit':>7} "
          f"{'old/prep':>9} {'scene/prep':>10}  identical")
    for preset in (NAVSIM_V1_1, NAVSIM_V2_2):
        prepared = PreparedScene.build(index, preset)
        for g in (1, 3, 64):
            plans = road_plans(scene, g)
            with legacy_path():
                old_scores = score_trajectories(old_index, plans, preset)
                old = cpu_best_of(lambda: score_trajectories(old_index, plans, preset), repeat=max(2, repeat // 3))
            now = cpu_best_of(lambda: score_trajectories(index, plans, preset), repeat=repeat, number=5 if g < 64 else 1)
            fast = cpu_best_of(lambda: score_trajectories(prepared, plans), repeat=repeat, number=20 if g < 64 else 2)
            same = _identical(old_scores, score_trajectories(prepared, plans))
            print(f"{preset.name:12} {g:3d} {old * 1e3:9.2f} {now * 1e3:9.3f} {fast * 1e3:9.3f} {fast / g * 1e6:12.1f} "
                  f"{fast / unit:7.3f} {old / fast:9.1f} {now / fast:10.2f}  {same}")
    print()


def grid(unit: float) -> None:
    Tracker().simulate(resample_plan(random_plans(2), np.zeros(3)), initial_state(np.zeros(3), 5.0))  # compile
    print(f"{'preset':12} {'N':>4} {'G':>3} {'ms/call':>9} {'us/traj':>9} {'traj/s':>9} {'x unit':>7}  "
          f"{'alone/batched':>13}  stage split (tracker/collision/map/comfort/progress, us per traj)")
    for preset in (NAVSIM_V1_1, NAVSIM_V2_2):
        for n in (10, 50, 100):
            scene = grid_scene(n)
            index = SceneIndex.build(scene)
            for g in (1, 3, 64):
                plans = random_plans(g)
                t = best_of(lambda: score_trajectories(index, plans, preset), repeat=5)
                alone = best_of(lambda: [score_trajectories(index, plans[i], preset) for i in range(g)], repeat=2) if g > 1 else t
                split = stage_times(index, plans, preset)
                split_txt = "/".join(f"{split[k] / g * 1e6:.0f}" for k in ("tracker", "collision", "map", "comfort", "progress"))
                print(f"{preset.name:12} {n:4d} {g:3d} {t * 1e3:9.3f} {t / g * 1e6:9.1f} {g / t:9.0f} {t / unit:7.2f}  "
                      f"{alone / t:13.1f}  {split_txt}")
    scene = grid_scene(50)
    print(f"\nmap: {len(scene.map.lanes.ids)} lane polygons, {len(scene.map.areas.ids)} areas; "
          f"index build {best_of(lambda: SceneIndex.build(scene), repeat=3) * 1e3:.1f} ms")
    with tempfile.TemporaryDirectory() as d:
        jpath, bpath = os.path.join(d, "s.json"), os.path.join(d, "s.bin")
        save_scene_json(scene, jpath)
        save_scene_binary(scene, bpath)
        tj = best_of(lambda: load_scene_json(jpath), repeat=5)
        tb = best_of(lambda: load_scene_binary(bpath), repeat=7, number=20)
        tbn = best_of(lambda: load_scene_binary(bpath, validate=False), repeat=7, number=20)
        print(f"scene load: JSON {tj * 1e3:.2f} ms ({os.path.getsize(jpath) / 1e6:.2f} MB), binary {tb * 1e3:.3f} ms "
              f"({os.path.getsize(bpath) / 1e6:.2f} MB; {tbn * 1e3:.3f} ms without validation); JSON/binary = {tj / tb:.0f}x")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", choices=("representative", "grid"), help="run one section")
    args = parser.parse_args(argv)
    unit = machine_unit()
    print(f"baseline unit (fixed numpy workload): {unit * 1e3:.2f} ms\n")
    if args.only in (None, "representative"):
        representative(unit)
    if args.only in (None, "grid"):
        grid(unit)


if __name__ == "__main__":
    t0 = time.perf_counter()
    main()
    print(f"\n(total {time.perf_counter() - t0:.0f} s)")
