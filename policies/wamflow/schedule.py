"""The kinetic-optimal schedule of the metric-induced path: beta_t = C * (t / (1 - t)) ** A, C = 3, A = 0.9.

beta_0 = 0 (the path is uniform) and beta_1 = +inf (a delta at x_1); the constants are FUDOKI's and
WAM-Flow's, after Shaul et al. ``beta_dot`` is the exact derivative, +inf at t = 0 (A - 1 < 0) and at t = 1;
WAM-Flow's solver forces it to 0 at t = 0, which makes its first Euler step a no-op. The sampler uses
``beta_increment`` (the rate integrated over a step) instead, which is finite from t = 0.

Every function takes a Python float, a numpy array or a torch tensor and returns the same kind; t must lie
in [0, 1].
"""

from __future__ import annotations

import numpy as np
import torch

C, A = 3.0, 0.9


def _check_time(t, name: str = "t") -> None:
    if isinstance(t, torch.Tensor):
        bad = bool(((t < 0) | (t > 1) | torch.isnan(t)).any())
    else:
        array = np.asarray(t, dtype=np.float64)
        bad = bool(((array < 0) | (array > 1) | np.isnan(array)).any())
    if bad:
        raise ValueError(f"{name}: expected times in [0, 1], got {t!r}")


def _odds(t):
    """t / (1 - t), +inf at t = 1."""
    if isinstance(t, torch.Tensor):
        return t / (1 - t)
    with np.errstate(divide="ignore"):
        return np.asarray(t, dtype=np.float64) / (1 - np.asarray(t, dtype=np.float64))


def _like(t, value):
    return float(value) if isinstance(t, (float, int)) else value


def beta(t):
    """beta_t = 3 * (t / (1 - t)) ** 0.9: 0 at t = 0, +inf at t = 1.

    >>> round(beta(0.5), 6), beta(1.0)
    (3.0, inf)
    """
    _check_time(t)
    return _like(t, C * _odds(t) ** A)


def beta_dot(t):
    """d beta_t / dt = C * A * t ** (A - 1) * (1 - t) ** (-A - 1); +inf at t = 0 and at t = 1."""
    _check_time(t)
    if isinstance(t, torch.Tensor):
        return C * A * t ** (A - 1) * (1 - t) ** (-A - 1)
    with np.errstate(divide="ignore"):
        array = np.asarray(t, dtype=np.float64)
        return _like(t, C * A * array ** (A - 1) * (1 - array) ** (-A - 1))


def beta_increment(t0, t1):
    """beta(t1) - beta(t0): the rate integrated over [t0, t1] (h * beta_dot to first order, finite at t0 = 0)."""
    _check_time(t0, "t0")
    _check_time(t1, "t1")
    if isinstance(t0, torch.Tensor) or isinstance(t1, torch.Tensor):
        bad = bool(torch.as_tensor(t1 < t0).any())
    else:
        bad = bool(np.any(np.asarray(t1) < np.asarray(t0)))
    if bad:
        raise ValueError(f"t1: expected t1 >= t0, got t0 = {t0!r}, t1 = {t1!r}")
    return beta(t1) - beta(t0)
