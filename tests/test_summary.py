"""A results folder's summary does not depend on the order in which its records were written."""

from __future__ import annotations

import random

import numpy as np

from simbench.report.summary import summarise, summarise_eval

# Values whose float sum depends on the order they are added in.
VALUES = [0.1, 0.2, 0.3, 0.7, 0.9, 0.11, 0.13, 0.17, 0.19, 0.23, 0.29, 0.31]


def _run_records() -> list[dict]:
    return [{"scenario_id": f"fam{k % 2}-{k:04d}", "family": f"fam{k % 2}", "status": "ok", "scores": {"epdms": v, "ep": v}}
            for k, v in enumerate(VALUES)]


def _eval_records() -> list[dict]:
    return [{"scene_id": f"s{k:03d}", "family": "f", "status": "ok", "score": v, "filtered": {"ep": v}, "raw": {"ep": v}}
            for k, v in enumerate(VALUES)]


def test_the_order_of_the_values_matters_for_a_plain_mean():
    means = {float(np.mean(random.Random(seed).sample(VALUES, len(VALUES)))) for seed in range(20)}
    assert len(means) > 1  # else this file tests nothing


def test_run_summary_is_the_same_in_any_record_order():
    records = _run_records()
    expected = summarise(records)
    for seed in range(20):
        shuffled = records[:]
        random.Random(seed).shuffle(shuffled)
        assert summarise(shuffled) == expected


def test_eval_summary_is_the_same_in_any_record_order():
    records = _eval_records()
    expected = summarise_eval(records, "navsim-v2.2")
    for seed in range(20):
        shuffled = records[:]
        random.Random(seed).shuffle(shuffled)
        assert summarise_eval(shuffled, "navsim-v2.2") == expected
