"""The metric-induced (Gibbs) path over the numeric slice: p_t(x | x_1) = softmax_x(-beta_t * d(x, x_1)).

d is ``embedding.metric_distance`` on the unit rows of a ``NumericEmbedding`` and beta_t is
``schedule.beta``: t = 0 gives the uniform distribution over the NUM_CODES numeric codes, t -> 1 a delta
at x_1 (t = 1 exactly returns the delta). The source is implicit (x_0 is never needed): x_t is drawn from
p_t(. | x_1) directly, as in FUDOKI/WAM-Flow training. Only the numeric slice is ever materialised
(unlike FUDOKI's and WAM-Flow's solver, which work over the whole 122,401-token text vocabulary): the largest tensor is
(B, L, NUM_CODES) float32, and d comes from one matmul of unit
vectors, ||z - e||^2 = 2 - 2 z . e, never a (B, L, K, dim) broadcast.
"""

from __future__ import annotations

import torch

from .embedding import NumericEmbedding, metric_distance
from .schedule import beta
from .tokenizer import NUM_CODES


def categorical(weights: torch.Tensor, uniforms: torch.Tensor) -> torch.Tensor:
    """Inverse-CDF draws: weights (..., K) >= 0 (need not sum to 1), uniforms (...) in [0, 1) -> indices (...) int64.

    An index with zero weight is never returned while its row has positive mass (rows with no mass give
    an arbitrary index: mask them). One uniform per draw, so a draw depends only on its own row.
    """
    cdf = torch.cumsum(weights, dim=-1)
    total = cdf[..., -1:]
    target = torch.minimum(uniforms[..., None].to(cdf.dtype) * total, torch.nextafter(total, torch.zeros_like(total)))
    return torch.searchsorted(cdf, target, right=True).squeeze(-1).clamp_(max=weights.shape[-1] - 1)


def _check_codes(x_1: torch.Tensor) -> None:
    if not isinstance(x_1, torch.Tensor) or x_1.dtype != torch.int64 or x_1.dim() != 2:
        got = f"{tuple(x_1.shape)} {x_1.dtype}" if isinstance(x_1, torch.Tensor) else type(x_1).__name__
        raise ValueError(f"x_1: expected (B, L) int64 numeric codes, got {got}")
    if x_1.numel() and not (0 <= int(x_1.min()) and int(x_1.max()) < NUM_CODES):
        raise ValueError(f"x_1: expected codes in [0, {NUM_CODES}), got values in [{int(x_1.min())}, {int(x_1.max())}]")


def _check_times(t: torch.Tensor, batch: int) -> torch.Tensor:
    t = torch.as_tensor(t, dtype=torch.float64)  # float64, so that t = 1 - 1e-9 is not 1
    if t.shape != (batch,):
        raise ValueError(f"t: expected one time per row, shape ({batch},), got {tuple(t.shape)}")
    return t


class MetricPath:
    """p_t(x | x_1) over the numeric slice, with the embedding's (current) unit rows as the metric."""

    def __init__(self, embedding: NumericEmbedding):
        self.embedding = embedding

    def distances(self, x_1: torch.Tensor, table: torch.Tensor | None = None) -> torch.Tensor:
        """d(x, x_1) for every numeric x: x_1 (B, L) int64 -> (B, L, NUM_CODES) float32 in [0, 16].

        ``table``: the unit rows to use (default ``embedding.unit()``, read now); pass it to reuse one across calls.
        """
        _check_codes(x_1)
        table = self.embedding.unit() if table is None else table
        d = metric_distance(table[x_1], table)
        # d(x_1, x_1) = 0 exactly (rounding leaves ~1e-14), so no code is ever nearer to x_1 than x_1 itself
        if torch.is_grad_enabled() and d.requires_grad:
            return d.scatter(-1, x_1[..., None], 0.0)
        return d.scatter_(-1, x_1[..., None], 0.0)

    def probs(self, x_1: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """p_t(x | x_1): x_1 (B, L) int64, t (B,) in [0, 1] -> (B, L, NUM_CODES) float32, rows sum to 1."""
        _check_codes(x_1)
        beta_t = beta(_check_times(t, x_1.shape[0]))
        return gibbs(self.distances(x_1), beta_t.to(x_1.device), x_1, overwrite=True)

    def sample(self, x_1: torch.Tensor, t: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        """x_t ~ p_t(. | x_1) per position: (B, L) int64 numeric codes, from (B, L) uniforms of ``generator``."""
        with torch.no_grad():
            p = self.probs(x_1, t)
        uniforms = torch.rand(x_1.shape, generator=generator, device=generator.device).to(x_1.device)
        return categorical(p, uniforms)


def gibbs(distances: torch.Tensor, beta_t: torch.Tensor, x_1: torch.Tensor, overwrite: bool = False) -> torch.Tensor:
    """softmax(-beta_t * d) over the last axis: distances (B, L, K), beta_t (B,) (may be +inf), x_1 (B, L) -> (B, L, K).

    Rows with beta_t = +inf are the one-hot of x_1 (the t = 1 limit). ``overwrite``: scale ``distances`` in
    place (one (B, L, K) tensor fewer) when autograd does not need it.
    """
    finite = torch.isfinite(beta_t)
    scale = torch.where(finite, beta_t, torch.zeros_like(beta_t)).to(distances.dtype)[:, None, None]
    if overwrite and not (torch.is_grad_enabled() and distances.requires_grad):
        logits = distances.mul_(-scale)
    else:
        logits = -scale * distances
    p = torch.softmax(logits, dim=-1)
    if not bool(finite.all()):
        delta = torch.nn.functional.one_hot(x_1, NUM_CODES).to(p.dtype)
        p = torch.where(finite[:, None, None], p, delta)
    return p
