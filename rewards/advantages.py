"""Group-relative advantages for GRPO: each plan's reward against the other plans of its scene.

For rewards ``r`` of shape ``(B, G)`` (B scenes, G plans each), along the group axis:

- ``mean`` (the WAM-Flow paper, no std normalisation): ``A_i = r_i - mean_j r_j``;
- ``std`` (DeepSeekMath's GRPO): ``A_i = (r_i - mean_j r_j) / (std_j r_j + eps)``, population std;
- ``loo`` (leave-one-out, RLOO): ``A_i = r_i - mean_{j != i} r_j = G / (G - 1) * (r_i - mean_j r_j)``.

A group of one plan has nothing to compare with: its advantage is 0 under every kind.
"""

from __future__ import annotations

import math

import numpy as np

from rewards.errors import RewardInputError

ADVANTAGES = ("mean", "std", "loo")


def group_advantages(rewards: np.ndarray, kind: str = "mean", eps: float = 1e-6) -> np.ndarray:
    """Advantages ``(B, G)`` float64 of ``rewards`` ``(B, G)`` (finite) under ``kind`` (one of ``ADVANTAGES``)."""
    if kind not in ADVANTAGES:
        raise RewardInputError(f"advantage: unknown kind {kind!r}; known: {', '.join(ADVANTAGES)}")
    if not (isinstance(eps, (int, float)) and math.isfinite(eps) and eps > 0):
        raise RewardInputError(f"eps: expected a positive finite number, got {eps!r:.80}")
    try:
        r = np.asarray(rewards, dtype=np.float64)
    except (TypeError, ValueError):
        raise RewardInputError(f"rewards: expected numbers of shape (B, G), got {rewards!r:.80}") from None
    if r.ndim != 2:
        raise RewardInputError(f"rewards: expected shape (B, G), got {r.shape}")
    if not np.all(np.isfinite(r)):
        index = tuple(int(i) for i in np.argwhere(~np.isfinite(r))[0])
        raise RewardInputError(f"rewards[{index[0]}, {index[1]}]: expected a finite number, got {r[index]}")
    g = r.shape[1]
    if g <= 1:
        return np.zeros_like(r)
    centred = r - np.add.reduce(r, axis=1, keepdims=True) / g  # np.mean's own sum and division, without its wrapper
    if kind == "mean":
        return centred
    if kind == "std":
        return centred / (r.std(axis=1, keepdims=True) + eps)
    return centred * (g / (g - 1))


__all__ = ["ADVANTAGES", "group_advantages"]
