"""WAM-Flow's steps table, reproduced in simulation: quality and speed of the DFM sampler at n = 1, 2, 3, 5, 10 steps,
of the AR twin and of the embedding ablation, beside constant velocity, IDM and PDM-Closed, on the same scenes.

Run: ``python benchmarks/bench_wamflow.py [--write-docs]`` (a full study: about 25 minutes on 2 cores). Quick looks:
``--scenarios-per-family 1 --rows dfm-1,idm --no-closed-loop``. ``--render FIGURES.json`` prints (and with
``--write-docs`` writes) a saved study again without measuring. ``--decodes smooth`` (or mean, window) adds rows
``dfm-N-smooth``: the DFM with ``-O decode=smooth`` (docs/wamflow.md, "Decoding the last step"), e.g. ``--rows
dfm-1,dfm-1-smooth,dfm-5,dfm-5-smooth --decodes smooth --no-closed-loop``.

Columns, all measured on this machine in this run:

- open-loop PDMS (navsim-v1.1) and one-stage EPDMS (navsim-v2.2) on the K lowest seeds of every family in the scene
  cache. Each scene is planned once per row and that plan is scored under both presets, as ``simbench eval`` scores it
  (:func:`simbench.eval.open_loop.evaluate_scenario`): the scenario's scenes in one ``plan_batch``
  (:func:`~simbench.eval.open_loop._plan_scenes`), EC against the previous consecutive scene's simulated states,
  references re-planned where :func:`~simbench.eval.open_loop.references_needed` says (PDM-Closed under navsim-v2.2),
  means over successful scenes by :func:`~simbench.report.summary.summarise_eval`. What does not depend on the row (the
  scene's index, the re-planned references, the reference and human rows' scores: a
  :class:`~simbench.scoring.PreparedScene` per preset, bit-identical to scoring with the scene) is made once per scene;
- closed-loop EPDMS on a suite (:func:`simbench.eval.closed_loop.run_suite`, ``summary["overall"]["means"]["epdms"]``),
  without per-plan references (they change only ``plan_pdms``/``plan_epdms``, not the run's EPDMS);
- ms per plan from the cache's observations, raster included, best of 5 after a warm-up: at batch 1 (one observation
  per ``plan_batch``, over 8 observations) and at batch 32 (one ``plan_batch`` of 32, divided by 32).

Threads: torch runs on 1 thread here by default (``--torch-threads``), as in the closed-loop workers. On a machine
whose cores are busy (2 cores shared with training jobs here), 2 threads made batch-1 plans 4-30x slower and erratic
(the second thread spins, is preempted, and every small op waits for it); 1 thread gave steady times, linear in n.

Figures go to ``--out``/figures.json (the closed-loop runs under ``--out``/closed-loop/ROW), see
``wamflow_study_report`` for the table.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import os
import platform
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, os.path.dirname(__file__))
import torch  # noqa: E402
from common import best_of, machine_unit  # noqa: E402
from rich.console import Console  # noqa: E402
from rich.progress import Progress  # noqa: E402
from wamflow_study_report import print_table, write_docs  # noqa: E402

from policies.wamflow.checkpoint import CONFIG, DEFAULT_CHECKPOINTS  # noqa: E402
from policies.wamflow.features import inputs_from_observations  # noqa: E402
from simbench.eval.closed_loop import RunConfig, run_suite  # noqa: E402
from simbench.eval.open_loop import _plan_scenes, references_needed  # noqa: E402
from simbench.policy import make_policy, plan_batch  # noqa: E402
from simbench.report.summary import summarise_eval  # noqa: E402
from simbench.scene.cache import SceneCache  # noqa: E402
from simbench.scene.index import SceneIndex  # noqa: E402
from simbench.scene.observation import observation_from_scene  # noqa: E402
from simbench.scoring import PreparedScene, score_trajectories  # noqa: E402
from simbench.sim.log_scenes import with_reference  # noqa: E402
from simbench.sim.suites import load_suite  # noqa: E402
from simbench.states import STEP  # noqa: E402
from simbench.util.atomic_files import write_json_atomic  # noqa: E402
from simbench.util.provenance import git_revision  # noqa: E402

PRESETS = ("navsim-v1.1", "navsim-v2.2")  # open-loop PDMS, EPDMS
DFM_STEPS = (1, 2, 3, 5, 10)
TIMING_BATCH, TIMING_SINGLES, TIMING_REPEAT = 32, 8, 5


@dataclass(frozen=True)
class Row:
    """One row of the table: a policy with its options. ``checkpoint``: the WAM-Flow checkpoint folder (None for the
    reference planners); ``missing``: why the row cannot run (its checkpoint is absent), '' when it can."""

    label: str
    planner: str
    policy: str
    steps: int | None = None
    checkpoint: Path | None = None
    missing: str = ""
    decode: str | None = None  # the DFM's last-step decoding (None: the policy's default; the paper's rows say argmax)

    @property
    def options(self) -> dict:
        """The policy's options as ``make_policy`` takes them."""
        out = {} if self.checkpoint is None else {"checkpoint": str(self.checkpoint)}
        out |= {"steps": self.steps} if self.steps is not None else {}
        return out | ({"decode": self.decode} if self.decode is not None else {})

    def option_texts(self) -> tuple[str, ...]:
        """The same as ``--policy-option KEY=VALUE`` texts (for ``run_suite``)."""
        return tuple(f"{k}={v}" for k, v in self.options.items())


