"""The simbench policies ``wamflow`` (discrete flow matching, the CTMC Euler sampler) and ``wamflow_ar`` (its
autoregressive twin, KV-cached left-to-right decoding).

Observation -> :func:`~policies.wamflow.features.inputs_from_observations` -> n sampler steps (or 16 decoding
steps) -> 16 numeric codes -> :func:`~policies.wamflow.features.poses_from_codes` -> Trajectory (rear axle, ego
frame at t0, 8 poses at 0.5 s). ``plan_batch`` plans many observations in one forward pass per step, in chunks of
``batch_size``.

Seeding: each plan draws from its own ``torch.Generator``, seeded by :func:`plan_seed` from the episode's
``policy_seed`` (``simbench run --seed``), the observation's scenario id and time; so a plan depends neither on the
other observations of a batch nor on earlier plans. At temperature 0 (the default, the paper's greedy x1) the
seed only sets the sampler's initial noise and jump draws.

Threads: in a worker process (``multiprocessing.parent_process()`` is set) torch runs on 1 thread unless
``threads`` says otherwise, so that N workers do not start N x cores threads; in the main process torch's default
stands unless ``threads`` is set.
"""

from __future__ import annotations

import hashlib
import math
import multiprocessing
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import torch

from policies.wamflow.checkpoint import CONFIG, DEFAULT_CHECKPOINTS, WEIGHTS, CheckpointError, load_checkpoint
from policies.wamflow.features import INTERVAL, inputs_from_observations, poses_from_codes
from policies.wamflow.model import WamFlowModel
from policies.wamflow.path import MetricPath
from policies.wamflow.sampler import DECODES, EulerSampler
from simbench import Observation, ScenarioInfo, Trajectory

MAX_STEPS = 10


def _check_common(options, kind: str) -> None:
    if not isinstance(options.checkpoint, (str, Path)):
        raise ValueError(f"{kind}.checkpoint: expected a folder path (or '' for the shipped default), got {options.checkpoint!r}")
    t = options.temperature
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) or t < 0:
        raise ValueError(f"{kind}.temperature: expected a finite number >= 0 (0 = greedy), got {t!r}")
    object.__setattr__(options, "temperature", float(t))
    try:
        torch.device(options.device)
    except (TypeError, RuntimeError, ValueError):
        raise ValueError(f"{kind}.device: expected a torch device such as 'cpu' or 'cuda:0', got {options.device!r}") from None
    for name, low in (("batch_size", 1), ("threads", 0)):
        value = getattr(options, name)
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ValueError(f"{kind}.{name}: expected an integer >= {low}, got {value!r}")


@dataclass(frozen=True)
class WamFlowOptions:
    """``checkpoint``: a checkpoint folder ('' = the shipped default); ``steps``: Euler steps 1..10 (NFEs);
    ``temperature``: 0 = greedy x1 (the paper's evaluation), > 0 samples x1 from softmax(logits / T);
    ``device``: torch device; ``batch_size``: observations per forward pass; ``threads``: torch threads (0 = see
    the module doc); ``decode``: the last step's output, "cautious" (the default: x by a cubic fit of each x
    posterior's ``quantile``-quantile, y by the argmax), "smooth" (x by a cubic fit of the window means), "argmax"
    (the paper's), "mean" (each position's posterior mean value, rounded to the 0.01 grid) or "window" (that mean
    over the codes within ``window`` codes of the argmax); see policies/wamflow/sampler.py and docs/wamflow.md."""

    checkpoint: str = ""
    steps: int = 5  # the paper's; the best closed loop of n = 1..10 for the shipped checkpoint (docs/wamflow.md)
    temperature: float = 0.0
    device: str = "cpu"
    batch_size: int = 32
    threads: int = 0
    # Not the paper's argmax: with the shipped checkpoint, closed-loop EPDMS argmax -> smooth -> cautious (q = 0.3,
    # chosen on the `val` suite): `val` 0.620 (smooth) -> 0.740, `test` 0.536 -> 0.636 -> 0.708, `smoke` 0.534 ->
    # 0.564 -> 0.640; IDM 0.663 / 0.643 / 0.586 (docs/wamflow.md, "Decoding the last step").
    decode: str = "cautious"
    window: int = 50  # codes either side of the argmax for decode=window (50 = 0.5 m)
    quantile: float = 0.3  # decode=cautious: each x posterior's share of mass below its value (0.2 / 0.4 did worse on val)

    def __post_init__(self) -> None:
        _check_common(self, "WamFlowOptions")
        s = self.steps
        if isinstance(s, bool) or not isinstance(s, int) or not 1 <= s <= MAX_STEPS:
            raise ValueError(f"WamFlowOptions.steps: expected an integer in 1..{MAX_STEPS}, got {s!r}")
        if self.decode not in DECODES:
            raise ValueError(f"WamFlowOptions.decode: expected one of {', '.join(DECODES)}, got {self.decode!r}")
        w = self.window
        if isinstance(w, bool) or not isinstance(w, int) or w < 1:
            raise ValueError(f"WamFlowOptions.window: expected an integer >= 1 (codes of 0.01), got {w!r}")
        q = self.quantile
        if isinstance(q, bool) or not isinstance(q, (int, float)) or not 0.0 < q < 1.0:
            raise ValueError(f"WamFlowOptions.quantile: expected a number in (0, 1), got {q!r}")


@dataclass(frozen=True)
class WamFlowAROptions:
    """As :class:`WamFlowOptions`, without ``steps`` (the twin decodes the 16 tokens one by one)."""

    checkpoint: str = ""
    temperature: float = 0.0
    device: str = "cpu"
    batch_size: int = 32
    threads: int = 0

    def __post_init__(self) -> None:
        _check_common(self, "WamFlowAROptions")


