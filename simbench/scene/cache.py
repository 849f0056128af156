"""The scene cache: a folder of memory-mapped binary scenes with an index; reading it, and writing its files.

Layout: ``cache.json`` (format, version, options), ``index.jsonl`` (one line per scene: id,
scenario, family, seed, split, step, file), ``scenarios.jsonl`` (one line per finished scenario,
``ok`` or ``error``: what a resumed build skips) and ``scenes/<scenario>/<step>.bin``. The cache is
built from expert runs (or a policy's closed-loop runs: ``CacheOptions.driver``) by
:mod:`simbench.eval.cache_build`, or from scenes made elsewhere by
:func:`write_scene_cache`.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

from simbench.scene.binary_form import load_scene_binary, save_scene_binary
from simbench.scene.record import Scene
from simbench.states import STEP
from simbench.util.atomic_files import write_json_atomic
from simbench.util.jsonl import append_record, drop_torn_tail, read_records
from simbench.util.provenance import read_recorded_settings, refuse_other_run, scenario_set, setting_differences

FORMAT = "simbench-scene-cache"
GIVEN_REFERENCES = "given"  # the reference policy of a cache whose scenes came with their references
VERSION = 2  # 2: PDM-Closed v2 references (NAVSIM's generator, each with its own t0 pose); version 1 caches are refused


@dataclass(frozen=True, slots=True)
class CacheOptions:
    warmup: float = 2.0  # [s] before the first scene
    interval: float = 0.5  # [s] between scenes
    native_10hz: bool = False  # keep SUMO's 10 Hz actor states instead of NAVSIM's 2 Hz interpolation
    reference_policy: str = "pdm_closed"
    reference_preset: str = "navsim-v1.1"  # the preset PDM-Closed selects its proposal with
    reference_version: str = ""  # the reference policy's version that planned the references (set by the build)
    #: simbench's scenario build version and SUMO's that simulated the scenes (set by the build): a resumed build under
    #: others is refused, since their routes and networks may differ (older caches without it are not compared)
    build_version: str = ""
    two_stage_every: float = 0.0  # [s] between v2.2 two-stage groups; 0 = no second-stage scenes
    #: Who drives the ego in the runs the scenes are cut from. "expert" (SUMO's driver) gives the human log; any
    #: other policy gives on-policy scenes (DAgger's states): their ``human`` is that policy's own future, so a
    #: learner trains on their ``reference`` (PDM-Closed's plan from the state the policy reached) instead.
    driver: str = "expert"
    driver_options: tuple[str, ...] = ()  # the driver's KEY=VALUE policy options

    def __post_init__(self) -> None:
        object.__setattr__(self, "driver_options", tuple(str(o) for o in self.driver_options))  # JSON gives a list

    @property
    def on_policy(self) -> bool:
        """True when the scenes come from a policy's closed loop, not from the expert's log."""
        return self.driver != "expert"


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
            raise CacheError(
                f"{meta_path}: cache format version {meta.get('version')!r}; this simbench reads version {VERSION}: rebuild it"
            )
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
            return load_scene_binary(self.folder / entry.file)
        except FileNotFoundError:
            raise CacheError(
                f"{self.folder}: scene file {entry.file} is missing (the cache is incomplete: rebuild with --resume)"
            ) from None

    def counts(self) -> dict[tuple[str, str], int]:
        out: dict[tuple[str, str], int] = {}
        for e in self.entries:
            out[(e.split, e.family)] = out.get((e.split, e.family), 0) + 1
        return out


def read_index(path: Path) -> list[dict]:
    return read_records(path, key="scene_id")


def init_cache(
    folder: Path, options: CacheOptions, resume: bool, suite: str | None = None, scenario_ids: tuple[str, ...] = ()
) -> None:
    """Start a cache in ``folder`` (``cache.json``), or check that a resumed one was begun with the same format version,
    ``options``, ``suite`` and ``scenario_ids`` (a CacheError naming each difference)."""
    meta_path = folder / "cache.json"
    meta = {"format": FORMAT, "version": VERSION, "options": asdict(options)}
    if suite is not None:
        meta |= {"suite": suite, "scenarios": len(scenario_ids), "scenario_set": scenario_set(scenario_ids)}
    if meta_path.exists():
        if not resume:
            raise FileExistsError(
                f"{folder} already holds a cache; pass --resume to continue building it, or choose another --out"
            )
        recorded, wanted = _build_settings(read_recorded_settings(meta_path)), _build_settings(meta)
        if "suite" in recorded and recorded["suite"] != wanted["suite"]:  # other scenarios follow; the suite says it
            recorded = {k: v for k, v in recorded.items() if k not in ("scenarios", "scenario set")}
        try:
            refuse_other_run(folder, setting_differences(recorded, wanted))
        except ValueError as e:
            raise CacheError(str(e)) from None
    else:
        folder.mkdir(parents=True, exist_ok=True)
        write_json_atomic(meta_path, meta)
    for name in ("index.jsonl", "scenarios.jsonl"):
        drop_torn_tail(folder / name)


def _build_settings(meta: dict) -> dict:
    """The settings of a cache.json that shape the scenes, by the name a refused resume shows (older files have no suite)."""
    options = dict(meta.get("options")) if isinstance(meta.get("options"), dict) else {}
    if not options.get("build_version"):  # "" or absent: made before builds recorded it, not compared
        options.pop("build_version", None)
    settings = {"format version": meta.get("version"), **options}
    settings |= {"suite": meta.get("suite"), "scenarios": meta.get("scenarios"), "scenario set": meta.get("scenario_set")}
    return {k: v for k, v in settings.items() if v is not None}


def finished_scenarios(folder: Path) -> set[str]:
    return {r["scenario_id"] for r in read_records(folder / "scenarios.jsonl")}


def record_scenario(folder: Path, scenario_id: str, status: str, entries: list[dict], detail: str = "") -> None:
    for e in entries:
        append_record(folder / "index.jsonl", e)
    append_record(
        folder / "scenarios.jsonl", {"scenario_id": scenario_id, "status": status, "scenes": len(entries), "detail": detail}
    )


def write_scene_cache(
    folder: Path, scenes: list[Scene], scenario_id: str = "custom", family: str = "custom", split: str = "custom"
) -> SceneCache:
    """A cache of scenes made elsewhere (hand-written JSON scenes, converted logs): one scenario whose scenes follow
    each other ``CacheOptions.interval`` (0.5 s, NAVSIM's) apart, in the order given, so that EC compares each plan
    with the previous one. ``simbench eval`` reads it like a built cache. Every scene needs its ``reference`` plan."""
    options = CacheOptions(reference_policy=GIVEN_REFERENCES, reference_preset="")
    init_cache(Path(folder), options, resume=False)
    entries = []
    for k, scene in enumerate(scenes):
        if scene.reference is None:
            raise CacheError(
                f"scenes[{k}] ({scene.meta.scene_id!r}): no reference plan; EP is normalised by it (docs/scene-format.md)"
            )
        step = k * round(options.interval / STEP)
        relative = f"scenes/{scenario_id}/{step:04d}.bin"
        save_scene_binary(scene.validate(), Path(folder) / relative)
        entries.append(asdict(CacheEntry(scene.meta.scene_id, scenario_id, family, scene.meta.seed, split, step, relative)))
    record_scenario(Path(folder), scenario_id, "ok", entries)
    return SceneCache(folder)


__all__ = [
    "CacheEntry",
    "CacheError",
    "CacheOptions",
    "SceneCache",
    "finished_scenarios",
    "init_cache",
    "read_index",
    "record_scenario",
    "write_scene_cache",
]
