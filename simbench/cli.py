"""The ``simbench`` command line. Commands stay thin and delegate to library functions."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from pathlib import Path

from rich.console import Console
from rich.table import Table

from simbench.eval.cache_build import build_cache
from simbench.eval.closed_loop import RunConfig, default_out, run_suite
from simbench.eval.open_loop import evaluate
from simbench.media.viewer import GRPC_PORT, WEB_VIEWER_PORT, find_replays, has_display, run_viewer, viewer_command
from simbench.media.writer import RECORD_MODES
from simbench.presets import PRESETS
from simbench.report.compare import compare_runs
from simbench.report.pages import write_report
from simbench.report.progress import Tally, progress_bar
from simbench.report.solvability import markdown, solvability
from simbench.report.summary import two_stage_sentence
from simbench.report.table import compare_table, eval_table, scores_table, summary_table
from simbench.scene.cache import CacheOptions, SceneCache
from simbench.scene.files import load_scene
from simbench.scene.trajectory_json import load_trajectories
from simbench.scoring import score_trajectories
from simbench.sim.scenario import load_spec
from simbench.sim.scenario_facts import scenario_facts
from simbench.sim.suites import family_files, load_scenario, load_suite
from simbench.sim.sumo_build import build
from simbench.util.typed_yaml import SpecError


def cmd_score(args: argparse.Namespace) -> int:
    try:
        scene = load_scene(args.scene)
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


def cmd_run(args: argparse.Namespace) -> int:
    try:
        ids = (args.scenario,) if args.scenario else load_suite(args.suite).scenario_ids
        label = args.scenario or args.suite  # what the run is of: a one-scenario run is not labelled with a suite
        config = RunConfig(
            args.policy,
            label,
            tuple(ids),
            Path(args.out) if args.out else default_out(args.policy, label, args.resume),
            args.workers,
            args.resume,
            args.seed,
            Path(args.cache_dir) if args.cache_dir else None,
            record=args.record,
            plan_references=not args.no_plan_references,
            policy_options=tuple(args.policy_option),
        )
        tally = Tally("EPDMS")
        with progress_bar(f"{_policy_label(args)} on {label}", len(ids)) as (progress, task):

            def on_resume(records: list[dict]) -> None:
                for record in records:
                    tally.add(record)
                progress.update(task, completed=len(records), info=tally.info())
                if args.resume:
                    _print_above(progress, _resume_line(config.out, len(records), len(ids)))

            def on_result(record: dict) -> None:
                tally.add(record)
                progress.update(task, advance=1, info=tally.info())

            records, summary = run_suite(config, on_result, on_resume)
    except (ValueError, OSError, TypeError) as e:
        print(f"simbench run: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("simbench run: interrupted; the finished scenarios are kept: continue with --resume", file=sys.stderr)
        return 130
    summary_table(summary, f"{_policy_label(args)} on {label} ({len(records)} scenarios) -> {config.out}")
    for record in records:
        if record["status"] != "ok":
            print(f"error in {record['scenario_id']}: {record['error'].splitlines()[0]}", file=sys.stderr)
    _write_report(config.out)
    return 0


def _policy_label(args: argparse.Namespace) -> str:
    """``POLICY`` or ``POLICY (KEY=VALUE, ...)`` with the options given, for progress bars and table titles."""
    return f"{args.policy} ({', '.join(args.policy_option)})" if args.policy_option else args.policy


def _resume_line(folder: Path, done: int, total: int) -> str:
    return f"resuming {folder}: {done} of {total} scenarios already done (skipped), {total - done} left"


def _print_above(progress, line: str) -> None:
    """One line above a live progress bar, as written (not wrapped, no rich markup: paths may hold brackets)."""
    progress.console.print(line, soft_wrap=True, markup=False, highlight=False)


def _write_report(run_dir) -> None:
    html, md = write_report(run_dir)
    replays = len(list((run_dir / "replays").glob("*.rrd"))) if (run_dir / "replays").is_dir() else 0
    print(f"report: {html} ({md.name}); {replays} replays: simbench replay {run_dir}")


def cmd_replay(args: argparse.Namespace) -> int:
    try:
        files = find_replays(Path(args.run_dir), args.scenario)
        command = viewer_command(files, web=args.web, port=args.port, grpc_port=args.grpc_port)
    except (FileNotFoundError, ValueError) as e:
        print(f"simbench replay: {e}", file=sys.stderr)
        return 2
    if args.web:
        print(f"serving {len(files)} recording(s) on {command.url} (Ctrl-C stops)", file=sys.stderr)
        return run_viewer(command)
    if args.print_command or not has_display():
        if not args.print_command:
            print("no display here; open the replay on a machine with one, or run with --web:", file=sys.stderr)
        print(command.shell())
        return 0
    return run_viewer(command)


def cmd_report(args: argparse.Namespace) -> int:
    try:
        _write_report(Path(args.run_dir))
    except (FileNotFoundError, ValueError) as e:
        print(f"simbench report: {e}", file=sys.stderr)
        return 2
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    try:
        comparison = compare_runs(Path(args.run_a), Path(args.run_b))
    except (FileNotFoundError, ValueError) as e:
        print(f"simbench compare: {e}", file=sys.stderr)
        return 2
    if args.json:
        json.dump(comparison, sys.stdout, indent=1, default=str)
        print()
    else:
        compare_table(comparison)
    return 0


def cmd_solvability(args: argparse.Namespace) -> int:
    try:
        report = solvability([Path(d) for d in args.run_dirs])
    except (FileNotFoundError, ValueError) as e:
        print(f"simbench solvability: {e}", file=sys.stderr)
        return 2
    if args.json:
        json.dump(report, sys.stdout, indent=1, default=lambda p: dataclasses.asdict(p) | {"share": p.share})
        print()
    else:
        print(markdown(report), end="")
        unsolved = [f for f, row in report["families"].items() if not row["solved"]]
        if unsolved:
            print(f"no run passes every multiplier in any seed of: {', '.join(unsolved)}")
    return 0


def cmd_scenarios(args: argparse.Namespace) -> int:
    try:
        if args.action == "list":
            return _list_families(args.suite)
        spec, spec_dir = load_scenario(args.id)
        built = build(spec, spec_dir)
        if args.action == "show":  # the built spec: a route drawn per seed is known once the network is compiled
            facts = scenario_facts(built).as_dict()
            print(json.dumps({"facts": facts, "spec": dataclasses.asdict(built.spec)}, indent=1, default=str))
            return 0
        print(f"{built.folder}\n  sumo-gui -c {built.config_file}\n  netedit {built.net_file}")
        return 0
    except (ValueError, OSError, RuntimeError) as e:
        print(f"simbench scenarios: {e}", file=sys.stderr)
        return 2


def _list_families(suite: str | None) -> int:
    """One line per family along the search path; a broken family file's line shows its error (then exit 2)."""
    ids = load_suite(suite).scenario_ids if suite else None
    broken = 0
    for family, path in family_files().items():
        try:
            text = load_spec(path).description
        except SpecError as e:
            broken += 1
            text = f"BROKEN: {e}"
        count = f"  ({sum(1 for i in ids if i.startswith(family + '-'))} in {suite})" if ids else ""
        print(f"{family:22} {text}{count}")
    if broken:
        print(f"simbench scenarios: {broken} broken family file(s)", file=sys.stderr)
    return 2 if broken else 0