def _checkpoint_row(label: str, planner: str, policy: str, steps: int | None, folder: Path | None, flag: str,
                    decode: str | None = None) -> Row:
    if folder is None:
        return Row(label, planner, policy, steps, None, f"no checkpoint given ({flag} PATH)", decode)
    folder = folder.resolve()
    missing = "" if (folder / CONFIG).is_file() else f"no checkpoint at {folder} (no {CONFIG}; {flag} PATH)"
    return Row(label, planner, policy, steps, folder, missing, decode)


def study_rows(args) -> list[Row]:
    """Every row the study knows, in table order."""
    dfm = Path(args.checkpoint) if args.checkpoint else DEFAULT_CHECKPOINTS["dfm"]
    ar = Path(args.ar_checkpoint) if args.ar_checkpoint else DEFAULT_CHECKPOINTS["ar"]
    # The paper's rows decode by the argmax (the policy's default is "smooth"); --decodes adds rows of the others.
    rows = [_checkpoint_row(f"dfm-{n}", "WAM-Flow DFM", "wamflow", n, dfm, "--checkpoint", "argmax") for n in DFM_STEPS]
    for decode in (d.strip() for d in args.decodes.split(",") if d.strip()):
        rows += [_checkpoint_row(f"dfm-{n}-{decode}", f"WAM-Flow DFM, {decode} decode", "wamflow", n, dfm, "--checkpoint",
                                 decode) for n in DFM_STEPS]
    rows.append(_checkpoint_row("ar", "WAM-Flow AR twin", "wamflow_ar", None, ar, "--ar-checkpoint"))
    for kind, flag in (("metric", args.ablation_metric), ("plain", args.ablation_plain)):
        rows.append(_checkpoint_row(f"ablation-{kind}", f"DFM, {kind} embedding (ablation)", "wamflow", args.ablation_steps,
                                    Path(flag) if flag else None, f"--ablation-{kind}", "argmax"))
    rows += [Row("constant_velocity", "constant velocity", "constant_velocity"), Row("idm", "IDM", "idm"),
             Row("pdm_closed", "PDM-Closed (reference)", "pdm_closed")]
    return rows


def pick_rows(rows: list[Row], labels: str) -> list[Row]:
    if not labels:
        return rows
    wanted = [x.strip() for x in labels.split(",") if x.strip()]
    known = [r.label for r in rows]
    unknown = [x for x in wanted if x not in known]
    if unknown:
        raise SystemExit(f"--rows: unknown row {', '.join(unknown)}; known: {', '.join(known)}")
    return [r for r in rows if r.label in wanted]


def pick_scenarios(cache: SceneCache, per_family: int, families: tuple[str, ...] = ()) -> dict[str, list[str]]:
    """The ``per_family`` lowest seeds of every family in ``cache`` (0: all; ``families``: only those), each scenario's
    first-stage scene ids in time order; scenarios in id order."""
    seeds: dict[str, set[int]] = {}
    for e in cache.entries:
        if not families or e.family in families:
            seeds.setdefault(e.family, set()).add(e.seed)
    unknown = sorted(set(families) - set(seeds))
    if unknown:
        have = ", ".join(sorted({e.family for e in cache.entries}))
        raise SystemExit(f"--families: {', '.join(unknown)} not in {cache.folder}; it has {have}")
    keep = {(f, s) for f, ss in seeds.items() for s in sorted(ss)[: per_family or None]}
    out: dict[str, list[str]] = {}
    for e in sorted(cache.entries, key=lambda e: (e.scenario_id, e.step)):
        if e.stage == 1 and (e.family, e.seed) in keep:
            out.setdefault(e.scenario_id, []).append(e.scene_id)
    return out


