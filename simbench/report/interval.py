"""How sure a score difference between two runs is: the paired bootstrap interval of B − A over their shared records.

Two runs of one suite score the same scenarios, so the difference is taken scenario by scenario (paired) and the
scenarios are resampled with replacement (scipy's BCa bootstrap, a fixed seed: the same runs give the same interval).
A closed-loop record is one scenario. An eval's scenes are resampled by the scenario they were cut from (a cluster
bootstrap): the 26 or so scenes of one episode are not as many independent draws, and resampling scenes would make
the interval too narrow. The statistic is the mean of B − A over the records scored in both runs, which is the delta
of the two means whenever neither run has an error record.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy.stats import bootstrap

from simbench.records import record_score

CONFIDENCE = 0.95
RESAMPLES = 9999  # scipy's default
SEED = 0


@dataclass(frozen=True, slots=True)
class PairedDifference:
    """B − A of the score over the ``pairs`` records scored in both runs, resampled by ``clusters`` scenarios.

    ``low``/``high``: the ``confidence`` interval (None with fewer than 2 scenarios); equal to ``delta`` when every
    scenario's difference is the same (nothing to resample). ``method``: ``BCa``, or ``percentile`` where BCa's
    correction is undefined (a resampled statistic that barely varies)."""

    pairs: int
    clusters: int
    delta: float
    low: float | None
    high: float | None
    confidence: float
    resamples: int
    method: str
    seed: int

    @property
    def excludes_zero(self) -> bool:
        """Whether the interval lies wholly above or below 0 (a difference the resampling does not explain away)."""
        return self.low is not None and (self.low > 0.0 or self.high < 0.0)


def paired_difference(records_a: dict[str, dict], records_b: dict[str, dict], confidence: float = CONFIDENCE,
                      resamples: int = RESAMPLES, seed: int = SEED) -> PairedDifference | None:
    """The paired bootstrap interval of B − A's score (EPDMS of a run, a scene's score of an eval), records by id.

    Only ids scored in both runs count (an error record has no score); None when there is none."""
    pairs = [(records_a[i], record_score(records_a[i]), record_score(records_b[i]))
             for i in sorted(records_a.keys() & records_b.keys(), key=str)]
    pairs = [(r, a, b) for r, a, b in pairs if a is not None and b is not None]
    if not pairs:
        return None
    diffs = np.array([b - a for _, a, b in pairs])
    clusters: dict[str, list[float]] = {}
    for (record, _, _), d in zip(pairs, diffs):
        clusters.setdefault(str(record.get("scenario_id", record.get("scene_id"))), []).append(float(d))
    sums = np.array([sum(v) for v in clusters.values()])
    counts = np.array([len(v) for v in clusters.values()], dtype=np.float64)
    delta = float(diffs.mean())
    low = high = None
    method = "BCa"
    if len(clusters) >= 2 and np.ptp(diffs) == 0.0:
        low = high = delta
    elif len(clusters) >= 2:
        low, high, method = _interval(sums, counts, confidence, resamples, seed)
    return PairedDifference(len(pairs), len(clusters), delta, low, high, confidence, resamples, method, seed)


def _interval(sums: np.ndarray, counts: np.ndarray, confidence: float, resamples: int, seed: int) -> tuple[float, float, str]:
    def ratio(s, n, axis=-1):  # the mean difference per record of the resampled scenarios
        return s.sum(axis=axis) / n.sum(axis=axis)

    for method in ("BCa", "percentile"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # BCa's DegenerateDataWarning: the percentile interval is tried next
            result = bootstrap((sums, counts), ratio, paired=True, vectorized=True, n_resamples=resamples,
                               confidence_level=confidence, method=method, random_state=np.random.default_rng(seed))
        low, high = float(result.confidence_interval.low), float(result.confidence_interval.high)
        if np.isfinite(low) and np.isfinite(high):
            return low, high, method
    raise AssertionError("the percentile bootstrap interval is finite for finite data")


def describe(difference: PairedDifference, metric: str) -> str:
    """One line, e.g. ``EPDMS B − A = +0.011 over 150 scenarios scored in both, 95 % paired bootstrap interval
    [-0.032, +0.055]``."""
    unit = "records" if difference.pairs != difference.clusters else "scenarios"
    head = f"{metric} B − A = {difference.delta:+.3f} over {difference.pairs} {unit} scored in both"
    if difference.pairs != difference.clusters:
        head += f" ({difference.clusters} scenarios)"
    if difference.low is None:
        return head + ": too few scenarios for an interval"
    verdict = "excludes 0" if difference.excludes_zero else "includes 0"
    return (f"{head}, {difference.confidence:.0%} paired bootstrap interval [{difference.low:+.3f}, {difference.high:+.3f}]"
            f" ({verdict}; {difference.method}, {difference.resamples} resamples of the scenarios, seed {difference.seed})")


__all__ = ["CONFIDENCE", "PairedDifference", "describe", "paired_difference"]
