"""The value every metric returns."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from simbench.states import STEP

NO_VIOLATION = -1
METRIC_NAMES = {"nc": "no at-fault collision", "dac": "drivable area compliance", "ddc": "driving direction compliance",
                "tlc": "traffic light compliance", "ep": "ego progress", "ttc": "time to collision", "c": "comfort",
                "lk": "lane keeping", "hc": "history comfort", "ec": "extended comfort"}


def violation_times(first_steps: dict[str, int]) -> dict[str, float]:
    """First violation times [s] from first violation state indices (metrics that never dropped are left out)."""
    return {name: round(int(step) * STEP, 1) for name, step in first_steps.items() if int(step) != NO_VIOLATION}


@dataclass(frozen=True, slots=True)
class MetricResult:
    """``value`` (G,) float64 per proposal; ``first_step`` (G,) int64, the first state index where the
    metric dropped (``NO_VIOLATION`` = -1 where it did not)."""

    value: np.ndarray
    first_step: np.ndarray

    def row(self, b: int) -> "MetricResult":
        """Scene ``b``'s results, of a result over B scenes (``(B, G)`` arrays)."""
        return MetricResult(self.value[b], self.first_step[b])

    @staticmethod
    def from_flags(violated: np.ndarray, fail_value: float = 0.0) -> "MetricResult":
        """1 where no state in ``violated`` (G, T) is set, else ``fail_value``; first_step at the first set state."""
        return MetricResult(*_first_flags(np.ascontiguousarray(violated, dtype=np.bool_), float(fail_value)))


@njit(cache=True, error_model="numpy")
def _first_flags(violated, fail_value):
    """One pass instead of numpy's any, argmax and two wheres (the per-call cost of a small group's metrics)."""
    value = np.ones(violated.shape[0])
    first = np.full(violated.shape[0], NO_VIOLATION, np.int64)
    for g in range(violated.shape[0]):
        for t in range(violated.shape[1]):
            if violated[g, t]:
                value[g], first[g] = fail_value, t
                break
    return value, first