def prepare_scene(cache: SceneCache, scene_id: str, references: dict) -> dict[str, PreparedScene]:
    """The scene made ready to score under each preset: indexed once, with the reference ``references[preset]`` plans
    anew (as ``with_reference`` does for ``simbench eval``) where it is not None."""
    scene = cache.load(scene_id)
    index = SceneIndex.build(scene)
    out = {}
    for preset in PRESETS:
        ref = references[preset]
        scored = index if ref is None else dataclasses.replace(index, scene=with_reference(scene, ref))
        out[preset] = PreparedScene.build(scored, preset)
    return out


def score_scenario(cache: SceneCache, scene_ids: list[str], prepared: dict, row: Row) -> dict[str, list[dict]]:
    """Per preset, one eval record per scene (as ``evaluate_scenario`` writes them, without media): the row's policy
    plans the scenario's scenes in one ``plan_batch``; each plan is scored under every preset."""
    policy = make_policy(row.policy, options=row.options)
    planned = _plan_scenes(cache, scene_ids, policy)
    shift = round(cache.options.interval / STEP)
    records: dict[str, list[dict]] = {p: [] for p in PRESETS}
    for preset in PRESETS:
        previous, previous_step = None, None
        for scene_id in scene_ids:
            entry = cache._by_id[scene_id]
            record = {"scene_id": scene_id, "scenario_id": entry.scenario_id, "family": entry.family, "split": entry.split}
            try:
                for got in (prepared[scene_id], planned[scene_id]):
                    if isinstance(got, Exception):
                        raise got
                plan = planned[scene_id][1]
                consecutive = previous is not None and entry.step - previous_step == shift
                scores = score_trajectories(prepared[scene_id][preset], plan, preset,
                                            previous_states=previous[None] if consecutive else None, previous_shift=shift)
                record.update(status="ok", score=float(scores.score[0]),
                              filtered={k: float(v[0]) for k, v in scores.filtered.items()},
                              raw={k: float(v[0]) for k, v in scores.raw.items()})
                previous, previous_step = scores.states[0], entry.step
            except Exception as e:  # noqa: BLE001 - one scene's failure is its own error record, as in simbench eval
                record.update(status="error", error=f"{type(e).__name__}: {e}")
                previous = None
            records[preset].append(record)
    return records


def open_loop(cache: SceneCache, cache_dir: Path, scenarios: dict[str, list[str]], rows: list[Row], console) -> dict:
    """Per row label, per preset, the records of every scene of ``scenarios``."""
    references = {
        p: make_policy(cache.options.reference_policy, preset=p) if references_needed(cache.options, p, cache_dir) else None
        for p in PRESETS
    }
    records = {r.label: {p: [] for p in PRESETS} for r in rows}
    with Progress(console=console, transient=True) as progress:
        task = progress.add_task("open loop", total=len(scenarios))
        for scenario_id, scene_ids in scenarios.items():
            prepared = {}
            for scene_id in scene_ids:
                try:
                    prepared[scene_id] = prepare_scene(cache, scene_id, references)
                except Exception as e:  # noqa: BLE001 - that scene is an error record of every row
                    prepared[scene_id] = e
            for row in rows:
                for preset, rs in score_scenario(cache, scene_ids, prepared, row).items():
                    records[row.label][preset] += rs
            progress.advance(task)
    return records


def open_loop_figures(records: dict[str, list[dict]]) -> dict:
    """PDMS and EPDMS of one row, the means ``simbench eval`` reports (summarise_eval's overall score)."""
    v1, v2 = (summarise_eval(records[p], p)["overall"] for p in PRESETS)
    return {"pdms": v1["score"], "epdms": v2["score"], "scenes": v1["scenes"], "ok": min(v1["ok"], v2["ok"]),
            "errors": max(v1["errors"], v2["errors"]), "filtered_v1_1": v1["filtered"], "filtered_v2_2": v2["filtered"]}


def timing_observations(cache: SceneCache, scenarios: dict[str, list[str]]) -> list:
    """:data:`TIMING_BATCH` observations spread evenly over the subset's scenes."""
    ids = [s for ss in scenarios.values() for s in ss]
    picked = [ids[round(k * (len(ids) - 1) / max(TIMING_BATCH - 1, 1))] for k in range(TIMING_BATCH)]
    return [observation_from_scene(cache.load(s)) for s in picked]


