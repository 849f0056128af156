"""Reference speed and curvature profiles fitted to a pose sequence: the inputs of nuPlan's LQR tracker.

nuPlan fits ``[v0, a_0 ... a_{M-2}]`` to the M x/y displacements (jerk-penalised least squares), then
``[kappa_0, kappa_rate_0 ...]`` to the M heading changes given those speeds (curvature-rate
penalised), both with a batched ``pinv``. The minimisers are the same here, computed faster:

- speed: with displacements projected on the pose heading the normal matrix does not depend on the
  poses (cos^2 + sin^2 = 1), so the fitted speeds are one fixed linear filter of the projections,
  built once per (M, step);
- the speed fit's regulariser: nuPlan penalises differences of consecutive accelerations (jerk).
  NAVSIM's re-implementation (``batch_lqr_utils._make_banded_difference_matrix``) overwrites the
  +1 band with the -1 band, so it penalises the accelerations themselves, except for one
  difference in the last row. ``regulariser="navsim"`` reproduces that (the default: the scores are
  NAVSIM's); ``"nuplan"`` gives nuPlan's fit;
- curvature: in terms of the curvatures themselves the problem is
  ``sum_k (v_k dt kappa_k - dpsi_k)^2 + lam sum_k ((kappa_{k+1} - kappa_k) / dt)^2 + eps kappa_0^2``,
  whose normal matrix is tridiagonal, solved per proposal by the Thomas algorithm in the tracking kernel.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

JERK_PENALTY = 1e-4
CURVATURE_RATE_PENALTY = 1e-2
INITIAL_CURVATURE_PENALTY = 1e-10


REGULARISERS = ("navsim", "nuplan")


def _regulariser(num: int, kind: str) -> np.ndarray:
    """``(num - 2, num)`` matrix applied to ``[v0, a_0 ... a_{num-2}]`` in the speed fit's penalty."""
    rows = np.arange(num - 2)
    matrix = np.zeros((num - 2, num))
    if kind == "nuplan":  # a_{k+1} - a_k
        matrix[rows, rows + 1] = -1.0
        matrix[rows, rows + 2] = 1.0
    elif kind == "navsim":  # -a_k, plus +a_{num-2} in the last row (NAVSIM's overwritten band)
        matrix[rows, rows + 1] = -1.0
        matrix[num - 3, num - 1] = 1.0
    else:
        raise ValueError(f"speed-fit regulariser: expected one of {REGULARISERS}, got {kind!r}")
    return matrix


@lru_cache(maxsize=16)
def speed_filter(num: int, step: float, jerk_penalty: float = JERK_PENALTY, regulariser: str = "navsim") -> np.ndarray:
    """Linear map ``(num, num)`` from projected displacements [m] to fitted speeds ``v_0 ... v_{num-1}`` [m/s]."""
    # Row k of the design matrix: displacement_k = step * v0 + step^2 * sum_{j<k} a_j.
    design = np.zeros((num, num))
    design[:, 0] = step
    design[:, 1:] = np.tril(np.ones((num, num - 1)), k=-1) * step**2
    jerk = _regulariser(num, regulariser)
    solution = np.linalg.pinv(design.T @ design + jerk_penalty * jerk.T @ jerk) @ design.T
    to_speed = np.zeros((num, num))
    to_speed[:, 0] = 1.0
    to_speed[:, 1:] = np.tril(np.ones((num, num - 1)), k=-1) * step
    result = to_speed @ solution
    result.setflags(write=False)
    return result


def projected_displacements(poses: np.ndarray) -> np.ndarray:
    """Displacements ``(G, K-1)`` [m] between consecutive poses ``(G, K, 3)``, projected on the earlier pose's heading."""
    displacement = np.diff(poses[..., :2], axis=1)
    heading = poses[:, :-1, 2]
    return displacement[..., 0] * np.cos(heading) + displacement[..., 1] * np.sin(heading)
