"""In-process reward throughput: ``RewardScorer.score_batch`` against ``score_trajectories`` in the same run.

Run: ``python benchmarks/bench_rewards.py [--cache DIR] [--quick]``. For B = 8 scenes it times a GRPO group
(G = 3, per group) and a large group (G = 64, per trajectory) under each reward, on

- a real cache (``--cache``, default ``/tmp/cache-smoke``: ``simbench cache build --suite smoke --out
  /tmp/cache-smoke``), 8 scenes spread over it;
- 8 representative scenes of ``benchmarks/scenes.py`` (``curved_scene``: a centreline of ~720 points, polygons
  of hundreds to thousands of vertices, 50 agents; one seed each), written to a temporary cache.

Three figures per row, each the best of 10 warm turns, each turn the mean of about 20 ms of calls (``interleaved_best``):

- ``scorer``: ``RewardScorer.score_batch`` with its LRU warm (the scene prepared, the reference and human
  rows scored, once);
- ``scene``: the baseline, ``score_trajectories(scene, plans)`` on each Scene (index and reference rows
  built every call, what a trainer calling the scorer naively pays);
- ``index``: ``score_trajectories(SceneIndex, plans)`` (index kept, reference rows re-simulated each call).

``x scene`` is the scorer's speed-up over the baseline; ``x index`` is the cached-reference speed-up.
The HTTP figures are in ``bench_reward_http.py``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from common import random_plans  # noqa: E402

import simbench  # noqa: E402
from rewards import REWARDS, RewardScorer  # noqa: E402

B = 8
TARGETS = {3: ("ms/group", 0.5), 64: ("us/traj", 100.0)}  # issue 12's in-process targets (representative scenes)


def batch_plans(scenes: list[simbench.Scene], g: int, make_plans) -> np.ndarray:
    """``(len(scenes), g, 8, 3)``: ``make_plans(scene, g, seed)`` for each scene, seeded by its position."""
    return np.stack([make_plans(s, g, b).poses for b, s in enumerate(scenes)])


def smooth_plans(scene: simbench.Scene, g: int, seed: int) -> simbench.Trajectory:
    """Smooth plans around the ego's speed, straight or gently curving (for a real cache's scenes)."""
    return random_plans(g, seed=seed, speed=max(float(scene.ego.velocity[0]), 2.0))


def interleaved_best(fns: dict, repeat: int, turn: float = 0.02) -> dict[str, float]:
    """Seconds per call of each of ``fns``: the best over ``repeat`` turns of the mean of one turn's calls. In each
    turn every function runs for about ``turn`` seconds (its number of calls set from one timed call), so that the
    drifting load of a shared machine falls on all of them alike and their ratios hold, and a call of a few
    milliseconds is timed over several calls, not one."""
    calls = {}
    for name, fn in fns.items():
        t0 = time.perf_counter()
        fn()
        calls[name] = max(1, round(turn / max(time.perf_counter() - t0, 1e-9)))
    best = dict.fromkeys(fns, float("inf"))
    for _ in range(repeat):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            for _ in range(calls[name]):
                fn()
            best[name] = min(best[name], (time.perf_counter() - t0) / calls[name])
    return best


def time_row(scorer: RewardScorer, ids: list[str], scenes: list, g: int, reward: str, repeat: int, make_plans) -> dict:
    """Seconds per call of the scorer and of both baselines, for one (B, g) batch; ``same``: equal rewards."""
    plans = batch_plans(scenes, g, make_plans)
    preset = REWARDS[reward].preset
    scorer.score_batch(ids, plans, reward)  # fill the LRU: the steady state of a training run
    pairs = [(scorer.prepared(i, preset).index, simbench.Trajectory(p)) for i, p in zip(ids, plans)]
    fns = {
        "scorer": lambda: scorer.score_batch(ids, plans, reward),
        "scene": lambda: [simbench.score_trajectories(s, t, preset) for s, (_, t) in zip(scenes, pairs)],
        "index": lambda: [simbench.score_trajectories(i, t, preset) for i, t in pairs],
    }
    out = interleaved_best(fns, repeat)
    alone = np.stack([simbench.score_trajectories(i, t, preset).score for i, t in pairs])
    out["same"] = bool(np.array_equal(scorer.score_batch(ids, plans, reward).rewards, alone))
    return out


def report(source: str, scorer: RewardScorer, ids: list[str], repeat: int, make_plans=smooth_plans) -> None:
    scenes = [scorer.cache.load(i) for i in ids]
    sizes = _scene_sizes(scenes)
    print(f"\n{source}: {len(ids)} scenes; {sizes}")
    print(
        f"{'reward':7} {'G':>3} {'scorer':>10} {'scene':>10} {'index':>10} {'unit':>9} {'x scene':>8} {'x index':>8}"
        f" {'target':>8}  same"
    )
    for reward in ("pdms", "epdms"):
        for g in (3, 64):
            t = time_row(scorer, ids, scenes, g, reward, repeat, make_plans)
            unit, target = TARGETS[g]
            per = (1e3 / B) if g == 3 else (1e6 / (B * g))  # ms per group, or us per trajectory
            s, sc, ix = t["scorer"] * per, t["scene"] * per, t["index"] * per
            met = "met" if s <= target else f"> {target:g}"
            ratios = f"{sc / s:8.2f} {ix / s:8.2f}"
            print(f"{reward:7} {g:3d} {s:10.3f} {sc:10.3f} {ix:10.3f} {unit:>9} {ratios} {met:>8}  {t['same']}")


def _scene_sizes(scenes: list[simbench.Scene]) -> str:
    centre = np.median([len(s.map.centerline) for s in scenes])
    lane_vertices = np.median([s.map.lanes.polygons.values.shape[0] for s in scenes])
    agents = np.median([len(s.agents.ids) for s in scenes])
    return f"median centreline {centre:.0f} points, lane polygon vertices {lane_vertices:.0f}, agents {agents:.0f}"


def spread(ids: list[str], n: int) -> list[str]:
    """``n`` ids evenly spread over ``ids`` (the cache's order groups scenes by scenario)."""
    return [ids[k] for k in np.linspace(0, len(ids) - 1, n).round().astype(int)]


def representative_cache(folder: Path, num_agents: int = 50) -> RewardScorer | None:
    """B representative scenes (benchmarks/scenes.py's ``curved_scene``, one seed each) in a cache under
    ``folder``, or None where that module is not there."""
    try:
        import scenes as representative  # benchmarks/scenes.py
    except ImportError:
        return None
    made = []
    for seed in range(B):
        scene = representative.curved_scene(num_agents=num_agents, seed=seed)
        made.append(dataclasses.replace(scene, meta=dataclasses.replace(scene.meta, scene_id=f"curved-{num_agents}-{seed}")))
    return RewardScorer(simbench.write_scene_cache(folder / "representative", made))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cache", default="/tmp/cache-smoke", help="a built scene cache (default: %(default)s)")
    parser.add_argument("--quick", action="store_true", help="fewer repeats (a smoke run of the benchmark)")
    args = parser.parse_args()
    repeat = 1 if args.quick else 10
    print(f"B = {B} scenes per call; PreparedScene in simbench: {hasattr(simbench, 'PreparedScene')}")
    if Path(args.cache, "cache.json").exists():
        real = RewardScorer(args.cache)
        report(f"real cache {args.cache}", real, spread(real.scene_ids, B), repeat)
    else:
        print(f"\nno cache at {args.cache}: build one with 'simbench cache build --suite smoke --out {args.cache}'")
    with tempfile.TemporaryDirectory() as d:
        rep = representative_cache(Path(d))
        if rep is None:
            print("\nrepresentative scenes: benchmarks/scenes.py not there yet, skipped")
        else:
            from scenes import road_plans

            report("representative scenes (benchmarks/scenes.py curved_scene, N = 50)", rep, rep.scene_ids, repeat, road_plans)


if __name__ == "__main__":
    t0 = time.perf_counter()
    main()
    print(f"\n(total {time.perf_counter() - t0:.0f} s)")
