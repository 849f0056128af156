"""What recording costs: writing a replay and a failure picture, against the episode and its scoring.

Run: ``python benchmarks/bench_replay.py [--suite smoke] [--policy idm]``. Every figure is a
ratio to the same scenarios' episode + scoring time measured in this run (machines here are
shared and noisy); an unrecorded run does none of this work and never imports rerun.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from simbench.eval.closed_loop import reference_progress
from simbench.media.events import failure_step
from simbench.policy import make_policy
from simbench.sim.episode import run_episode
from simbench.sim.episode_scoring import episode_metrics, score_episode
from simbench.sim.suites import load_scenario, load_suite
from simbench.sim.sumo_build import build, default_cache_dir


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--suite", default="smoke")
    parser.add_argument("--policy", default="idm")
    args = parser.parse_args()
    t0 = time.perf_counter()
    import rerun  # noqa: F401  (first import, paid once per worker process)

    import_s = time.perf_counter() - t0
    cache = default_cache_dir()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for sid in load_suite(args.suite).scenario_ids:
            spec, folder = load_scenario(sid)
            built = build(spec, folder, cache)
            ref = reference_progress(sid, cache)
            t0 = time.perf_counter()
            log = run_episode(built, make_policy(args.policy))
            metrics = episode_metrics(log)
            result = score_episode(log, ref, metrics)
            episode_s = time.perf_counter() - t0

            from simbench.media.replay import write_replay
            from simbench.media.top_view import draw_top_view

            t0 = time.perf_counter()
            path = write_replay(log, result, Path(tmp) / f"{sid}.rrd", metrics)
            replay_s = time.perf_counter() - t0
            t0 = time.perf_counter()
            draw_top_view(log, failure_step(metrics) or 0, Path(tmp) / f"{sid}.png", "benchmark")
            picture_s = time.perf_counter() - t0
            rows.append((sid, len(log.ego_states), log.agents.num_agents, episode_s, replay_s, picture_s, path.stat().st_size))
    print(f"rerun import: {import_s * 1e3:.0f} ms (once per worker that records)")
    print(
        f"{'scenario':28} {'frames':>6} {'agents':>6} {'episode+score':>14} {'replay':>8} {'picture':>8} "
        f"{'replay/episode':>15} {'.rrd KiB':>9}"
    )
    for sid, frames, agents, ep, rp, pic, size in rows:
        print(
            f"{sid:28} {frames:6d} {agents:6d} {ep * 1e3:11.0f} ms {rp * 1e3:5.0f} ms {pic * 1e3:5.0f} ms "
            f"{rp / ep:15.2f} {size / 1024:9.0f}"
        )
    ep = np.array([r[3] for r in rows])
    rp = np.array([r[4] for r in rows])
    pic = np.array([r[5] for r in rows])
    print(f"total: replay writing = {rp.sum() / ep.sum():.2f}x the episodes' time, pictures = {pic.sum() / ep.sum():.3f}x")


if __name__ == "__main__":
    main()
