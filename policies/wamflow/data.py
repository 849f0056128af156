"""The WAM-Flow training set: model inputs and targets of a scene cache's stage-1 scenes, on disk once.

The target is the human future in an expert cache, and the reference plan (PDM-Closed's) in an on-policy cache
(``CacheOptions.driver`` not the expert: scenes cut from a policy's own closed loop, DAgger's states, whose logged
future is the policy's own and no label). :func:`combine` joins several caches' sets into one.

Rasterising is the slow part (a few ms per scene), so :func:`load_training_set` computes the features once, in a
process pool, and stores them as one ``.npz`` in a features folder, named by the data hash: the sha256 of the
cache's ``cache.json`` and ``index.jsonl`` plus the feature config (raster size and resolution, tokenizer and
feature versions). A rerun, or a resumed training, loads them in seconds; a cache that grew or changed gets a new
hash and new features. Rasters are stored bit-packed (``np.packbits``: 1 bit per cell).

Scenes of one scenario are 0.5 s apart and near duplicates, so the validation slice is drawn by scenario, never
by scene (:func:`validation_mask`).
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from policies.wamflow.features import INTERVAL as HORIZON_INTERVAL
from policies.wamflow.features import TARGET_SOURCES, ModelInputs, inputs_from_observations, target_codes
from policies.wamflow.model import ModelConfig
from policies.wamflow.perturbation import Perturbations, perturbed_copy
from policies.wamflow.tokenizer import TOKENIZER_VERSION, decode
from simbench import SceneCache, exit_with_parent, observation_from_scene

FEATURES_VERSION = "1"  # bump when what is stored per scene changes
CHUNK = 32  # scenes per pool task
FEATURES_FOLDER = "wamflow-features"  # default features folder, inside the cache folder


class DataError(ValueError):
    """A cache that cannot give a training set: names the folder and what is wrong."""


@dataclass(frozen=True, slots=True)
class FeatureConfig:
    """What the stored features depend on besides the cache: raster cells and metres per cell, codebook version."""

    raster_size: int
    raster_resolution: float
    tokenizer_version: str = TOKENIZER_VERSION
    features_version: str = FEATURES_VERSION
    agent_past: int = 0  # frames before t0 of the agents' past-boxes channel (ModelConfig.agent_past; 0 = none)
    agent_margin: float = 0.0  # [m] agent boxes grown by this in the raster (ModelConfig.agent_margin)
    route_points: int = 0  # route centreline points ahead (ModelConfig.route_points; 0 = none)
    route_spacing: float = 6.0  # [m] between them (ModelConfig.route_spacing)

    @staticmethod
    def of(config: ModelConfig) -> FeatureConfig:
        return FeatureConfig(int(config.raster_size), float(config.raster_resolution), agent_past=int(config.agent_past),
                             agent_margin=float(config.agent_margin), route_points=int(config.route_points),
                             route_spacing=float(config.route_spacing))

    def hashed(self) -> dict:
        """The fields the data hash covers; ``agent_past``, ``agent_margin`` and the route points only when set, so
        that the features stored before them keep their hash."""
        values = asdict(self)
        for name in ("agent_past", "agent_margin", "route_points"):
            if not values[name]:
                del values[name]
        if "route_points" not in values:
            del values["route_spacing"]
        return values


@dataclass(frozen=True)
class TrainingSet:
    """N scenes' features. ``raster_bits`` (N, P) uint8: each scene's (C, H, W) raster (C = 5, or 6 with past
    boxes), flattened and bit-packed; ``command`` (N,) int64; ``ego`` (N, 4) int64 codes; ``route`` (N, R, 2)
    float32 ego-frame route points [m] (R = 0 without route points); ``target`` (N, 16) int64
    codes (x1, y1, ..., x8, y8, ego frame); ``target_clipped`` (N,) how many target values were clipped to
    [-100, 100] m; ``input_clipped`` the ego values clipped over all scenes. Rows are sorted by scene id."""

    data_hash: str
    scene_ids: np.ndarray  # (N,) str
    scenario_ids: np.ndarray  # (N,) str
    raster_shape: tuple[int, int, int]
    raster_bits: np.ndarray
    command: np.ndarray
    ego: np.ndarray
    target: np.ndarray
    target_clipped: np.ndarray
    input_clipped: int
    route: np.ndarray | None = None  # None: (N, 0, 2)

    def __post_init__(self) -> None:
        if self.route is None:
            object.__setattr__(self, "route", np.zeros((len(self.scene_ids), 0, 2), dtype=np.float32))

    def __len__(self) -> int:
        return len(self.scene_ids)

    def inputs(self, rows: np.ndarray) -> ModelInputs:
        """The model inputs of ``rows`` (an integer array), rasters unpacked."""
        rows = np.asarray(rows, dtype=np.int64)
        cells = int(np.prod(self.raster_shape))
        raster = np.unpackbits(self.raster_bits[rows], axis=1, count=cells).reshape(len(rows), *self.raster_shape)
        return ModelInputs(raster, self.command[rows], self.ego[rows], self.route[rows])

    def clip_report(self) -> str:
        scenes = int((self.target_clipped > 0).sum())
        return (
            f"clipped to [-100, 100]: {int(self.target_clipped.sum())} target values in {scenes} of {len(self)} scenes, "
            f"{self.input_clipped} ego input values"
        )


def data_hash(folder: Path, config: FeatureConfig, variant: str | None = None) -> str:
    """sha256 (hex) of the cache's ``cache.json`` and ``index.jsonl`` contents and ``config``, and of ``variant``
    (another target than the cache's own, or perturbed copies) where there is one, so that a set of the cache's own
    scenes and targets keeps the hash it always had."""
    folder = Path(folder)
    h = hashlib.sha256()
    for name in ("cache.json", "index.jsonl"):
        content = (folder / name).read_bytes()
        h.update(f"{name}:{len(content)}:".encode())
        h.update(content)
    h.update(json.dumps(config.hashed(), sort_keys=True).encode())
    if variant is not None:
        h.update(f"target:{variant}".encode())  # "target:" as the first variant wrote it: stored features keep their names
    return h.hexdigest()


def open_cache(folder: Path) -> SceneCache:
    """The scene cache at ``folder``, or a DataError naming the path (missing, not a cache, corrupt)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise DataError(f"{folder}: no such folder (expected a scene cache built by 'simbench cache build')")
    try:
        return SceneCache(folder)
    except ValueError as e:
        raise DataError(str(e)) from None


def load_training_set(
    folder: Path,
    config: FeatureConfig,
    features_folder: Path | None = None,
    workers: int = 2,
    progress: Callable[[int, int], None] | None = None,
    target: str | None = None,
    perturbations: Perturbations | None = None,
) -> TrainingSet:
    """The training set of the stage-1 scenes of the cache at ``folder``: read from ``features_folder`` (default
    ``folder/wamflow-features``) when its data hash is there, else computed with ``workers`` processes (<= 1: in
    this process) and stored there. ``progress(done, total)`` is called as scenes are done. ``target``: "human" or
    "reference" for every scene, in place of the cache's own (:func:`target_source`). ``perturbations``: the set is
    instead of each scene's ``copies`` perturbed copies, labelled with their recoveries
    (:mod:`policies.wamflow.perturbation`; an expert cache's scenes only)."""
    cache = open_cache(folder)
    if target is not None and target not in TARGET_SOURCES:
        raise DataError(f"target: expected one of {TARGET_SOURCES}, got {target!r}")
    source = target_source(cache) if target is None else target
    if perturbations is not None and source != "human":
        raise DataError(f"{cache.folder}: perturbed copies recover to the human future; this cache's targets are the "
                        f"{source} plans (an on-policy cache, or target='reference')")
    variant = None if source == target_source(cache) else source
    if perturbations is not None:
        variant = json.dumps({"perturbations": asdict(perturbations)}, sort_keys=True)
    digest = data_hash(cache.folder, config, variant)
    store = Path(features_folder or cache.folder / FEATURES_FOLDER) / f"{digest[:24]}.npz"
    if store.exists():
        return _read_store(store, digest)
    entries = sorted((e for e in cache.entries if e.stage == 1), key=lambda e: e.scene_id)
    if not entries:
        raise DataError(f"{cache.folder}: no stage-1 scenes in the cache ({len(cache.entries)} scenes in all)")
    ids = [e.scene_id for e in entries]
    parts = _compute(cache.folder, ids, config, source, workers, progress, perturbations)
    copies = 1 if perturbations is None else perturbations.copies
    data = TrainingSet(
        data_hash=digest,
        scene_ids=np.array([i if perturbations is None else f"{i}~p{k}" for i in ids for k in range(copies)]),
        scenario_ids=np.array([e.scenario_id for e in entries for _ in range(copies)]),
        raster_shape=parts[0]["raster_shape"],
        raster_bits=np.concatenate([p["raster_bits"] for p in parts]),
        command=np.concatenate([p["command"] for p in parts]),
        ego=np.concatenate([p["ego"] for p in parts]),
        route=np.concatenate([p["route"] for p in parts]),
        target=np.concatenate([p["target"] for p in parts]),
        target_clipped=np.concatenate([p["target_clipped"] for p in parts]),
        input_clipped=sum(p["input_clipped"] for p in parts),
    )
    _write_store(store, data)
    return data


def target_source(cache: SceneCache) -> str:
    """"human" for an expert cache, "reference" for an on-policy one (see the module docstring)."""
    return "reference" if cache.options.on_policy else "human"


def combine(sets: Sequence[TrainingSet]) -> TrainingSet:
    """One training set of ``sets`` in order (rows of the first first); one set is returned as it is. The data hash
    is the sha256 of the sets' hashes. Scene ids may repeat across sets (the same scenario driven by the expert and
    by a policy), so rows are told apart by position; scenario ids keep the validation split by scenario."""
    if not sets:
        raise DataError("combine: expected at least one training set, got none")
    if len(sets) == 1:
        return sets[0]
    shapes = {s.raster_shape for s in sets}
    if len(shapes) > 1:
        raise DataError(f"combine: the sets' rasters differ in shape ({sorted(shapes)}): build them with one config")
    digest = hashlib.sha256(":".join(s.data_hash for s in sets).encode()).hexdigest()
    joined = {k: np.concatenate([getattr(s, k) for s in sets]) for k in _ARRAYS}
    return TrainingSet(digest, raster_shape=sets[0].raster_shape, input_clipped=sum(s.input_clipped for s in sets), **joined)


#: A scene "slows" when its human future covers less than this share of the constant-speed distance in its 4 s...
SLOWING_SHARE = 0.75
#: ... from above this speed [m/s] (a crawling ego's distance is all rounding).
SLOWING_FROM = 2.0


def slowing_rows(data: TrainingSet) -> np.ndarray:
    """(N,) bool: the rows whose target (the human future, or a recovery) slows down: its last waypoint's x lies
    below :data:`SLOWING_SHARE` of the distance at the current speed vx, from vx above :data:`SLOWING_FROM`. On the
    `train` suite about a fifth of the scenes (none in stationary_lead, whose expert always overtakes)."""
    vx = np.asarray(decode(data.ego[:, 0], name="ego vx"), dtype=np.float64)
    horizon = data.target.shape[1] // 2 * HORIZON_INTERVAL
    last_x = np.asarray(decode(data.target[:, -2], name="target x"), dtype=np.float64)
    return (vx > SLOWING_FROM) & (last_x < SLOWING_SHARE * horizon * vx)


def validation_mask(scenario_ids: np.ndarray, fraction: float) -> np.ndarray:
    """(N,) bool: the rows whose scenario is held out. A scenario is held out when a stable hash of its id (sha256,
    as a number in [0, 1)) is below ``fraction``, so the draw does not depend on the cache's order or size; with
    ``fraction`` > 0 and two or more scenarios at least one is held out and at least one is kept. (Not stratified
    by family: on the train suite, 0.1 holds out 73 of 600 scenarios, 2 to 11 per family.)"""
    if not 0.0 <= fraction < 1.0:
        raise ValueError(f"val_fraction: expected a number in [0, 1), got {fraction}")
    names = sorted(set(scenario_ids.tolist()))
    u = np.array([int(hashlib.sha256(n.encode()).hexdigest()[:13], 16) / 16**13 for n in names])
    held = u < fraction
    if fraction > 0 and len(names) >= 2:
        held[np.argmin(u)] = True
        if held.all():
            held[np.argmax(u)] = False
    return np.isin(scenario_ids, np.array(names)[held])


# --- computing and storing -------------------------------------------------------------------------------------


def _compute(folder: Path, ids: list[str], config: FeatureConfig, source: str, workers: int, progress,
             perturbations: Perturbations | None = None) -> list[dict]:
    chunks = [ids[i : i + CHUNK] for i in range(0, len(ids), CHUNK)]
    parts, done, total = [], 0, len(ids) * (1 if perturbations is None else perturbations.copies)
    if workers <= 1 or len(chunks) == 1:
        results = (_chunk_features(folder, c, config, source, perturbations) for c in chunks)
        for part in results:
            parts.append(part)
            done += len(part["command"])
            if progress:
                progress(done, total)
        return parts
    # spawn: the parent has torch's thread pools running; a forked child must not inherit them. exit_with_parent: a
    # training killed mid-features would otherwise leave its workers behind, idle, for good.
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"), initializer=exit_with_parent) as pool:
        n = len(chunks)
        for part in pool.map(_chunk_features, [folder] * n, chunks, [config] * n, [source] * n, [perturbations] * n):
            parts.append(part)
            done += len(part["command"])
            if progress:
                progress(done, total)
    return parts


def _chunk_features(folder: Path, scene_ids: Sequence[str], config: FeatureConfig, source: str = "human",
                    perturbations: Perturbations | None = None) -> dict:
    """The features of some scenes of one cache (a pool task): packed rasters, command, ego, ``source`` target codes;
    with ``perturbations``, of each scene's perturbed copies in its place (scene after scene, copy after copy)."""
    cache = SceneCache(folder)
    model_config = ModelConfig(raster_size=config.raster_size, raster_resolution=config.raster_resolution,
                               agent_past=config.agent_past, agent_margin=config.agent_margin,
                               route_points=config.route_points, route_spacing=config.route_spacing)
    scenes = [cache.load(s) for s in scene_ids]
    if perturbations is not None:
        scenes = [perturbed_copy(s, k, perturbations) for s in scenes for k in range(perturbations.copies)]
        scene_ids = [s.meta.scene_id for s in scenes]
    inputs, input_clipped = inputs_from_observations([observation_from_scene(s) for s in scenes], model_config)
    targets, clipped = [], []
    for scene_id, scene in zip(scene_ids, scenes):
        try:
            codes, n = target_codes(scene, source)
        except ValueError as e:
            raise DataError(f"{folder}: scene {scene_id}: {e}") from None
        targets.append(codes)
        clipped.append(n)
    raster = inputs.raster.reshape(len(scenes), -1)
    return {
        "raster_shape": tuple(int(d) for d in inputs.raster.shape[1:]),
        "raster_bits": np.packbits(raster, axis=1),
        "command": inputs.command,
        "ego": inputs.ego,
        "route": inputs.route,
        "target": np.stack(targets).astype(np.int64),
        "target_clipped": np.array(clipped, dtype=np.int32),
        "input_clipped": int(input_clipped),
    }


_ARRAYS = ("scene_ids", "scenario_ids", "raster_bits", "command", "ego", "route", "target", "target_clipped")
_OPTIONAL = ("route",)  # absent from the stores written before it (their sets have no route points)


def _write_store(path: Path, data: TrainingSet) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = {"data_hash": data.data_hash, "raster_shape": list(data.raster_shape), "input_clipped": data.input_clipped}
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, meta=np.array(json.dumps(meta)), **{k: getattr(data, k) for k in _ARRAYS})
        os.chmod(tmp, 0o644)  # mkstemp's 0600 would hide the shared features from other users
        os.replace(tmp, path)
    finally:
        Path(tmp).unlink(missing_ok=True)


def _read_store(path: Path, digest: str) -> TrainingSet:
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            arrays = {k: z[k] for k in _ARRAYS if k in z.files or k not in _OPTIONAL}
    except (OSError, ValueError, KeyError) as e:
        raise DataError(f"{path}: corrupt features file ({e}); delete it to recompute") from None
    if meta.get("data_hash") != digest:
        raise DataError(f"{path}: holds features of data hash {meta.get('data_hash')!r}, expected {digest!r}; delete it")
    return TrainingSet(digest, raster_shape=tuple(meta["raster_shape"]), input_clipped=int(meta["input_clipped"]), **arrays)


__all__ = [
    "FEATURES_FOLDER",
    "FEATURES_VERSION",
    "DataError",
    "FeatureConfig",
    "TrainingSet",
    "combine",
    "data_hash",
    "load_training_set",
    "open_cache",
    "slowing_rows",
    "target_source",
    "validation_mask",
]
