"""The numeric embedding table (the metric space of the path) and the paper's triplet-margin loss.

Metric (as WAM-Flow's and FUDOKI's code, ``MixtureDiscreteSoftmaxProbPath``): both embeddings are
L2-normalised and d(x, x_1) = ||z_x - z_x1||_2 ** 4 = (2 - 2 z_x . z_x1) ** 2, in [0, 16]. The papers write
the L2 distance ||z_x - z_x1||_2 (FUDOKI: "L2-distances between normalized token embeddings"); the code's
d is its fourth power, and we follow the code for the path. The triplet-margin loss uses the L2 distance,
as the WAM-Flow paper (§3.2) writes it.

Initialisation (``value_features``): each row is a unit vector that is a smooth function of the code's
value, so the untrained metric is already nearly monotone in |v - v'|:

- 2 coordinates trace a half circle over the whole range, angle pi * (v + 100) / 200, weight 1/4 of the
  squared norm: a coarse term strictly monotone in |v - v'|;
- dim - 2 coordinates are Gaussian bumps, evenly spaced in u = asinh(v / 5) (fine near 0, where the ego's
  speeds and most waypoint coordinates lie, and coarser far out), width one spacing, normalised, weight 3/4.

plus N(0, noise**2) per element from the given generator (default noise 1e-4, below the signal between
neighbouring codes near 0 at dim 64), which breaks the ties the bumps leave between far values. Written
from the formulas above; no CC-BY-NC code was used.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from .tokenizer import NUM_CODES, NUM_MAX, NUM_MIN, decode

_GLOBAL_WEIGHT = 0.25  # share of the squared norm on the half circle
_WARP_SCALE = 5.0  # u = asinh(v / _WARP_SCALE)
PAPER_MARGIN = 0.05  # alpha of the triplet-margin loss (paper §3.2)


def value_features(values: torch.Tensor, dim: int) -> torch.Tensor:
    """Unit vectors (..., dim) float32 that vary smoothly with ``values`` (..., float, in [NUM_MIN, NUM_MAX])."""
    if dim < 4 or dim % 2:
        raise ValueError(f"dim: expected an even embedding width >= 4, got {dim}")
    values = values.to(torch.float64)
    angle = math.pi * (values - NUM_MIN) / (NUM_MAX - NUM_MIN)
    coarse = torch.stack([torch.cos(angle), torch.sin(angle)], dim=-1)
    warped = torch.asinh(values / _WARP_SCALE)
    lo, hi = math.asinh(NUM_MIN / _WARP_SCALE), math.asinh(NUM_MAX / _WARP_SCALE)
    centres = torch.linspace(lo, hi, dim - 2, dtype=torch.float64)
    spacing = (hi - lo) / (dim - 3)
    bumps = torch.exp(-0.5 * ((warped[..., None] - centres) / spacing) ** 2)
    bumps = bumps / bumps.norm(dim=-1, keepdim=True)
    features = torch.cat([math.sqrt(_GLOBAL_WEIGHT) * coarse, math.sqrt(1 - _GLOBAL_WEIGHT) * bumps], dim=-1)
    return features.to(torch.float32)


class NumericEmbedding(torch.nn.Module):
    """The numeric token table: ``weight`` (NUM_CODES, dim) float32, one row per code; its unit rows are the metric."""

    def __init__(self, dim: int, generator: torch.Generator | None = None, noise: float = 1e-4):
        super().__init__()
        codes = torch.arange(NUM_CODES)
        table = value_features(decode(codes).to(torch.float64), dim)
        if noise:
            table = table + noise * torch.randn(table.shape, generator=generator)
        self.dim = dim
        self.weight = torch.nn.Parameter(table)

    def forward(self, codes: torch.Tensor) -> torch.Tensor:
        """Plain lookup: numeric codes (...) long -> (..., dim). Codes must lie in [0, NUM_CODES)."""
        return F.embedding(codes, self.weight)

    def unit(self) -> torch.Tensor:
        """L2-normalised rows (NUM_CODES, dim): the points of the metric space."""
        return F.normalize(self.weight, dim=-1)


def metric_distance(query_unit: torch.Tensor, table_unit: torch.Tensor) -> torch.Tensor:
    """d = ||q - e||_2 ** 4 = (2 - 2 q . e) ** 2 for unit q (..., dim) and every unit row e of (K, dim): (..., K) in [0, 16].

    One matmul; no (..., K, dim) broadcast. Without autograd the (..., K) result is the only tensor built.
    """
    # 2 - 2 q . e may round to a tiny negative number; squaring it needs no clamp.
    if torch.is_grad_enabled() and (query_unit.requires_grad or table_unit.requires_grad):
        return (2 - 2 * (query_unit @ table_unit.T)).square()
    flat = query_unit.reshape(-1, query_unit.shape[-1])
    two = torch.tensor(2.0, dtype=flat.dtype, device=flat.device)
    squared = torch.addmm(two, flat, table_unit.T, alpha=-2)  # ||q - e||^2 = 2 - 2 q . e
    return squared.square_().reshape(*query_unit.shape[:-1], table_unit.shape[0])


def _log_uniform_offsets(generator: torch.Generator, count: int, max_offset: int) -> torch.Tensor:
    """Integers in [1, max_offset], log-uniform: each decade of |dv| gets about the same share."""
    u = torch.rand(count, generator=generator, dtype=torch.float64, device=generator.device)
    return torch.exp(u * math.log(max_offset + 1)).floor().clamp(1, max_offset).to(torch.int64)


def sample_triplets(
    generator: torch.Generator,
    num_anchors: int,
    max_offset: int | None = None,
    span: tuple[int, int] = (0, NUM_CODES),
):
    """(anchor, near, far, valid): (num_anchors,) int64 codes with |v_a - v_near| < |v_a - v_far| wherever ``valid``.

    near = anchor ± a, far = anchor ± (a + g) with independent signs and a, g log-uniform in [1, max_offset]
    codes (default: the span's width - 1). g much smaller than a gives the hard, local triplets (two almost
    equally near values), g large the easy, far ones; every scale from 0.01 up is covered. All three lie in
    ``span`` = [lo, hi) codes (default the whole slice; e.g. the range the training data occupy); a triplet
    whose order the clamping to the span breaks is marked invalid.
    """
    lo, hi = span
    if not 0 <= lo < hi <= NUM_CODES:
        raise ValueError(f"span: expected codes [lo, hi) with 0 <= lo < hi <= {NUM_CODES}, got {span}")
    if num_anchors < 1:
        raise ValueError(f"num_anchors: expected a positive count, got {num_anchors}")
    max_offset = hi - lo - 1 if max_offset is None else max_offset
    if not 1 <= max_offset <= NUM_CODES - 1:
        raise ValueError(f"max_offset: expected 1..{NUM_CODES - 1} codes, got {max_offset}")
    device = generator.device
    anchor = torch.randint(lo, hi, (num_anchors,), generator=generator, device=device)
    near_offset = _log_uniform_offsets(generator, num_anchors, max_offset)
    far_offset = near_offset + _log_uniform_offsets(generator, num_anchors, max_offset)
    signs = torch.randint(0, 2, (2, num_anchors), generator=generator, device=device) * 2 - 1
    near = (anchor + signs[0] * near_offset).clamp(lo, hi - 1)
    far = (anchor + signs[1] * far_offset).clamp(lo, hi - 1)
    valid = (near - anchor).abs() < (far - anchor).abs()
    return anchor, near, far, valid


def triplet_margin_loss(
    embedding: NumericEmbedding,
    generator: torch.Generator,
    num_anchors: int = 1024,
    alpha: float = PAPER_MARGIN,
    max_offset: int | None = None,
    span: tuple[int, int] = (0, NUM_CODES),
) -> torch.Tensor:
    """L_num = mean over valid triplets of max(0, d_an - d_af + alpha), d = L2 distance of unit embeddings (paper §3.2).

    Triplets come from ``sample_triplets(generator, num_anchors, max_offset, span)``; a scalar tensor with
    grad to ``embedding.weight`` (only the sampled rows get a gradient).
    """
    triplets = sample_triplets(generator, num_anchors, max_offset, span)
    anchor, near, far, valid = (t.to(embedding.weight.device) for t in triplets)
    z = F.normalize(embedding.weight[torch.stack([anchor, near, far])], dim=-1)
    d_near = (z[0] - z[1]).norm(dim=-1)
    d_far = (z[0] - z[2]).norm(dim=-1)
    loss = (d_near - d_far + alpha).clamp(min=0) * valid
    return loss.sum() / valid.sum().clamp(min=1)
