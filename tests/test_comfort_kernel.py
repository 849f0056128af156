"""The compiled comfort pass gives the same within-bound checks as the numpy formulation (BLAS matmuls)."""

from __future__ import annotations

import numpy as np
import pytest

from simbench.metrics.comfort import V1_1_WINDOWS, V2_2_WINDOWS, comfort_bounds, comfort_bounds_reference
from simbench.states import STATE_SIZE
from simbench.states import StateIndex as S


def _random_states(rng: np.random.Generator, g: int, n: int, scale: float) -> np.ndarray:
    states = np.zeros((g, n, STATE_SIZE))
    t = np.arange(n) * 0.1
    states[..., S.HEADING] = np.cumsum(rng.normal(0.0, 0.08 * scale, (g, n)), axis=1) + rng.uniform(-4, 4, (g, 1))
    states[..., S.HEADING] = (states[..., S.HEADING] + np.pi) % (2 * np.pi) - np.pi  # wrapped, as simulated
    states[..., S.ACCELERATION_X] = rng.normal(0.0, 2.0 * scale, (g, n)) + np.sin(t)[None] * scale
    states[..., S.ACCELERATION_Y] = rng.normal(0.0, 2.0 * scale, (g, n))
    states[..., S.ANGULAR_VELOCITY] = rng.normal(0.0, 0.5 * scale, (g, n))
    states[..., S.ANGULAR_ACCELERATION] = rng.normal(0.0, 1.0 * scale, (g, n))
    return states


@pytest.mark.parametrize("windows", [V1_1_WINDOWS, V2_2_WINDOWS])
@pytest.mark.parametrize("n", [41, 54, 16])
def test_kernel_matches_numpy_formulation(windows, n):
    rng = np.random.default_rng(n)
    for scale in (0.05, 0.3, 1.0):  # mostly within bounds, near them, far past them
        states = _random_states(rng, 200, n, scale)
        fast = comfort_bounds(states, windows, 1.461)
        slow = comfort_bounds_reference(states, windows, 1.461)
        assert fast.shape == slow.shape == (200, 6, n)
        assert np.array_equal(fast, slow)
        assert 0 < fast.mean() <= 1  # the test can fail both ways: some checks pass


def test_rows_are_independent_of_the_batch():
    states = _random_states(np.random.default_rng(7), 64, 41, 0.3)
    together = comfort_bounds(states, V2_2_WINDOWS, 1.461)
    alone = np.concatenate([comfort_bounds(states[i:i + 1], V2_2_WINDOWS, 1.461) for i in range(64)])
    assert np.array_equal(together, alone)


def test_too_short_a_sequence_is_refused():
    with pytest.raises(ValueError, match="too short"):
        comfort_bounds(np.zeros((1, 3, STATE_SIZE)), V2_2_WINDOWS, 1.461)
