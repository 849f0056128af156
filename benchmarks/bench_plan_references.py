"""What each plan's PDM-Closed reference costs the closed loop: scoring a run's plans with and without it.

For each scenario: one episode of the policy, then ``score_episode`` with ``plan_references`` on and off (the
run-level scores are the same either way). Prints both times and their ratio, and the ratio to the episode itself,
all measured in this run.

    python benchmarks/bench_plan_references.py --scenarios 4 --policy idm
"""

from __future__ import annotations

import argparse
import time

from simbench.policy import make_policy
from simbench.sim.episode import run_episode
from simbench.sim.episode_scoring import episode_metrics, score_episode
from simbench.sim.suites import load_scenario, load_suite
from simbench.sim.sumo_build import build


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", type=int, default=4)
    parser.add_argument("--policy", default="idm")
    args = parser.parse_args()
    totals = {"episode": 0.0, "with": 0.0, "without": 0.0}
    print(f"{'scenario':28} {'plans':>5} {'episode':>8} {'without':>8} {'with':>8} {'with/without':>12} {'with/episode':>12}")
    for scenario_id in load_suite("smoke").scenario_ids[: args.scenarios]:
        spec, folder = load_scenario(scenario_id)
        scenario = build(spec, folder)
        t0 = time.perf_counter()
        log = run_episode(scenario, make_policy(args.policy))
        t1 = time.perf_counter()
        metrics = episode_metrics(log)
        t2 = time.perf_counter()
        score_episode(log, None, metrics, plan_references=False)
        t3 = time.perf_counter()
        score_episode(log, None, metrics, plan_references=True)
        t4 = time.perf_counter()
        episode, without, with_ = t1 - t0, t3 - t2, t4 - t3
        totals["episode"] += episode
        totals["without"] += without
        totals["with"] += with_
        print(f"{scenario_id:28} {len(log.plans):5d} {episode:7.2f}s {without:7.2f}s {with_:7.2f}s {with_ / without:11.1f}x "
              f"{with_ / episode:11.2f}x")
    print(f"{'all':28} {'':5} {totals['episode']:7.2f}s {totals['without']:7.2f}s {totals['with']:7.2f}s "
          f"{totals['with'] / totals['without']:11.1f}x {totals['with'] / totals['episode']:11.2f}x")


if __name__ == "__main__":
    main()
