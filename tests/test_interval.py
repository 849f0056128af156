"""``simbench.report.interval``: the paired bootstrap interval of a score difference, and ``simbench compare``'s line."""

from __future__ import annotations

import io

import numpy as np
import pytest
from report_fixtures import SMALL_CONFIG, errored, make_run, scored
from rich.console import Console

from simbench.report.compare import compare_runs
from simbench.report.interval import paired_difference
from simbench.report.table import compare_table


def _records(scores: dict[str, float]) -> dict[str, dict]:
    return {sid: scored(sid, s) for sid, s in scores.items()}


def _eval_records(scores: dict[str, float]) -> dict[str, dict]:
    """Eval scene records ``SCENARIO-tNNNN`` of the scenario before ``-t``."""
    return {sid: {"scene_id": sid, "scenario_id": sid.split("-t")[0], "family": "f", "status": "ok", "score": s}
            for sid, s in scores.items()}


def test_a_constant_shift_has_no_width_and_a_tie_is_zero():
    ids = [f"f-{i}" for i in range(30)]
    a = _records({i: 0.5 for i in ids})
    shifted = paired_difference(a, _records({i: 0.6 for i in ids}))
    assert (shifted.pairs, shifted.clusters) == (30, 30)
    assert shifted.delta == pytest.approx(0.1) and shifted.low == shifted.high == shifted.delta and shifted.excludes_zero
    same = paired_difference(a, a)
    assert (same.delta, same.low, same.high, same.excludes_zero) == (0.0, 0.0, 0.0, False)


def test_the_interval_has_the_width_of_the_mean_difference_and_is_the_same_every_time():
    """200 paired differences ~ N(0.05, 0.1): the 95 % half-width is about 1.96 * 0.1 / sqrt(200) = 0.0139."""
    rng = np.random.default_rng(3)
    a_scores = rng.uniform(0.3, 0.7, 200)
    diffs = rng.normal(0.05, 0.1, 200)
    ids = [f"f-{i}" for i in range(200)]
    a = _records(dict(zip(ids, a_scores)))
    b = _records(dict(zip(ids, a_scores + diffs)))
    d = paired_difference(a, b)
    assert d.delta == pytest.approx(diffs.mean()) and d.low < d.delta < d.high and d.excludes_zero
    expected = 1.96 * diffs.std(ddof=1) / np.sqrt(200)
    assert (d.high - d.low) / 2 == pytest.approx(expected, rel=0.15)
    assert paired_difference(a, b) == d  # seeded
    few = paired_difference({i: a[i] for i in ids[:20]}, {i: b[i] for i in ids[:20]})
    assert few.high - few.low > 2 * (d.high - d.low)  # 10x fewer scenarios: about sqrt(10) wider


def test_records_not_scored_in_both_runs_are_left_out():
    a = _records({"f-1": 0.2, "f-2": 0.4}) | {"f-3": errored("f-3")}
    b = _records({"f-1": 0.3, "f-2": 0.5, "f-3": 0.9, "f-4": 1.0})
    d = paired_difference(a, b)
    assert (d.pairs, d.delta, d.low, d.high) == (2, pytest.approx(0.1), pytest.approx(0.1), pytest.approx(0.1))
    assert paired_difference(_records({"f-1": 0.2}), _records({"f-2": 0.3})) is None
    one = paired_difference(_records({"f-1": 0.2}), _records({"f-1": 0.3}))
    assert one.low is None and one.high is None and not one.excludes_zero


def test_an_evals_scenes_are_resampled_by_their_scenario():
    """Two scenarios of 50 scenes each, one better by 0.2 in B, one worse: resampling scenes would call the mean
    (0.0) precise; resampling the two scenarios spans both."""
    a = _eval_records({f"s{k}-t{t:04d}": 0.5 for k in (1, 2) for t in range(50)})
    b = _eval_records({f"s{k}-t{t:04d}": 0.5 + (0.2 if k == 1 else -0.2) for k in (1, 2) for t in range(50)})
    d = paired_difference(a, b)
    assert (d.pairs, d.clusters) == (100, 2) and d.delta == pytest.approx(0.0)
    assert d.low == pytest.approx(-0.2) and d.high == pytest.approx(0.2)


def test_compare_prints_the_interval_and_the_families_whose_interval_excludes_zero(tmp_path):
    rng = np.random.default_rng(0)
    a_rows, b_rows = [], []
    for family, shift in (("better", 0.2), ("noisy", 0.0)):
        for seed in range(1000, 1020):
            s = float(rng.uniform(0.3, 0.6))
            a_rows.append(scored(f"{family}-{seed}", s))
            b_rows.append(scored(f"{family}-{seed}", s + shift + float(rng.normal(0, 0.05 if shift else 0.2))))
    c = compare_runs(make_run(tmp_path / "a", a_rows, SMALL_CONFIG), make_run(tmp_path / "b", b_rows, SMALL_CONFIG))
    overall, better, noisy = c["overall"]["interval"], c["families"]["better"]["interval"], c["families"]["noisy"]["interval"]
    assert overall["pairs"] == 40 and better["pairs"] == noisy["pairs"] == 20
    assert overall["delta"] == pytest.approx(c["overall"]["metrics"]["epdms"]["delta"])
    assert better["low"] > 0.1 and noisy["low"] < 0 < noisy["high"]
    console = Console(record=True, width=200, file=io.StringIO())
    compare_table(c, console=console)
    text = console.export_text()
    assert f"EPDMS B − A = {overall['delta']:+.3f} over 40 scenarios scored in both, 95% paired bootstrap interval " \
           f"[{overall['low']:+.3f}, {overall['high']:+.3f}]" in text
    assert "families whose EPDMS interval excludes 0: better +" in text and "noisy" not in text.split("excludes 0: ")[-1]