def cmd_cache(args: argparse.Namespace) -> int:
    try:
        if args.action == "info":
            cache = SceneCache(args.dir)
            table = Table(title=f"{args.dir}: {len(cache)} scenes")
            for column in ("split", "family", "scenes"):
                table.add_column(column)
            for (split, family), count in sorted(cache.counts().items()):
                table.add_row(split, family, str(count))
            Console().print(table)
            return 0
        suite = load_suite(args.suite)
        out = Path(args.out or f"cache/{Path(args.suite).stem}")
        options = CacheOptions(
            native_10hz=args.native_10hz, two_stage_every=args.two_stage_every, reference_preset=args.reference_preset,
            driver=args.driver, driver_options=tuple(args.driver_option),
        )
        stats = {"failed": 0, "scenes": 0}
        with progress_bar(f"cache {suite.name}", len(suite.scenario_ids)) as (progress, task):

            def info() -> str:
                # No policy is under test while caching, so there is no score to average: count scenes instead.
                return f"failed {stats['failed']}  scenes {stats['scenes']}"

            def on_resume(scenarios_done: int, scenes_done: int) -> None:
                stats["scenes"] = scenes_done
                progress.update(task, completed=scenarios_done, info=info())
                if args.resume:
                    _print_above(progress, _resume_line(out, scenarios_done, len(suite.scenario_ids)))

            def on_result(scenario_id, status, value):
                stats["failed"] += status != "ok"
                stats["scenes"] += len(value) if status == "ok" else 0
                progress.update(task, advance=1, info=info())

            counts = build_cache(suite.scenario_ids, suite.name, out, options, args.workers, args.resume, on_result, on_resume)
        print(f"{out}: {counts['scenes']} scenes from {counts['scenarios']} scenarios ({counts['errors']} failed)")
        return 0
    except (ValueError, OSError) as e:
        print(f"simbench cache: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("simbench cache: interrupted; the finished scenarios are kept: continue with --resume", file=sys.stderr)
        return 130


def cmd_eval(args: argparse.Namespace) -> int:
    try:
        cache = SceneCache(args.cache)
        scenarios = len({e.scenario_id for e in cache.entries})
        out = Path(args.out or f"runs/eval-{args.policy.replace(':', '_')}-{Path(args.cache).name}-{args.preset}")
        tally = Tally("score")
        with progress_bar(f"eval {_policy_label(args)}", scenarios) as (progress, task):

            def on_resume(records: list[dict], scenarios_done: int) -> None:
                for record in records:
                    tally.add(record)
                progress.update(task, completed=scenarios_done, info=tally.info())
                if args.resume:
                    _print_above(progress, _resume_line(out, scenarios_done, scenarios))

            def on_result(scenario_id, rows):
                for row in rows:
                    tally.add(row)
                progress.update(task, advance=1, info=tally.info())

            records, summary = evaluate(
                args.policy, Path(args.cache), args.preset, out, args.workers, args.resume, on_result, args.record, on_resume,
                policy_options=tuple(args.policy_option),
            )
    except (ValueError, OSError, TypeError) as e:
        print(f"simbench eval: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("simbench eval: interrupted; the finished scenarios are kept: continue with --resume", file=sys.stderr)
        return 130
    eval_table(summary, f"{_policy_label(args)} on {args.cache} ({args.preset}) -> {out}")
    print(f"EP reference: {json.loads((out / 'config.json').read_text())['references']}")
    _write_report(out)
    if "two_stage" in summary:
        print(two_stage_sentence(summary["two_stage"]))
    return 0


POLICY_HELP = "a registered policy name, module:Class (the module on PYTHONPATH) or path/to/file.py:Class"
POLICY_OPTION_HELP = (
    "set one of the policy's options (its Options dataclass; docs/policy-api.md), e.g. steps=5; repeatable. Values are "
    "read as the option's type (bool: true/false, 1/0, yes/no; none for an optional one); an unknown key lists the "
    "policy's options with their types and defaults. Recorded in OUT/config.json; --resume needs the same values"
)
SUITE_HELP = (
    "smoke, test, train, a suite on the search path, or a suite .yaml file (its families: a families/ folder beside it, "
    "then the search path). The search path: the folders of $SIMBENCH_SCENARIOS (separated by "
    f"'{os.pathsep}', each with families/ and suites/), then the built-in scenarios; docs/scenario-format.md"
)


def _add_policy_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--policy", required=True, help=POLICY_HELP)
    parser.add_argument(
        "-O", "--policy-option", action="append", default=[], metavar="KEY=VALUE", dest="policy_option", help=POLICY_OPTION_HELP
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="simbench", description="Closed-loop and NAVSIM-style benchmark for driving planners.")
    sub = parser.add_subparsers(dest="command", required=True)
    score = sub.add_parser("score", help="score planned trajectories in one scene (PDMS / EPDMS sub-scores)")
    score.add_argument("--scene", required=True, help="scene file: JSON form (.json) or binary form")
    score.add_argument("--trajectories", required=True, help="JSON file of plans (rear-axle poses, ego frame)")
    score.add_argument("--preset", default="navsim-v1.1", choices=sorted(PRESETS), help="metric preset (default: navsim-v1.1)")
    score.add_argument("--json", action="store_true", help="print JSON instead of a table")
    score.set_defaults(run=cmd_score)

    run = sub.add_parser("run", help="drive a policy through a scenario suite in SUMO and score every run")
    _add_policy_arguments(run)
    run.add_argument("--suite", default="smoke", help=SUITE_HELP + " (default: smoke)")
    run.add_argument("--scenario", help="run just this scenario id (FAMILY-SEED)")
    run.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="worker processes (default: CPU count)")
    run.add_argument(
        "--out", help="output folder (default: runs/POLICY-SUITE, runs/POLICY-ID with --scenario; .2, .3 ... beside earlier runs)"
    )
    run.add_argument("--seed", type=int, default=0, help="seed handed to the policy (scenarios keep their own seeds)")
    run.add_argument("--resume", action="store_true", help="continue an interrupted run in --out (the same options only)")
    run.add_argument("--cache-dir", help="where built scenarios and reference runs are cached (default: ~/.cache/simbench)")
    run.add_argument(
        "--record",
        default="failures",
        choices=RECORD_MODES,
        help="write rerun replays (OUT/replays/ID.rrd) of the failed scenarios, of all, or of none (default: failures)",
    )
    run.add_argument(
        "--no-plan-references",
        action="store_true",
        help="score each plan's EP against its own progress instead of PDM-Closed planned from the same observation "
        "(faster; plan_pdms/plan_epdms then lose their EP, and the records say so)",
    )
    run.set_defaults(run=cmd_run)

    replay = sub.add_parser("replay", help="open a run's recordings in the rerun viewer")
    replay.add_argument("run_dir", help="a run folder (simbench run --out)")
    replay.add_argument("--scenario", help="just this scenario id (default: every recording, lowest score first)")
    replay.add_argument("--web", action="store_true", help="serve the web viewer on localhost instead of opening a window")
    replay.add_argument("--port", type=int, default=WEB_VIEWER_PORT, help=f"web viewer port (default: {WEB_VIEWER_PORT})")
    replay.add_argument(
        "--grpc-port",
        type=int,
        default=GRPC_PORT,
        help=f"port of the gRPC server that feeds the web viewer (default: {GRPC_PORT})",
    )
    replay.add_argument("--print-command", action="store_true", help="print the rerun command instead of running it")
    replay.set_defaults(run=cmd_replay)

    report = sub.add_parser("report", help="(re)write a run's report.html and report.md")
    report.add_argument("run_dir")
    report.set_defaults(run=cmd_report)

    compare = sub.add_parser("compare", help="per-family and per-metric deltas of run B against run A")
    compare.add_argument("run_a")
    compare.add_argument("run_b")
    compare.add_argument("--json", action="store_true", help="print the comparison as JSON")
    compare.set_defaults(run=cmd_compare)

    solv = sub.add_parser("solvability", help="per family, the share of seeds in which each run passes every multiplier")
    solv.add_argument("run_dirs", nargs="+", help="closed-loop run folders over the same suite, e.g. expert and pdm_closed")
    solv.add_argument("--json", action="store_true", help="print the report as JSON")
    solv.set_defaults(run=cmd_solvability)

    scen = sub.add_parser("scenarios", help="list, show or build the scenarios (built in and on $SIMBENCH_SCENARIOS)")
    scen_sub = scen.add_subparsers(dest="action", required=True)
    listing = scen_sub.add_parser("list", help="the scenario families, a broken one with its error (exit 2)")
    listing.add_argument("--suite", help="also count the scenarios of this suite")
    for action in ("show", "build"):
        p = scen_sub.add_parser(action, help=f"{action} one scenario (FAMILY-SEED)")
        p.add_argument("id")
    scen.set_defaults(run=cmd_scenarios)

    cache = sub.add_parser("cache", help="build or inspect a scene cache (NAVSIM-style scenes from expert runs)")
    cache_sub = cache.add_subparsers(dest="action", required=True)
    cbuild = cache_sub.add_parser("build", help="run the expert (or --driver) through a suite and cache a scene every 0.5 s")
    cbuild.add_argument("--suite", required=True, help=SUITE_HELP)
    cbuild.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    cbuild.add_argument("--out", help="cache folder (default: cache/SUITE)")
    cbuild.add_argument("--resume", action="store_true", help="continue an interrupted build")
    cbuild.add_argument("--native-10hz", action="store_true", help="keep SUMO's 10 Hz actor states (NAVSIM interpolates 2 Hz)")
    cbuild.add_argument(
        "--reference-preset",
        default="navsim-v1.1",
        choices=sorted(PRESETS),
        help="the scorer PDM-Closed picks its reference plan with (NAVSIM's metric cache: the version's own); "
        "an eval under another preset re-plans the references (default: navsim-v1.1)",
    )
    cbuild.add_argument(
        "--two-stage-every",
        type=float,
        default=0.0,
        metavar="SECONDS",
        help="also cache v2.2 second-stage scenes for a group every SECONDS (0: none)",
    )
    cbuild.add_argument(
        "--driver",
        default="expert",
        help="who drives the ego: 'expert' (SUMO's driver: the human log) or a policy, whose closed-loop states give "
        "on-policy scenes for DAgger-style training, labelled by their reference plans (default: expert)",
    )
    cbuild.add_argument(
        "--driver-option", action="append", default=[], metavar="KEY=VALUE", dest="driver_option",
        help="an option of the --driver policy (repeatable), as --policy-option for 'simbench run'",
    )
    cinfo = cache_sub.add_parser("info", help="scene counts per split and family")
    cinfo.add_argument("dir")
    cache.set_defaults(run=cmd_cache)

    ev = sub.add_parser("eval", help="NAVSIM-style open-loop evaluation on a scene cache")
    _add_policy_arguments(ev)
    ev.add_argument("--cache", required=True, help="a folder built by 'simbench cache build'")
    ev.add_argument("--preset", default="navsim-v1.1", choices=sorted(PRESETS))
    ev.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ev.add_argument("--out", help="output folder (default: runs/eval-POLICY-CACHE-PRESET)")
    ev.add_argument("--resume", action="store_true")
    ev.add_argument(
        "--record",
        default="failures",
        choices=RECORD_MODES,
        help="write rerun replays (OUT/replays/SCENE.rrd) of the failed scenes, of all, or of none (default: failures)",
    )
    ev.set_defaults(run=cmd_eval)

    for command, group, noun, example in (
        ("train", TRAINERS_GROUP, "trainer", "simbench train wamflow --cache cache/train --out checkpoints/wamflow-NAME"),
        ("serve", SERVICES_GROUP, "service", "simbench serve rewards --cache cache/train"),
    ):
        plugin = sub.add_parser(
            command,
            help=f"run a {noun} (entry points of {group!r}; e.g. {example}); NAME --help lists its options",
            add_help=True,
        )
        plugin.add_argument("name", help=f"the {noun}: one of {', '.join(sorted(_plugins(group))) or 'none installed'}")
        plugin.add_argument("args", nargs=argparse.REMAINDER, help=f"the {noun}'s own options")
        plugin.set_defaults(run=lambda args, group=group, noun=noun: cmd_plugin(args, group, noun))
    return parser


TRAINERS_GROUP = "simbench.trainers"
SERVICES_GROUP = "simbench.services"


def _plugins(group: str) -> dict:
    from importlib.metadata import entry_points

    return {ep.name: ep for ep in entry_points(group=group)}


def cmd_plugin(args, group: str, noun: str) -> int:
    """``simbench train NAME ...`` / ``simbench serve NAME ...``: hand the rest of the command line to the plugin's
    ``main(argv) -> int`` (the core never imports a policy or the reward service directly)."""
    known = _plugins(group)
    if args.name not in known:
        listed = ", ".join(sorted(known)) or "none"
        print(f"simbench {args.command}: unknown {noun} {args.name!r}; known: {listed}", file=sys.stderr)
        return 2
    return int(known[args.name].load()(list(args.args)) or 0)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    raise SystemExit(main())