def plan_latency(row: Row, observations: list) -> dict:
    """ms per plan at batch 1 (``ms_batch1``) and at batch :data:`TIMING_BATCH` (``ms_batch32``), after a warm-up of
    each; for a WAM-Flow row also ``ms_inputs``, the part of a batch-1 plan that makes the model inputs (raster,
    command, ego tokens) from the observation."""
    policy = make_policy(row.policy, options=row.options)
    singles = observations[:TIMING_SINGLES]
    for o in singles[:2]:
        plan_batch(policy, [o])
    plan_batch(policy, observations)
    one = best_of(lambda: [plan_batch(policy, [o]) for o in singles], repeat=TIMING_REPEAT) / len(singles)
    many = best_of(lambda: plan_batch(policy, observations), repeat=TIMING_REPEAT) / len(observations)
    out = {"ms_batch1": one * 1e3, "ms_batch32": many * 1e3}
    config = getattr(getattr(policy, "model", None), "config", None)
    if config is not None:
        inputs = best_of(lambda: [inputs_from_observations([o], config) for o in singles], repeat=TIMING_REPEAT)
        out["ms_inputs"] = inputs / len(singles) * 1e3
    return out


def closed_loop(row: Row, suite: str, scenario_ids: tuple[str, ...], out: Path, workers: int) -> dict:
    """The row's run of ``scenario_ids`` (a fresh run in ``out``/closed-loop/LABEL, replacing an earlier one there)."""
    folder = out / "closed-loop" / row.label
    if folder.exists():
        shutil.rmtree(folder)
    t0 = time.perf_counter()
    config = RunConfig(policy=row.policy, suite=suite, scenario_ids=scenario_ids, out=folder, workers=workers, record="none",
                       plan_references=False, policy_options=row.option_texts())
    _, summary = run_suite(config)
    overall = summary["overall"]
    means = overall["means"]
    return {"epdms": means.get("epdms"), "pdms": means.get("pdms"), "scenarios": overall["scenarios"], "ok": overall["ok"],
            "errors": overall["errors"], "wall_s": time.perf_counter() - t0, "folder": str(folder)}


def machine() -> dict:
    return {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count(), "torch_threads": torch.get_num_threads(), "torch": torch.__version__,
            "python": platform.python_version(), "load_average": list(os.getloadavg()), "unit_ms": machine_unit() * 1e3}


def _checkpoint_meta(folder: Path | None) -> dict | None:
    if folder is None or not (folder / CONFIG).is_file():
        return None
    config = json.loads((folder / CONFIG).read_text())
    return {k: config.get(k) for k in ("steps", "embedding", "objective", "data_hash", "git_revision", "trained")}


def _check_row(row: Row, observation) -> str:
    """'' if the row's policy plans ``observation``; else why not (a checkpoint that does not load, say)."""
    if row.missing:
        return row.missing
    try:
        plan_batch(make_policy(row.policy, options=row.options), [observation])
    except Exception as e:  # noqa: BLE001 - reported as the row's note
        return f"{type(e).__name__}: {e}"
    return ""


