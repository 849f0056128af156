"""The scene cache: a folder of memory-mapped binary scenes with an index, built from expert runs.

Layout: ``cache.json`` (format, version, options), ``index.jsonl`` (one line per scene: id,
scenario, family, seed, split, step, file), ``scenarios.jsonl`` (one line per finished scenario,
``ok`` or ``error``: what a resumed build skips) and ``scenes/<scenario>/<step>.bin``. Lines are
appended atomically as each scenario finishes (see :mod:`simbench.results`).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

from simbench.results import append_record, drop_torn_tail, read_records, write_json_atomic
from simbench.scene import AGENT_STEP, Scene
from simbench.scene_binary import load_scene, save_scene

FORMAT = "simbench-scene-cache"
VERSION = 1


@dataclass(frozen=True, slots=True)
class CacheOptions:
    warmup: float = 2.0  # [s] before the first scene
    interval: float = 0.5  # [s] between scenes
    native_10hz: bool = False  # keep SUMO's 10 Hz actor states instead of NAVSIM's 2 Hz interpolation
    reference_policy: str = "pdm_closed"
    reference_preset: str = "navsim-v1.1"  # the preset PDM-Closed selects its proposal with
    two_stage_every: float = 0.0  # [s] between v2.2 two-stage groups; 0 = no second-stage scenes


class CacheError(ValueError):
    pass


@dataclass(frozen=True, slots=True)
class CacheEntry:
    """One cached scene. Second-stage scenes (``stage`` 2) belong to the group of first-stage scene
    ``group`` as ``role`` ``now`` (from t0 + 4 s) or ``prev`` (from t0 + 3.5 s), perturbation ``pair``."""

    scene_id: str
    scenario_id: str
    family: str
    seed: int
    split: str
    step: int
    file: str
    stage: int = 1
    group: str = ""
    role: str = ""
    pair: int = -1


class SceneCache:
    """A built cache opened for reading. ``load(scene_id)`` maps one scene (well under a millisecond)."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        meta_path = self.folder / "cache.json"
        if not meta_path.exists():
            raise CacheError(f"{self.folder}: not a scene cache (no cache.json); build one with 'simbench cache build'")
        try:
            meta = json.loads(meta_path.read_text())
        except json.JSONDecodeError as e:
            raise CacheError(f"{meta_path}: corrupt ({e.msg})") from None
        if meta.get("format") != FORMAT:
            raise CacheError(f"{meta_path}: expected format {FORMAT!r}, got {meta.get('format')!r}")
        if meta.get("version") != VERSION:
            raise CacheError(f"{meta_path}: cache format version {meta.get('version')!r}; this simbench reads version {VERSION}: rebuild it")
        self.options = CacheOptions(**meta["options"])
        self.entries = [CacheEntry(**r) for r in read_index(self.folder / "index.jsonl")]
        self._by_id = {e.scene_id: e for e in self.entries}

    def __len__(self) -> int:
        return len(self.entries)

    def load(self, scene_id: str) -> Scene:
        entry = self._by_id.get(scene_id)
        if entry is None:
            raise CacheError(f"{self.folder}: unknown scene id {scene_id!r} ({len(self.entries)} scenes in the cache)")
        try:
            return load_scene(self.folder / entry.file)
        except FileNotFoundError:
            raise CacheError(f"{self.folder}: scene file {entry.file} is missing (the cache is incomplete: rebuild with --resume)") from None

    def counts(self) -> dict[tuple[str, str], int]:
        out: dict[tuple[str, str], int] = {}
        for e in self.entries:
            out[(e.split, e.family)] = out.get((e.split, e.family), 0) + 1
        return out


def read_index(path: Path) -> list[dict]:
    return read_records(path, key="scene_id")


