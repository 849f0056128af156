"""WAM-Flow checkpoints: a folder with ``model.safetensors`` (the weights, float32) and ``config.json``.

``config.json`` carries what a checkpoint needs to be read back and trusted::

    {"format": 1, "model": {ModelConfig fields}, "tokenizer_version": "1", "objective": "dfm" | "ar",
     "data_hash": "...", "git_revision": "...", "steps": 1200, "embedding": "metric" | "plain",
     "trained": {...}, ..., "weights_dtype": "float32", "weights_sha256": "..."}

The weights are stored in float32: the numeric embedding is the sampler's metric, and neighbouring codes
(0.01 apart) differ by little in it; float16's three significant digits would blur them. The default
config's file is about 9 MB.

Both files are written atomically (a temporary file in the folder, then ``os.replace``), weights first;
``weights_sha256`` ties the pair together, so a folder left between the two writes, or weights copied from
another checkpoint, is refused. Every way a checkpoint can be wrong (missing, corrupt, another format or
tokenizer version, a config that does not match the weights) is a :class:`CheckpointError` naming the file and
what differs, never a torch traceback.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path

import torch
from safetensors.torch import load as load_safetensors
from safetensors.torch import save as save_safetensors

from policies.wamflow.model import ModelConfig, WamFlowModel
from policies.wamflow.tokenizer import TOKENIZER_VERSION

CHECKPOINT_FORMAT = 1
WEIGHTS, CONFIG = "model.safetensors", "config.json"
CHECKPOINTS = Path(__file__).resolve().parent / "checkpoints"
#: The shipped checkpoints, by objective (trained with ``simbench train wamflow``).
DEFAULT_CHECKPOINTS = {"dfm": CHECKPOINTS / "wamflow-default", "ar": CHECKPOINTS / "wamflow_ar-default"}
EMBEDDINGS = ("metric", "plain")
#: What a caller of :func:`save_checkpoint` must say about the training (the rest of ``config.json`` comes from the model).
REQUIRED_META = ("data_hash", "git_revision", "steps", "embedding")
_FROM_MODEL = ("format", "model", "tokenizer_version", "objective", "weights_dtype", "weights_sha256")


class CheckpointError(ValueError):
    """A checkpoint that cannot be loaded: names the file and what is missing or differs."""


def save_checkpoint(folder: Path, model: WamFlowModel, meta: dict) -> Path:
    """Write ``model`` and ``meta`` (JSON-serialisable; at least :data:`REQUIRED_META`) to ``folder``; returns it."""
    missing = [k for k in REQUIRED_META if k not in meta]
    if missing:
        raise ValueError(f"save_checkpoint: meta lacks {missing} (needs {', '.join(REQUIRED_META)})")
    if meta["embedding"] not in EMBEDDINGS:
        raise ValueError(f"save_checkpoint: meta['embedding']: expected one of {EMBEDDINGS}, got {meta['embedding']!r}")
    if isinstance(meta["steps"], bool) or not isinstance(meta["steps"], int) or meta["steps"] < 0:
        raise ValueError(f"save_checkpoint: meta['steps']: expected an integer >= 0, got {meta['steps']!r}")
    if meta.get("objective", model.config.objective) != model.config.objective:
        raise ValueError(f"save_checkpoint: meta['objective'] is {meta['objective']!r}, "
                         f"the model's is {model.config.objective!r}")
    reserved = sorted(set(meta) & set(_FROM_MODEL) - {"objective"})
    if reserved:
        raise ValueError(f"save_checkpoint: meta may not set {reserved}: they come from the model")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    tensors = {k: v.detach().to("cpu", torch.float32).contiguous() for k, v in model.state_dict().items()}
    blob = save_safetensors(tensors, metadata={"format": str(CHECKPOINT_FORMAT)})
    config = {
        "format": CHECKPOINT_FORMAT,
        "model": model.config.to_dict(),
        "tokenizer_version": TOKENIZER_VERSION,
        "objective": model.config.objective,
        **{k: v for k, v in meta.items() if k != "objective"},
        "weights_dtype": "float32",
        "weights_sha256": hashlib.sha256(blob).hexdigest(),
    }
    try:
        text = json.dumps(config, indent=2, allow_nan=False) + "\n"
    except (TypeError, ValueError) as e:
        raise ValueError(f"save_checkpoint: meta is not JSON-serialisable ({e})") from None
    _write_atomic(folder / WEIGHTS, blob)
    _write_atomic(folder / CONFIG, text.encode())
    return folder


def _write_atomic(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_config(folder: Path) -> dict:
    """``folder/config.json``, checked for format, tokenizer version, model config and objective."""
    folder = Path(folder)
    if not folder.is_dir():
        raise CheckpointError(f"{folder}: no such checkpoint folder")
    path = folder / CONFIG
    if not path.is_file():
        raise CheckpointError(f"{path}: missing (a checkpoint folder holds {CONFIG} and {WEIGHTS})")
    try:
        config = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise CheckpointError(f"{path}: unreadable or not JSON ({e})") from None
    if not isinstance(config, dict):
        raise CheckpointError(f"{path}: expected a JSON object, got {type(config).__name__}")
    if config.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: checkpoint format {config.get('format')!r}, "
                              f"this version reads format {CHECKPOINT_FORMAT}")
    if config.get("tokenizer_version") != TOKENIZER_VERSION:
        raise CheckpointError(f"{path}: tokenizer version {config.get('tokenizer_version')!r}, "
                              f"this version's tokenizer is {TOKENIZER_VERSION!r}")
    try:
        model_config = ModelConfig.from_dict(config.get("model"))
    except (TypeError, ValueError) as e:
        raise CheckpointError(f"{path}: 'model': {e}") from None
    if config.get("objective") != model_config.objective:
        raise CheckpointError(f"{path}: objective {config.get('objective')!r} differs from the model config's "
                              f"{model_config.objective!r}")
    for key in ("weights_sha256",) + REQUIRED_META:
        if key not in config:
            raise CheckpointError(f"{path}: missing {key!r}")
    return config


def load_checkpoint(folder: Path, device: str | torch.device = "cpu") -> tuple[WamFlowModel, dict]:
    """The model of ``folder`` in eval mode on ``device``, and its ``config.json`` (as a dict)."""
    folder = Path(folder)
    config = read_config(folder)
    path = folder / WEIGHTS
    try:
        blob = path.read_bytes()
    except FileNotFoundError:
        raise CheckpointError(f"{path}: missing (its {CONFIG} is there)") from None
    except OSError as e:
        raise CheckpointError(f"{path}: unreadable ({e})") from None
    digest = hashlib.sha256(blob).hexdigest()
    if digest != config["weights_sha256"]:
        raise CheckpointError(f"{path}: sha256 {digest[:12]}... differs from {CONFIG}'s weights_sha256 "
                              f"{str(config['weights_sha256'])[:12]}... (corrupt, or not this config's weights)")
    try:
        tensors = load_safetensors(blob)
    except Exception as e:  # noqa: BLE001 - safetensors raises its own error types for corrupt files
        raise CheckpointError(f"{path}: not a readable safetensors file ({type(e).__name__}: {e})") from None
    with torch.random.fork_rng(devices=[]):  # building the model must not move the caller's RNG
        model = WamFlowModel(ModelConfig.from_dict(config["model"]))
    _check_tensors(path, tensors, model)
    model.load_state_dict(tensors, strict=True)
    return model.to(device).eval(), config


def _check_tensors(path: Path, tensors: dict[str, torch.Tensor], model: WamFlowModel) -> None:
    expected = model.state_dict()
    missing, unexpected = sorted(set(expected) - set(tensors)), sorted(set(tensors) - set(expected))
    if missing or unexpected:
        raise CheckpointError(f"{path}: tensors do not match {CONFIG}'s model: "
                              f"missing {missing[:5]}, unexpected {unexpected[:5]}")
    for name, want in expected.items():
        got = tensors[name]
        if tuple(got.shape) != tuple(want.shape):
            raise CheckpointError(f"{path}: {name} has shape {tuple(got.shape)}, {CONFIG}'s model needs {tuple(want.shape)}")
        if not got.is_floating_point():
            raise CheckpointError(f"{path}: {name} is {got.dtype}, expected floating point")
        if not torch.isfinite(got).all():
            raise CheckpointError(f"{path}: {name} holds non-finite values")
