"""The resume state of a training run: ``OUT/trainer_state.safetensors``, one file written atomically.

It holds the model's weights (``model.<name>``), the AdamW moments (``optim.<param index>.<key>``), the weights'
moving average of a run with ``--ema`` (``ema.<name>``, with its update count ``ema.n_averaged``) and, in the
safetensors header's metadata, a JSON record: the step reached, the accumulated wall time, the settings and data
hash the run was started with, and the optimizer's parameter groups. safetensors and JSON rather than
``torch.save``: no pickle (loading runs no code), the same format as the checkpoint, and one file, so the
weights and the optimizer can never come from two different steps.

No RNG state is stored, because none carries over between steps: every random draw of step s (batch order,
t, x_t, the uniform source, triplets, dropout) comes from generators seeded by (seed, s) alone (see
``train.step_generator``), so a resumed run draws exactly what the straight run would have.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

STATE_FILE = "trainer_state.safetensors"
STATE_FORMAT = 1


class ResumeError(ValueError):
    """A run that cannot be resumed: names the folder and the setting that differs (or what is missing)."""


@dataclass(frozen=True)
class TrainerState:
    """``step``: optimizer steps done; ``wall_s``: training seconds over all sessions; ``settings``: what shaped
    the weights (flag name -> value); ``info``: anything else worth keeping across sessions (e.g. last losses);
    ``held_out``: the validation scenarios (sorted ids), so a resumed run trains on the same scenes whatever the
    held-out rule of the code that resumes it (None in states written before it was recorded)."""

    step: int
    wall_s: float
    data_hash: str
    settings: dict
    info: dict
    held_out: list[str] | None = None


def save_state(folder: Path, state: TrainerState, model: torch.nn.Module, optimizer: torch.optim.Optimizer,
               ema: torch.nn.Module | None = None) -> Path:
    """Write ``state``, the model's weights, the optimizer's state and the weights' moving average ``ema`` (if any)
    to ``folder/trainer_state.safetensors``."""
    tensors = {f"model.{k}": v.detach().contiguous().clone() for k, v in model.state_dict().items()}
    if ema is not None:
        tensors |= {f"ema.{k}": v.detach().contiguous().clone() for k, v in ema.state_dict().items()}
    opt = optimizer.state_dict()
    for index, per_param in opt["state"].items():
        for key, value in per_param.items():
            if not isinstance(value, torch.Tensor):
                value = torch.tensor(value)
            tensors[f"optim.{index}.{key}"] = value.detach().contiguous().clone()
    record = {
        "format": STATE_FORMAT,
        "step": state.step,
        "wall_s": state.wall_s,
        "data_hash": state.data_hash,
        "settings": state.settings,
        "info": state.info,
        "held_out": state.held_out,
        "param_groups": opt["param_groups"],
    }
    path = Path(folder) / STATE_FILE
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        save_file(tensors, tmp, metadata={"trainer_state": json.dumps(record)})
        os.replace(tmp, path)
    finally:
        Path(tmp).unlink(missing_ok=True)
    return path


def read_state(folder: Path) -> tuple[TrainerState, dict[str, torch.Tensor], list[dict]]:
    """The state, the tensors and the optimizer's parameter groups of ``folder``'s trainer state."""
    path = Path(folder) / STATE_FILE
    if not path.is_file():
        raise ResumeError(f"{path}: missing: {folder} holds no training run to resume (start one without --resume)")
    try:
        from safetensors import safe_open

        with safe_open(str(path), framework="pt") as f:
            record = json.loads((f.metadata() or {})["trainer_state"])
        tensors = load_file(str(path))
    except (OSError, KeyError, json.JSONDecodeError, SafetensorError) as e:
        raise ResumeError(f"{path}: unreadable trainer state ({type(e).__name__}: {e})") from None
    if record.get("format") != STATE_FORMAT:
        raise ResumeError(f"{path}: trainer state format {record.get('format')!r}, this version reads {STATE_FORMAT}")
    state = TrainerState(int(record["step"]), float(record["wall_s"]), record["data_hash"], record["settings"], record["info"],
                         record.get("held_out"))
    return state, tensors, record["param_groups"]


def restore(tensors: dict[str, torch.Tensor], param_groups: list[dict], model: torch.nn.Module,
            optimizer: torch.optim.Optimizer, ema: torch.nn.Module | None = None) -> None:
    """Load the saved weights into ``model``, the saved moments and groups into ``optimizer`` and the saved moving
    average into ``ema`` (a ResumeError if the state has none)."""
    model.load_state_dict({k[len("model."):]: v for k, v in tensors.items() if k.startswith("model.")}, strict=True)
    if ema is not None:
        saved = {k[len("ema."):]: v for k, v in tensors.items() if k.startswith("ema.")}
        if not saved:
            raise ResumeError("--resume: the trainer state holds no weight average (--ema), though the run has one")
        ema.load_state_dict(saved, strict=True)
    per_param: dict[int, dict] = {}
    for name, value in tensors.items():
        if name.startswith("optim."):
            _, index, key = name.split(".", 2)
            per_param.setdefault(int(index), {})[key] = value
    optimizer.load_state_dict({"state": per_param, "param_groups": param_groups})


def refuse_other_settings(folder: Path, state: TrainerState, data_hash: str, settings: dict) -> None:
    """ResumeError naming each setting (as its flag) whose value differs from the run's in ``folder``, or the data."""
    differences = [
        f"{_flag(name)} {state.settings.get(name)!r} there, {value!r} now"
        for name, value in settings.items()
        if state.settings.get(name) != value
    ]
    differences += [f"{_flag(name)} {v!r} there, absent now" for name, v in state.settings.items() if name not in settings]
    if state.data_hash != data_hash:
        differences.append(f"data hash {state.data_hash[:12]}... there, {data_hash[:12]}... now (another or a changed cache)")
    if differences:
        raise ResumeError(
            f"--resume: {folder} was trained with other settings: {'; '.join(differences)}. Resume with the same "
            "settings, or start a new run in another --out"
        )


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


__all__ = ["STATE_FILE", "ResumeError", "TrainerState", "read_state", "refuse_other_settings", "restore", "save_state"]
