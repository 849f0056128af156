"""The WAM-Flow model: a small transformer over raster, command, ego and answer tokens, with a head over the numbers.

Sequence (``ModelConfig.context_length`` context tokens, then the answer)::

    [ visual (raster_size/patch)^2 ] [ command ] [ vx vy ax ay ] [ route points (route_points) ] [ x1 y1 ... x8 y8 ]

- visual tokens: a patchify convolution (kernel = stride = ``patch``) over the 5- or 6-channel raster;
- route points (a model with ``route_points`` > 0): one token per ego-frame point of the route ahead, its (x, y) in
  metres through a small MLP (continuous, not numeric codes: one token per point, not two);
- the command is a special token, the ego state and the answer are numeric codes that enter through the
  shared :class:`~policies.wamflow.embedding.NumericEmbedding` (the metric space) and a linear map to d_model;
- learned position and token-type embeddings; pre-norm blocks of our own (so the causal twin can keep a KV cache).

``objective="dfm"`` (WAM-Flow, FUDOKI): full bidirectional attention; ``forward(inputs, x_t)`` gives the logits
of x1 at every answer position. There is no time input: the model reads the noise level off x_t (FUDOKI's
design). ``objective="ar"``: the same backbone, causal over the answer (context tokens see the context only;
answer position i sees the context and answer positions <= i, whose input is the BOS-shifted answer
``[SEP, a1, ..., a15]``), so position i predicts a_i from a_<i; :meth:`WamFlowModel.generate` decodes left to
right with a KV cache.

Unlike WAM-Flow's released forward (fudoki/janus/models/modeling_vlm.py, MultiModalityCausalLM.forward: only the last
sample of a batch keeps its image), every
operation here is batched over rows, with no per-sample loop.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields

import torch
import torch.nn.functional as F
from torch import nn

from policies.wamflow.embedding import NumericEmbedding
from policies.wamflow.features import TorchInputs
from policies.wamflow.path import categorical
from policies.wamflow.tokenizer import NUM_CODES, Special
from simbench import HISTORY_FRAMES

OBJECTIVES = ("dfm", "ar")
RASTER_CHANNELS = 5
NUM_EGO = 4  # vx, vy, ax, ay
TOKEN_TYPES = ("visual", "command", "ego", "answer", "route")  # "route" only in a model with route points
BOS = Special.SEP  # the AR answer's first input token
# [m] route points enter the MLP as (x / 10, y / 2): about 1 over the points' span ahead, and a lateral offset of
# a few tenths of a metre, the error that matters for staying in the lane, not lost beside it
ROUTE_SCALE = (10.0, 2.0)


@dataclass(frozen=True)
class ModelConfig:
    """The model's shape. Defaults: about 2.2 M parameters, 1.3 M of them the numeric table (20,001 x 64)."""

    objective: str = "dfm"  # "dfm" (bidirectional) | "ar" (causal over the answer, left-to-right)
    d_model: int = 128
    layers: int = 4
    heads: int = 4
    mlp_ratio: int = 4
    dropout: float = 0.0
    embed_dim: int = 64  # numeric embedding width (the metric space)
    raster_size: int = 96  # cells
    raster_resolution: float = 1.0  # [m per cell]
    patch: int = 12  # cells per visual token side
    horizon: int = 8  # poses in the answer (2 * horizon numeric tokens)
    # frames (0.1 s) before t0 of a sixth raster channel, the agents' boxes then: a single frame cannot tell a
    # parked car from a moving one. 0 = no such channel (the checkpoints trained before it had none)
    agent_past: int = 0
    # [m] every agent box grown by this on each side in the raster (Observation.agent_boxes' margin): at 1 m a box
    # narrower than a cell, a bicycle or a pedestrian, can draw no cell at all; 0.5 = every cell a box overlaps
    agent_margin: float = 0.0
    # points of the route centreline ahead of the ego, ``route_spacing`` m apart from the ego's projection on it, as
    # context tokens (features.route_ahead): the raster shows the lane to the cell, so a car 0.5 m off its lane
    # centre looks centred to the model. 0 = none (the checkpoints trained before them had none)
    route_points: int = 0
    route_spacing: float = 6.0  # [m]

    def __post_init__(self) -> None:
        if self.objective not in OBJECTIVES:
            raise ValueError(f"ModelConfig.objective: expected one of {', '.join(OBJECTIVES)}, got {self.objective!r}")
        if isinstance(self.agent_past, bool) or not isinstance(self.agent_past, int) or not 0 <= self.agent_past < HISTORY_FRAMES:
            raise ValueError(f"ModelConfig.agent_past: expected an integer number of 0.1 s frames in [0, {HISTORY_FRAMES}) "
                             f"(0 = no past-boxes channel), got {self.agent_past!r}")
        if isinstance(self.route_points, bool) or not isinstance(self.route_points, int) or not 0 <= self.route_points <= 32:
            raise ValueError(f"ModelConfig.route_points: expected an integer in [0, 32] (0 = no route tokens), "
                             f"got {self.route_points!r}")
        r = self.route_spacing
        if isinstance(r, bool) or not isinstance(r, (int, float)) or not (math.isfinite(r) and 0 < r <= 50):
            raise ValueError(f"ModelConfig.route_spacing: expected metres in (0, 50], got {r!r}")
        m = self.agent_margin
        if isinstance(m, bool) or not isinstance(m, (int, float)) or not (math.isfinite(m) and 0 <= m <= 2):
            raise ValueError(f"ModelConfig.agent_margin: expected metres in [0, 2], got {m!r}")
        for name in ("d_model", "layers", "heads", "mlp_ratio", "embed_dim", "raster_size", "patch", "horizon"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"ModelConfig.{name}: expected a positive integer, got {value!r}")
        if self.d_model % self.heads:
            raise ValueError(f"ModelConfig.d_model: expected a multiple of heads={self.heads}, got {self.d_model}")
        if self.raster_size % self.patch:
            raise ValueError(f"ModelConfig.raster_size: expected a multiple of patch={self.patch}, got {self.raster_size}")
        if not (isinstance(self.raster_resolution, (int, float)) and math.isfinite(self.raster_resolution)
                and self.raster_resolution > 0):
            raise ValueError(f"ModelConfig.raster_resolution: expected a positive number of metres, "
                             f"got {self.raster_resolution!r}")
        if not (isinstance(self.dropout, (int, float)) and 0.0 <= self.dropout < 1.0):
            raise ValueError(f"ModelConfig.dropout: expected a number in [0, 1), got {self.dropout!r}")

    @property
    def raster_channels(self) -> int:
        """The Observation raster's 5 channels, and the agents' past boxes when ``agent_past`` > 0."""
        return RASTER_CHANNELS + (self.agent_past > 0)

    @property
    def visual_tokens(self) -> int:
        return (self.raster_size // self.patch) ** 2

    @property
    def context_length(self) -> int:
        return self.visual_tokens + 1 + NUM_EGO + self.route_points

    @property
    def answer_length(self) -> int:
        return 2 * self.horizon

    def to_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_dict(values: dict) -> ModelConfig:
        """The config of ``values`` (e.g. a checkpoint's ``config.json["model"]``); unknown keys are a ValueError."""
        if not isinstance(values, dict):
            raise ValueError(f"model config: expected an object, got {type(values).__name__}")
        known = {f.name for f in fields(ModelConfig)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"model config: unknown keys {unknown}; known: {', '.join(sorted(known))}")
        return ModelConfig(**values)


@dataclass
class LayerCache:
    """Keys and values of one block for the positions decoded so far: ``k``, ``v`` (B, heads, capacity, d_head)."""

    k: torch.Tensor
    v: torch.Tensor


class Block(nn.Module):
    """Pre-norm transformer block: x + attn(norm(x)), then x + mlp(norm(x))."""

    def __init__(self, d_model: int, heads: int, mlp_ratio: int, dropout: float):
        super().__init__()
        self.heads, self.dropout = heads, dropout
        self.norm1 = nn.LayerNorm(d_model)
        self.qkv = nn.Linear(d_model, 3 * d_model)
        self.proj = nn.Linear(d_model, d_model)
        self.norm2 = nn.LayerNorm(d_model)
        self.mlp = nn.Sequential(nn.Linear(d_model, mlp_ratio * d_model), nn.GELU(), nn.Linear(mlp_ratio * d_model, d_model))
        self.drop = nn.Dropout(dropout)

    def forward(self, h: torch.Tensor, mask: torch.Tensor | None = None, cache: LayerCache | None = None,
                start: int = 0) -> torch.Tensor:
        """``h`` (B, T, d) at positions start ... start + T - 1; ``mask`` (T, T_keys) bool, True = may attend.
        With ``cache``, this block's keys and values are written at those positions and attention sees the
        cache's positions 0 ... start + T - 1."""
        b, t, d = h.shape
        q, k, v = self.qkv(self.norm1(h)).view(b, t, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        if cache is not None:
            cache.k[:, :, start:start + t] = k
            cache.v[:, :, start:start + t] = v
            k, v = cache.k[:, :, :start + t], cache.v[:, :, :start + t]
        p = self.dropout if self.training else 0.0
        a = F.scaled_dot_product_attention(q, k, v, attn_mask=mask, dropout_p=p)
        h = h + self.drop(self.proj(a.transpose(1, 2).reshape(b, t, d)))
        return h + self.drop(self.mlp(self.norm2(h)))


@dataclass(frozen=True)
class Decoded:
    """What :meth:`WamFlowModel.decode` returns: ``codes`` (B, L) long; ``log_probs`` (B, L) the log-probability of
    each chosen code under the distribution it was drawn from (softmax(logits / T); the greedy code's under T = 1), None
    when not asked for;
    ``logits`` (B, L, NUM_CODES) each step's logits when asked for, else None."""

    codes: torch.Tensor
    log_probs: torch.Tensor | None
    logits: torch.Tensor | None


class WamFlowModel(nn.Module):
    """See the module docstring. Initialisation draws from torch's global RNG (seed it with torch.manual_seed)."""

    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = c = config
        self.patchify = nn.Conv2d(c.raster_channels, c.d_model, kernel_size=c.patch, stride=c.patch)
        self.special = nn.Embedding(len(Special), c.d_model)
        self.numeric = NumericEmbedding(c.embed_dim)
        self.numeric_in = nn.Linear(c.embed_dim, c.d_model)
        if c.route_points:  # only then: a model without route points keeps the state dict it always had
            self.route_in = nn.Sequential(nn.Linear(2, c.d_model), nn.GELU(), nn.Linear(c.d_model, c.d_model))
        length = c.context_length + c.answer_length
        self.position = nn.Parameter(torch.randn(length, c.d_model) * 0.02)
        self.token_type = nn.Embedding(len(TOKEN_TYPES) - (c.route_points == 0), c.d_model)
        types = (0, 1, 2) + ((4,) if c.route_points else ()) + (3,)  # in sequence order
        counts = (c.visual_tokens, 1, NUM_EGO) + ((c.route_points,) if c.route_points else ()) + (c.answer_length,)
        self.register_buffer("type_ids", torch.repeat_interleave(torch.tensor(types), torch.tensor(counts)),
                             persistent=False)
        self.blocks = nn.ModuleList(Block(c.d_model, c.heads, c.mlp_ratio, c.dropout) for _ in range(c.layers))
        self.norm = nn.LayerNorm(c.d_model)
        self.head = nn.Linear(c.d_model, c.embed_dim, bias=False)
        # exp(log_scale) starts at 10: logits of unit-norm-ish queries against unit rows need a wide range.
        self.log_scale = nn.Parameter(torch.tensor(math.log(10.0)))

    # --- the pieces -------------------------------------------------------------------------------------------

    def _context(self, inputs: TorchInputs) -> torch.Tensor:
        """(B, context_length, d) embedded context tokens, before position and type embeddings."""
        c = self.config
        raster = inputs.raster
        if raster.ndim != 4 or raster.shape[1:] != (c.raster_channels, c.raster_size, c.raster_size):
            raise ValueError(f"inputs.raster: expected (B, {c.raster_channels}, {c.raster_size}, {c.raster_size}) "
                             f"(the model's raster_size), got {tuple(raster.shape)}")
        b = raster.shape[0]
        if tuple(inputs.command.shape) != (b,) or tuple(inputs.ego.shape) != (b, NUM_EGO):
            raise ValueError(f"inputs: expected command ({b},) and ego ({b}, {NUM_EGO}), "
                             f"got {tuple(inputs.command.shape)} and {tuple(inputs.ego.shape)}")
        visual = self.patchify(raster.to(self.position.dtype)).flatten(2).transpose(1, 2)
        command = self.special(inputs.command - NUM_CODES)[:, None]
        ego = self.numeric_in(self.numeric(inputs.ego))
        if tuple(inputs.route.shape) != (b, c.route_points, 2):
            raise ValueError(f"inputs.route: expected ({b}, {c.route_points}, 2) (the model's route_points), "
                             f"got {tuple(inputs.route.shape)}")
        if not c.route_points:
            return torch.cat([visual, command, ego], dim=1)
        scale = inputs.route.new_tensor(ROUTE_SCALE, dtype=self.position.dtype)
        route = self.route_in(inputs.route.to(self.position.dtype) / scale)
        return torch.cat([visual, command, ego, route], dim=1)

    def _answer(self, x: torch.Tensor) -> torch.Tensor:
        """(B, L, d) embedded answer inputs: x itself (dfm) or the BOS-shifted x (ar)."""
        if self.config.objective == "dfm":
            return self.numeric_in(self.numeric(x))
        bos = self.special.weight[BOS - NUM_CODES].expand(x.shape[0], 1, -1)
        return torch.cat([bos, self.numeric_in(self.numeric(x[:, :-1]))], dim=1)

    def _logits(self, h: torch.Tensor, table_unit: torch.Tensor | None = None) -> torch.Tensor:
        """(..., d) hidden states -> (..., NUM_CODES) logits over the numeric slice.

        Tied to the numeric embedding: logits = (W h) . unit(E)^T . exp(log_scale). The head has no table of its
        own (20,001 x d_model saved, and the cost of one 20,001 x embed_dim product), and it inherits the
        metric's smoothness: codes that lie close in the embedding get close logits, so a model unsure between
        3.88 and 3.89 spreads its mass over neighbouring values rather than over arbitrary ones.
        """
        unit = self._table_unit() if table_unit is None else table_unit
        return (self.head(self.norm(h)) * self.log_scale.exp()) @ unit.T  # scaling the query: no pass over the logits

    def _table_unit(self) -> torch.Tensor:
        """``numeric.unit()``; without autograd it is kept until the table changes (a sampler calls forward n times)."""
        if torch.is_grad_enabled():
            return self.numeric.unit()
        weight = self.numeric.weight
        key = (weight.data_ptr(), weight._version, weight.device, weight.dtype)
        cached = getattr(self, "_unit_cache", None)
        if cached is None or cached[0] != key:
            cached = (key, self.numeric.unit().detach())
            object.__setattr__(self, "_unit_cache", cached)  # not a buffer: never saved, never moved
        return cached[1]

    def _check_answer(self, x: torch.Tensor) -> None:
        n = self.config.answer_length
        if x.ndim != 2 or x.shape[1] != n or x.dtype != torch.long:
            raise ValueError(f"x: expected (B, {n}) int64 numeric codes, got {tuple(x.shape)} {x.dtype}")
        if x.numel() and (int(x.min()) < 0 or int(x.max()) >= NUM_CODES):
            raise ValueError(f"x: expected numeric codes in [0, {NUM_CODES}), got [{int(x.min())}, {int(x.max())}]")

    def causal_mask(self, rows: slice | None = None) -> torch.Tensor:
        """(T, T_keys) bool, True = may attend: context tokens see the context; answer position i sees the
        context and the answer up to i. ``rows`` picks query positions (keys: 0 ... rows.stop - 1)."""
        n = self.config.context_length + self.config.answer_length
        rows = rows or slice(0, n)
        i = torch.arange(rows.start, rows.stop, device=self.position.device)[:, None]
        j = torch.arange(rows.stop, device=self.position.device)[None, :]
        return (j < self.config.context_length) | (j <= i)

    # --- the model --------------------------------------------------------------------------------------------

    def forward(self, inputs: TorchInputs, x: torch.Tensor, context: torch.Tensor | None = None) -> torch.Tensor:
        """(B, answer_length) long codes -> (B, answer_length, NUM_CODES) logits.

        dfm: logits of x1 at every answer position given x = x_t. ar: teacher-forced, given x = the answer
        itself, position i predicts x[:, i] from x[:, :i]. ``context``: ``self.context(inputs)`` made earlier (it
        does not depend on x), else made now.
        """
        self._check_answer(x)
        h = torch.cat([self._context(inputs) if context is None else context, self._answer(x)], dim=1)
        h = h + self.position + self.token_type(self.type_ids)
        mask = self.causal_mask() if self.config.objective == "ar" else None
        for block in self.blocks:
            h = block(h, mask)
        return self._logits(h[:, self.config.context_length:])

    def context(self, inputs: TorchInputs) -> torch.Tensor:
        """(B, context_length, d_model) embedded context tokens (raster patches, command, ego, route), for ``forward``."""
        return self._context(inputs)

    def posterior(self, inputs: TorchInputs):
        """dfm: the sampler's posterior, (x_t, t) -> ``forward(inputs, x_t)``, with the context embedded once for
        all steps (the patchify convolution and the ego tokens do not depend on x_t; the same logits, bit for bit)."""
        context = self._context(inputs)
        return lambda x_t, t: self(inputs, x_t, context)

    @torch.inference_mode()
    def decode(self, inputs: TorchInputs, generators: Sequence[torch.Generator] | None = None, temperature: float = 0.0,
               keep_logits: bool = False, log_probs: bool = True) -> Decoded:
        """ar only: left-to-right decoding with a KV cache (each block's keys and values are written once per
        position; the prefix is never recomputed). Greedy at ``temperature`` 0; otherwise row b draws from
        softmax(logits / temperature) with one uniform from ``generators[b]`` per step (inverse CDF), so a row's
        result does not depend on the other rows of the batch. ``log_probs`` False: the same codes, ``log_probs``
        None, and at temperature 0 no log-softmax over the 20,001 codes per step."""
        c = self.config
        if c.objective != "ar":
            raise ValueError(f"generate/decode: needs an 'ar' model, this one's objective is {c.objective!r} (use the sampler)")
        if not (math.isfinite(temperature) and temperature >= 0):
            raise ValueError(f"temperature: expected a finite number >= 0, got {temperature!r}")
        context = self._context(inputs)
        b = context.shape[0]
        if temperature > 0 and (generators is None or len(generators) != b):
            raise ValueError(f"generators: expected one per row ({b}) when temperature > 0, got "
                             f"{None if generators is None else len(generators)}")
        bias = self.position + self.token_type(self.type_ids)
        n, length = c.context_length, c.answer_length
        capacity = n + length  # the context, BOS and a1 ... a15 (the last answer is never an input)
        shape = (b, c.heads, capacity, c.d_model // c.heads)
        caches = [LayerCache(context.new_empty(shape), context.new_empty(shape)) for _ in self.blocks]
        unit = self._table_unit()
        bos = self.special.weight[BOS - NUM_CODES].expand(b, 1, -1)
        h, start, mask = torch.cat([context, bos], dim=1) + bias[: n + 1], 0, self.causal_mask(slice(0, n + 1))
        codes, log_probs_kept, logits_kept = [], [], []
        for i in range(length):
            for block, cache in zip(self.blocks, caches):
                h = block(h, mask, cache, start)
            logits = self._logits(h[:, -1], unit)
            code, log_prob = _choose(logits, generators, temperature, log_probs)
            codes.append(code)
            log_probs_kept.append(log_prob)
            if keep_logits:
                logits_kept.append(logits)
            start, mask = n + i + 1, None  # the next input: the code just chosen, at position n + i + 1
            h = self.numeric_in(self.numeric(code))[:, None] + bias[start:start + 1]
        return Decoded(torch.stack(codes, 1), torch.stack(log_probs_kept, 1) if log_probs else None,
                       torch.stack(logits_kept, 1) if keep_logits else None)

    def generate(self, inputs: TorchInputs, generators: Sequence[torch.Generator] | None = None,
                 temperature: float = 0.0) -> torch.Tensor:
        """ar only: (B, answer_length) long codes decoded left to right (see :meth:`decode`; no log-probabilities)."""
        return self.decode(inputs, generators, temperature, log_probs=False).codes


def _choose(logits: torch.Tensor, generators: Sequence[torch.Generator] | None, temperature: float,
            log_probs: bool = True):
    """(B, K) logits -> the chosen codes (B,) and their log-probabilities (B,) (None unless ``log_probs``): argmax at
    temperature 0, else an inverse-CDF draw from softmax(logits / temperature) with one uniform per row from that
    row's generator."""
    if temperature == 0 and not log_probs:
        return logits.argmax(dim=-1), None
    if temperature == 0:
        log_p = torch.log_softmax(logits, dim=-1)
        code = logits.argmax(dim=-1)
        return code, log_p.gather(1, code[:, None])[:, 0]
    log_p = torch.log_softmax(logits / temperature, dim=-1)
    u = torch.stack([torch.rand((), generator=g, device=g.device) for g in generators]).to(logits.device)
    code = categorical(log_p.exp(), u)
    return code, log_p.gather(1, code[:, None])[:, 0] if log_probs else None


def num_parameters(model: nn.Module) -> int:
    """The number of trainable and frozen parameters (the tied head counts once)."""
    return sum(p.numel() for p in model.parameters())
