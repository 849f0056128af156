"""NAVSIM v2.2's two-stage pseudo-simulation: second-stage scenes and the weighted aggregation.

For a first-stage scene at t0 (``orig``) and its predecessor at t0 - 0.5 s (``prev``), second-stage
scenes start at perturbed copies of the human's state at t0 + 4 s (``now_i``) and t0 + 3.5 s
(``prev_i``), with the recorded traffic from there. A planner is scored on all of them; the
second-stage scores are weighted by how close each start lies to where its first-stage plan ended:

    group = 1/2 [ S1(orig) * sum_i w_i S2(now_i) + S1(prev) * sum_i w'_i S2(prev_i) ],
    w_i proportional to exp(-d_i^2 / (2 sigma^2)), sigma^2 = 0.1 m^2,

d_i being the distance from the raw planned endpoint (last pose, rear axle) to the start's rear
axle; weights that sum to ~0 (every start more than ~1.9 m away) fall back to uniform.
"""

from __future__ import annotations

import numpy as np

SIGMA2 = 0.1  # [m^2]
#: Second-stage starts: (along [m], lateral [m], heading [rad], speed factor) around the human's state.
PERTURBATIONS = tuple(
    [(dx, dy, 0.0, 1.0) for dx in (-2.0, 0.0, 2.0) for dy in (-0.3, 0.0, 0.3)]
    + [(0.0, 0.0, -0.1, 1.0), (0.0, 0.0, 0.1, 1.0), (0.0, 0.0, 0.0, 0.8), (0.0, 0.0, 0.0, 1.2)]
)
SECOND_STAGE_DELAY = 40  # steps: t0 + 4 s


def weights(planned_endpoint: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """Normalised Gaussian weights ``(N,)`` of second-stage starts ``(N, 2)`` given the planned endpoint ``(2,)``."""
    d2 = np.sum((np.asarray(starts) - np.asarray(planned_endpoint)) ** 2, axis=1)
    w = np.exp(-d2 / (2 * SIGMA2))
    total = w.sum()
    if not np.isfinite(total) or np.isclose(total, 0.0):
        return np.full(len(starts), 1.0 / len(starts))
    return w / total


def group_score(
    s1_orig: float, s1_prev: float, s2_now: np.ndarray, w_now: np.ndarray, s2_prev: np.ndarray, w_prev: np.ndarray
) -> float:
    return 0.5 * (s1_orig * float(np.dot(w_now, s2_now)) + s1_prev * float(np.dot(w_prev, s2_prev)))