def plan_seed(policy_seed: int, scenario_id: str, time: float) -> int:
    """A stable 63-bit seed for one plan (sha256, the same in every process and run; not Python's ``hash``).
    ``time`` [s] is rounded to the microsecond, so 1.5 and 0.5 * 3 give the same seed."""
    key = f"{int(policy_seed)}\x1f{scenario_id}\x1f{round(float(time), 6):.6f}"
    return int.from_bytes(hashlib.sha256(key.encode()).digest()[:8], "little") & ((1 << 63) - 1)


_LOADED: dict[tuple, tuple[WamFlowModel, dict]] = {}  # per process: eval re-creates the policy per scenario


def _load_shared(folder: Path, device: str) -> tuple[WamFlowModel, dict]:
    """``load_checkpoint`` once per process per (folder, file versions, device); the model is only read (eval mode)."""
    stamp = tuple((folder / f).stat().st_mtime_ns for f in (CONFIG, WEIGHTS) if (folder / f).is_file())
    key = (str(folder.resolve()), stamp, device)
    if key not in _LOADED:
        if len(_LOADED) >= 4:
            _LOADED.pop(next(iter(_LOADED)))
        _LOADED[key] = load_checkpoint(folder, device)
    return _LOADED[key]


class WamFlow:
    """WAM-Flow: 16 numeric tokens by discrete flow matching over the metric-induced path (see the module doc)."""

    name = "wamflow"
    version = "1"
    Options = WamFlowOptions
    objective = "dfm"
    train_hint = ""

    def __init__(self, options: WamFlowOptions | None = None):
        options = self.Options() if options is None else options
        if not isinstance(options, self.Options):
            raise TypeError(f"{self.name}: options: expected {self.Options.__name__}, got {type(options).__name__}")
        self.options = options
        self.folder = Path(options.checkpoint) if options.checkpoint else DEFAULT_CHECKPOINTS[self.objective]
        self.model: WamFlowModel | None = None
        self.meta: dict = {}
        self.policy_seed = 0
        self.clipped_inputs = 0  # ego values outside the codebook's range, clipped, over this policy's plans

    def reset(self, scenario: ScenarioInfo) -> None:
        self.policy_seed = int(scenario.policy_seed)
        self._load()

    def plan(self, observation: Observation) -> Trajectory:
        return self.plan_batch([observation])[0]

    def plan_batch(self, observations: Sequence[Observation]) -> list[Trajectory]:
        model = self._load()
        size = self.options.batch_size
        plans: list[Trajectory] = []
        for start in range(0, len(observations), size):
            chunk = observations[start:start + size]
            inputs, clipped = inputs_from_observations(chunk, model.config)
            self.clipped_inputs += clipped
            generators = [self._generator(o) for o in chunk]
            with torch.inference_mode():
                codes = self._sample(model, inputs.to_torch(self.options.device), generators)
            plans += [Trajectory(poses, INTERVAL) for poses in poses_from_codes(codes)]
        return plans

    def _sample(self, model: WamFlowModel, inputs, generators: list[torch.Generator]) -> torch.Tensor:
        o = self.options
        # sample_codes: sample(...).codes bit for bit, without the log-probabilities a plan does not use; the context
        # embedded once for all steps; the metric's unit rows: the model's cached copy (the same numbers)
        return self._sampler.sample_codes(model.posterior(inputs), len(generators), model.config.answer_length, o.steps,
                                          generators, o.temperature, decode=o.decode, window=o.window,
                                          table=model._table_unit() if o.steps > 1 else None, quantile=o.quantile)

    def _generator(self, observation: Observation) -> torch.Generator:
        g = torch.Generator(device=self.options.device)
        g.manual_seed(plan_seed(self.policy_seed, observation.scenario_id, observation.time))
        return g

    def _load(self) -> WamFlowModel:
        if self.model is not None:
            return self.model
        o = self.options
        if o.threads:
            torch.set_num_threads(o.threads)
        elif multiprocessing.parent_process() is not None:
            torch.set_num_threads(1)
        if torch.device(o.device).type == "cuda" and not torch.cuda.is_available():
            raise ValueError(f"{self.name}: device {o.device!r}: this torch build sees no CUDA device (use device=cpu)")
        if not (self.folder / CONFIG).is_file():
            raise CheckpointError(f"{self.name}: no checkpoint at {self.folder} (no {CONFIG}); train one with "
                                  f"`simbench train wamflow --cache cache/train --out {self.folder}{self.train_hint}`, "
                                  f"or pass --policy-option checkpoint=PATH")
        model, meta = _load_shared(self.folder, o.device)
        if model.config.objective != self.objective:
            other = "wamflow_ar" if model.config.objective == "ar" else "wamflow"
            raise CheckpointError(f"{self.folder / CONFIG}: objective {model.config.objective!r}, but {self.name} needs "
                                  f"{self.objective!r} (use --policy {other} for this checkpoint)")
        self.model, self.meta = model, meta
        self._sampler = EulerSampler(MetricPath(model.numeric))
        return model


class WamFlowAR(WamFlow):
    """The autoregressive twin: the same inputs and backbone, causal over the answer, decoded left to right."""

    name = "wamflow_ar"
    version = "1"
    Options = WamFlowAROptions
    objective = "ar"
    train_hint = " --objective ar"

    def _sample(self, model: WamFlowModel, inputs, generators: list[torch.Generator]) -> torch.Tensor:
        return model.generate(inputs, generators, self.options.temperature)