def init_cache(folder: Path, options: CacheOptions, resume: bool) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    meta_path = folder / "cache.json"
    if meta_path.exists():
        existing = json.loads(meta_path.read_text())
        if not resume:
            raise FileExistsError(f"{folder} already holds a cache; pass --resume to continue building it, or choose another --out")
        if existing.get("version") != VERSION or existing.get("options") != asdict(options):
            raise CacheError(f"{folder}: built with other options or version ({existing.get('options')}); use another --out")
    else:
        write_json_atomic(meta_path, {"format": FORMAT, "version": VERSION, "options": asdict(options)})
    for name in ("index.jsonl", "scenarios.jsonl"):
        drop_torn_tail(folder / name)


def finished_scenarios(folder: Path) -> set[str]:
    return {r["scenario_id"] for r in read_records(folder / "scenarios.jsonl")}


def record_scenario(folder: Path, scenario_id: str, status: str, entries: list[dict], detail: str = "") -> None:
    for e in entries:
        append_record(folder / "index.jsonl", e)
    append_record(folder / "scenarios.jsonl", {"scenario_id": scenario_id, "status": status, "scenes": len(entries), "detail": detail})


def build_scenario_scenes(scenario_id: str, folder: str, options: dict, split: str) -> list[dict]:
    """Worker side: the expert run of one scenario, its scenes with PDM-Closed references, written to ``folder``."""
    from simbench.episode import run_episode
    from simbench.log_scenes import scene_from_log, scene_steps, with_reference
    from simbench.policy import make_policy
    from simbench.suites import load_scenario, parse_scenario_id
    from simbench.sumo_build import build

    opts = CacheOptions(**options)
    spec, spec_dir = load_scenario(scenario_id)
    log = run_episode(build(spec, spec_dir), make_policy("expert"))
    reference = make_policy(opts.reference_policy, preset=opts.reference_preset) if opts.reference_policy == "pdm_closed" else make_policy(opts.reference_policy)
    family, seed = parse_scenario_id(scenario_id)
    out = Path(folder) / "scenes" / scenario_id
    out.mkdir(parents=True, exist_ok=True)
    entries = []
    steps = scene_steps(log, opts.warmup, opts.interval)
    for step in steps:
        scene = with_reference(scene_from_log(log, step, opts.native_10hz), reference).validate()
        relative = f"scenes/{scenario_id}/{step:04d}.bin"
        save_scene(scene, Path(folder) / relative)
        entries.append(asdict(CacheEntry(scene.meta.scene_id, scenario_id, family, seed, split, step, relative)))
    if opts.two_stage_every > 0:
        entries += _second_stage(log, steps, opts, reference, Path(folder), scenario_id, family, seed, split)
    return entries


def _second_stage(log, steps, opts: CacheOptions, reference, folder: Path, scenario_id, family, seed, split) -> list[dict]:
    """Second-stage scenes for groups every ``two_stage_every`` seconds (see simbench.two_stage)."""
    from simbench.log_scenes import scene_from_log, with_reference
    from simbench.two_stage import PERTURBATIONS, SECOND_STAGE_DELAY, perturbed_scene

    every = max(int(round(opts.two_stage_every / AGENT_STEP)), 1)
    gap = int(round(opts.interval / AGENT_STEP))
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
                save_scene(scene, folder / relative)
                entries.append(asdict(CacheEntry(f"{group}/{role}{i:02d}", scenario_id, family, seed, split, start, relative,
                                                 stage=2, group=group, role=role, pair=i)))
    return entries


def build_cache(scenario_ids: tuple[str, ...], split: str, folder: Path, options: CacheOptions, workers: int = 1,
                resume: bool = False, on_result=None, on_resume=None) -> dict:
    """Build (or resume building) a cache of ``scenario_ids``; returns the counts of finished scenarios and scenes.

    ``on_result(scenario_id, status, entries or error)`` as each scenario finishes; ``on_resume(scenarios_done,
    scenes_done)`` once, first, with what a resumed build already has.
    """
    from simbench.workers import WorkerPool

    init_cache(folder, options, resume)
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
    return {"scenarios": len(records), "errors": sum(r["status"] != "ok" for r in records),
            "scenes": len(read_index(folder / "index.jsonl"))}
