"""Building the scene cache (:mod:`simbench.scene.cache`) from expert runs, one worker per scenario.

Layout: ``cache.json`` (format, version, options), ``index.jsonl`` (one line per scene: id,
scenario, family, seed, split, step, file), ``scenarios.jsonl`` (one line per finished scenario,
``ok`` or ``error``: what a resumed build skips) and ``scenes/<scenario>/<step>.bin``. Lines are
appended atomically as each scenario finishes (see :mod:`simbench.util.jsonl`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import asdict
from pathlib import Path

from simbench.eval.closed_loop import check_scenarios
from simbench.eval.two_stage import PERTURBATIONS, SECOND_STAGE_DELAY
from simbench.policy import load_policy, make_policy, parse_policy_options
from simbench.scene import perturbed_scene
from simbench.scene.binary_form import save_scene_binary
from simbench.scene.cache import CacheEntry, CacheOptions, finished_scenarios, init_cache, read_index, record_scenario
from simbench.sim.episode import run_episode
from simbench.sim.log_scenes import scene_from_log, scene_steps, with_reference
from simbench.sim.suites import load_scenario, parse_scenario_id
from simbench.sim.sumo_build import BUILD_VERSION, build, sumo_version
from simbench.states import STEP
from simbench.util.jsonl import read_records
from simbench.util.workers import WorkerPool


def build_scenario_scenes(scenario_id: str, folder: str, options: dict, split: str) -> list[dict]:
    """Worker side: the driver's run of one scenario (the expert's unless ``options`` name another), its scenes with
    PDM-Closed references, written to ``folder``."""
    opts = CacheOptions(**options)
    spec, spec_dir = load_scenario(scenario_id)
    log = run_episode(build(spec, spec_dir), make_driver(opts))
    reference = (
        make_policy(opts.reference_policy, preset=opts.reference_preset)
        if opts.reference_policy == "pdm_closed"
        else make_policy(opts.reference_policy)
    )
    family, seed = parse_scenario_id(scenario_id)
    out = Path(folder) / "scenes" / scenario_id
    out.mkdir(parents=True, exist_ok=True)
    entries = []
    steps = scene_steps(log, opts.warmup, opts.interval)
    for step in steps:
        scene = with_reference(scene_from_log(log, step, opts.native_10hz), reference).validate()
        relative = f"scenes/{scenario_id}/{step:04d}.bin"
        save_scene_binary(scene, Path(folder) / relative)
        entries.append(asdict(CacheEntry(scene.meta.scene_id, scenario_id, family, seed, split, step, relative)))
    if opts.two_stage_every > 0:
        entries += _second_stage(log, steps, opts, reference, Path(folder), scenario_id, family, seed, split)
    return entries


def make_driver(options: CacheOptions):
    """The policy that drives the ego in a cache's runs, with its options."""
    return make_policy(options.driver, driver_options(options))


def driver_options(options: CacheOptions):
    """The driver's parsed options (an unknown driver is a ValueError, a bad option a PolicyOptionError naming it)."""
    return parse_policy_options(load_policy(options.driver), options.driver_options)


def _second_stage(log, steps, opts: CacheOptions, reference, folder: Path, scenario_id, family, seed, split) -> list[dict]:
    """Second-stage scenes for groups every ``two_stage_every`` seconds (see simbench.eval.two_stage)."""
    every = max(int(round(opts.two_stage_every / STEP)), 1)
    gap = int(round(opts.interval / STEP))
    last = len(log.ego_states) - 1
    entries = []
    for k in steps:
        if (k - steps[0]) % every or k - gap not in steps or k + SECOND_STAGE_DELAY > last:
            continue
        group = f"{scenario_id}@{k:04d}"
        for role, start in (("now", k + SECOND_STAGE_DELAY), ("prev", k - gap + SECOND_STAGE_DELAY)):
            base = scene_from_log(log, start, opts.native_10hz)
            for i, perturbation in enumerate(PERTURBATIONS):
                scene = with_reference(perturbed_scene(base, perturbation, i), reference).validate()
                relative = f"scenes/{scenario_id}/{k:04d}-{role}-{i:02d}.bin"
                save_scene_binary(scene, folder / relative)
                entries.append(
                    asdict(
                        CacheEntry(
                            f"{group}/{role}{i:02d}",
                            scenario_id,
                            family,
                            seed,
                            split,
                            start,
                            relative,
                            stage=2,
                            group=group,
                            role=role,
                            pair=i,
                        )
                    )
                )
    return entries


def build_cache(
    scenario_ids: tuple[str, ...],
    split: str,
    folder: Path,
    options: CacheOptions,
    workers: int = 1,
    resume: bool = False,
    on_result=None,
    on_resume=None,
) -> dict:
    """Build (or resume building) a cache of ``scenario_ids``; returns the counts of finished scenarios and scenes.

    ``on_result(scenario_id, status, entries or error)`` as each scenario finishes; ``on_resume(scenarios_done,
    scenes_done)`` once, first, with what a resumed build already has. The reference policy's version is recorded
    in the options, so that an evaluation refuses references an older planner made, and so are simbench's scenario
    build version and SUMO's, so that a resume under others is refused rather than mixing two builds' scenes.
    """
    options = dataclasses.replace(options, reference_version=load_policy(options.reference_policy).version,
                                  build_version=f"{BUILD_VERSION} (SUMO {sumo_version()})")
    driver_options(options)  # a bad driver fails here, once, not in every worker
    check_scenarios(scenario_ids)
    init_cache(folder, options, resume, split, scenario_ids)
    done = finished_scenarios(folder)
    todo = [s for s in scenario_ids if s not in done]
    if on_resume:
        on_resume(len(scenario_ids) - len(todo), len(read_index(folder / "index.jsonl")))
    pool = WorkerPool(build_scenario_scenes, workers)
    for scenario_id, status, value in pool.run([(s, (s, str(folder), asdict(options), split)) for s in todo]):
        if status == "ok":
            record_scenario(folder, scenario_id, "ok", value)
        else:
            record_scenario(folder, scenario_id, "error", [], value)
        if on_result:
            on_result(scenario_id, status, value)
    records = read_records(folder / "scenarios.jsonl")
    return {
        "scenarios": len(records),
        "errors": sum(r["status"] != "ok" for r in records),
        "scenes": len(read_index(folder / "index.jsonl")),
    }
