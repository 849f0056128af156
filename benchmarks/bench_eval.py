"""Scene cache and open-loop evaluation speed: build time per scene, load time, eval throughput, PDM-Closed's split.

Run: ``python benchmarks/bench_eval.py [--scenarios N]`` (the first N scenarios of the test suite).
Ratios are against the fixed numpy workload of ``common.machine_unit`` measured in the same run.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(__file__))
from common import best_of, machine_unit  # noqa: E402

from simbench.eval.cache_build import build_cache  # noqa: E402
from simbench.eval.open_loop import evaluate  # noqa: E402
from simbench.policy import make_policy  # noqa: E402
from simbench.scene.binary_form import load_scene_binary  # noqa: E402
from simbench.scene.cache import CacheOptions, SceneCache  # noqa: E402
from simbench.scene.observation import observation_from_scene  # noqa: E402
from simbench.scoring import score_trajectories  # noqa: E402
from simbench.sim.suites import load_suite  # noqa: E402
from simbench.trajectory import Trajectory  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--scenarios", type=int, default=6)
    args = parser.parse_args()
    unit = machine_unit()
    print(f"baseline unit (fixed numpy workload): {unit * 1e3:.2f} ms")
    ids = load_suite("test").scenario_ids[: args.scenarios]
    folder = Path(tempfile.mkdtemp(prefix="simbench-cache-bench-")) / "cache"
    t0 = time.perf_counter()
    counts = build_cache(ids, "test", folder, CacheOptions(), workers=1)
    build = time.perf_counter() - t0
    print(f"cache build: {counts['scenes']} scenes from {len(ids)} scenarios in {build:.1f} s on one worker: "
          f"{build / max(counts['scenes'], 1) * 1e3:.1f} ms per scene ({build / max(counts['scenes'], 1) / unit:.1f} units)")
    cache = SceneCache(folder)
    entry = cache.entries[len(cache.entries) // 2]
    load = best_of(lambda: load_scene_binary(folder / entry.file), repeat=7, number=50)
    print(f"scene load (mmap + validation): {load * 1e3:.3f} ms ({load / unit:.3f} units)")
    for policy in ("constant_velocity", "pdm_closed"):
        out = folder.parent / f"eval-{policy}"
        t0 = time.perf_counter()
        records, summary = evaluate(policy, folder, "navsim-v1.1", out, workers=1)
        wall = time.perf_counter() - t0
        print(f"eval {policy:17}: {len(records)} scenes in {wall:.1f} s = {len(records) / wall:.1f} scenes/s on one core; "
              f"PDMS {summary['overall']['score']:.3f}")
    pdm = make_policy("pdm_closed")
    scene = cache.load(entry.scene_id)
    obs = observation_from_scene(scene)
    plan_time = best_of(lambda: pdm.plan(obs), repeat=5)
    from policies.pdm_closed import current_speed_limit
    from policies.pdm_closed.forecast import forecast_scene
    from policies.pdm_closed.proposals import proposals

    forecast = forecast_scene(obs)
    t_forecast = best_of(lambda: forecast_scene(obs), repeat=5)
    t_proposals = best_of(lambda: proposals(forecast, current_speed_limit(obs)), repeat=5)
    local = proposals(forecast, current_speed_limit(obs)).in_ego_frame(forecast.ego.pose)
    candidates = Trajectory(local[:, 1:], 0.1, start=local[:, 0])
    t_scoring = best_of(lambda: score_trajectories(forecast, candidates, "navsim-v1.1", ep_normalisation="batch"), repeat=5)
    print(
        f"PDM-Closed plan: {plan_time * 1e3:.1f} ms per call = forecast {t_forecast * 1e3:.1f} "
        f"+ IDM proposals {t_proposals * 1e3:.1f} "
        f"+ simulation and scoring of the 15 {t_scoring * 1e3:.1f} ms ({plan_time / unit:.1f} units)"
    )


if __name__ == "__main__":
    main()