def run_study(args, console) -> dict:
    """Measure every row of ``args.rows``; the figures dict (see the module doc)."""
    start = time.perf_counter()
    wanted = pick_rows(study_rows(args), args.rows)  # an unknown label fails here, before anything is measured
    if args.torch_threads:
        torch.set_num_threads(args.torch_threads)
    stages = {}
    figures = {"version": 1, "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
               "git_revision": git_revision(), "machine": machine(), "command": " ".join(sys.argv)}
    cache_dir = Path(args.cache)
    cache = SceneCache(cache_dir)
    families = tuple(f.strip() for f in args.families.split(",") if f.strip())
    scenarios = pick_scenarios(cache, args.scenarios_per_family, families)
    if not scenarios:
        raise SystemExit(f"{cache_dir}: no scenes")
    suite_ids = () if args.no_closed_loop else load_suite(args.suite).scenario_ids[: args.closed_loop_scenarios or None]
    figures["subset"] = {"cache": str(cache_dir), "scenarios_per_family": args.scenarios_per_family, "only_families": families,
                         "families": len({cache._by_id[ids[0]].family for ids in scenarios.values()}),
                         "scenarios": len(scenarios), "scenes": sum(map(len, scenarios.values())),
                         "suite": args.suite, "closed_loop_scenarios": len(suite_ids)}
    observations = timing_observations(cache, scenarios)
    rows, skipped = [], {}
    for row in wanted:
        why = _check_row(row, observations[0])
        if why:
            skipped[row.label] = why
            console.print(f"[yellow]skipping {row.label}[/]: {why}", markup=True, highlight=False)
        else:
            rows.append(row)
    s = figures["subset"]
    console.print(f"{len(rows)} rows on {s['scenes']} scenes of {s['scenarios']} scenarios; closed loop: {len(suite_ids)} "
                  f"scenarios of {args.suite}", highlight=False)

    t0 = time.perf_counter()
    records = open_loop(cache, cache_dir, scenarios, rows, console) if rows else {}
    stages["open_loop"] = time.perf_counter() - t0
    console.print(f"open loop: {stages['open_loop']:.0f} s", highlight=False)
    t0 = time.perf_counter()
    latency = {}
    for row in rows:
        latency[row.label] = plan_latency(row, observations)
        console.print(f"  {row.label}: {latency[row.label]['ms_batch1']:.1f} ms per plan at batch 1, "
                      f"{latency[row.label]['ms_batch32']:.2f} at batch {TIMING_BATCH}", highlight=False)
    stages["timing"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    closed = {}
    for row in rows if suite_ids else ():
        closed[row.label] = closed_loop(row, args.suite, suite_ids, Path(args.out), args.closed_loop_workers)
        console.print(f"  closed loop {row.label}: EPDMS {closed[row.label]['epdms']}, {closed[row.label]['wall_s']:.0f} s",
                      highlight=False)
    stages["closed_loop"] = time.perf_counter() - t0
    stages["total"] = time.perf_counter() - start
    figures["stages_s"] = stages

    out_rows = []
    for row in wanted:
        entry = {"label": row.label, "planner": row.planner, "policy": row.policy, "steps": row.steps, "decode": row.decode,
                 "checkpoint": str(row.checkpoint) if row.checkpoint else None,
                 "checkpoint_meta": _checkpoint_meta(row.checkpoint)}
        if row.label in skipped:
            entry.update(status="skipped", note=skipped[row.label])
        else:
            entry.update(status="ok", open_loop=open_loop_figures(records[row.label]), closed_loop=closed.get(row.label),
                         **latency[row.label])
        out_rows.append(entry)
    figures["rows"] = out_rows
    # Each scene's [PDMS, EPDMS] per row (None for an error), to compare rows scene by scene.
    figures["scene_scores"] = {
        label: {a["scene_id"]: [a.get("score"), b.get("score")] for a, b in zip(rs[PRESETS[0]], rs[PRESETS[1]])}
        for label, rs in records.items()
    }
    return figures


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--cache", default="cache/test", help="scene cache for the open-loop columns and the timing")
    p.add_argument("--scenarios-per-family", type=int, default=2, help="the K lowest seeds of every family (0 = all)")
    p.add_argument("--families", default="", help="comma-separated families of the cache (default: all); for quick looks")
    p.add_argument("--suite", default="smoke", help="closed-loop suite")
    p.add_argument("--closed-loop-scenarios", type=int, default=0, help="only the first N scenarios of the suite (0 = all)")
    p.add_argument("--closed-loop-workers", type=int, default=2)
    p.add_argument("--no-closed-loop", action="store_true")
    p.add_argument("--checkpoint", help="the DFM checkpoint (default: the shipped one)")
    p.add_argument("--ar-checkpoint", help="the AR twin's checkpoint (default: the shipped one)")
    p.add_argument("--ablation-metric", help="checkpoint trained with --embedding metric")
    p.add_argument("--ablation-plain", help="checkpoint trained with --embedding plain")
    p.add_argument("--ablation-steps", type=int, default=5, help="sampler steps of the ablation rows")
    p.add_argument("--rows", default="", help="comma-separated row labels (default: all)")
    p.add_argument("--decodes", default="",
                   help="also DFM rows dfm-N-DECODE with the policy option decode=DECODE (comma-separated: mean, window)")
    p.add_argument("--torch-threads", type=int, default=1,
                   help="torch threads in this process (0 = torch's default; see the module doc)")
    p.add_argument("--out", default="runs/study-wamflow", help="figures.json and the closed-loop runs")
    p.add_argument("--json", help="where to write the figures (default: OUT/figures.json)")
    p.add_argument("--write-docs", action="store_true", help="write the table into docs/wamflow.md between its markers")
    p.add_argument("--docs", default="docs/wamflow.md")
    p.add_argument("--render", metavar="FIGURES_JSON", help="print (and with --write-docs write) a saved study; measure nothing")
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    console = Console(width=None if sys.stdout.isatty() else 150)  # a log file gets the table unwrapped
    if args.render:
        figures = json.loads(Path(args.render).read_text())
    else:
        figures = run_study(args, console)
        path = Path(args.json) if args.json else Path(args.out) / "figures.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(path, figures)
        console.print(f"figures: {path}", highlight=False)
    print_table(figures, console)
    if args.write_docs:
        write_docs(Path(args.docs), figures)
        console.print(f"table written to {args.docs}", highlight=False)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
