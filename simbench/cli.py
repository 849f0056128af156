"""The ``simbench`` command line. Commands stay thin and delegate to library functions."""

from __future__ import annotations

import argparse
import json
import sys

from simbench.presets import PRESETS


def _load_scene(path: str):
    if path.endswith(".json"):
        from simbench.scene_json import load_scene_json

        return load_scene_json(path)
    from simbench.scene_binary import load_scene

    return load_scene(path)


def cmd_score(args: argparse.Namespace) -> int:
    from simbench.report_table import scores_table
    from simbench.scoring import score_trajectories
    from simbench.trajectory_io import load_trajectories

    try:
        scene = _load_scene(args.scene)
        names, plans = load_trajectories(args.trajectories)
    except (ValueError, OSError) as e:
        print(f"simbench score: {e}", file=sys.stderr)
        return 2
    scores = score_trajectories(scene, plans, args.preset)
    if args.json:
        rows = [{"name": n, **r} for n, r in zip(names, scores.rows())]
        json.dump({"preset": scores.preset, "scene": scene.meta.scene_id, "trajectories": rows}, sys.stdout, indent=1)
        print()
    else:
        scores_table(scene.meta.scene_id, names, scores)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="simbench", description="Closed-loop and NAVSIM-style benchmark for driving planners.")
    sub = parser.add_subparsers(dest="command", required=True)
    score = sub.add_parser("score", help="score planned trajectories in one scene (PDMS / EPDMS sub-scores)")
    score.add_argument("--scene", required=True, help="scene file: JSON form (.json) or binary form")
    score.add_argument("--trajectories", required=True, help="JSON file of plans (rear-axle poses, ego frame)")
    score.add_argument("--preset", default="navsim-v1.1", choices=sorted(PRESETS), help="metric preset (default: navsim-v1.1)")
    score.add_argument("--json", action="store_true", help="print JSON instead of a table")
    score.set_defaults(run=cmd_score)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    raise SystemExit(main())
