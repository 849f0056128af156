"""Scoring throughput: trajectories per second per core, split by stage, and scene load times.

Run: ``python benchmarks/bench_scoring.py``. Every figure is also printed as a ratio to a fixed
numpy workload measured in the same run (``unit``), because absolute times drift on shared machines.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from common import best_of, grid_scene, machine_unit, random_plans  # noqa: E402

from simbench.metrics import METRICS, raw_progress  # noqa: E402
from simbench.metrics.rollout import EgoRollout  # noqa: E402
from simbench.presets import NAVSIM_V1_1, NAVSIM_V2_2  # noqa: E402
from simbench.scene.binary_form import load_scene_binary, save_scene_binary  # noqa: E402
from simbench.scene.index import SceneIndex  # noqa: E402
from simbench.scene.json_form import load_scene_json, save_scene_json  # noqa: E402
from simbench.scoring import score_trajectories  # noqa: E402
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


def main() -> None:
    unit = machine_unit()
    print(f"baseline unit (fixed numpy workload): {unit * 1e3:.2f} ms\n")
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


if __name__ == "__main__":
    t0 = time.perf_counter()
    main()
    print(f"\n(total {time.perf_counter() - t0:.0f} s)")
