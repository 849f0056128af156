"""Progress of long commands: what the running tally counts, and resumed runs starting from what they have."""

from __future__ import annotations

import json

import numpy as np
import pytest

from simbench.eval.closed_loop import RunConfig, run_config_record, run_suite
from simbench.report.progress import Tally
from simbench.sim.suites import load_suite


def ok(epdms: float, nc: float = 1.0) -> dict:
    return {"status": "ok", "scores": {"nc": nc, "dac": 1.0, "ddc": 1.0, "tlc": 1.0, "epdms": epdms}}


def test_tally_counts_failures_and_errors_and_averages_ok_scores():
    tally = Tally("EPDMS")
    for record in (ok(0.9), ok(0.0, nc=0.0), {"status": "error", "error": "x"}, ok(0.6)):
        tally.add(record)
    assert (tally.failures, tally.errors) == (2, 1)  # the NC failure and the error
    assert tally.info() == f"failures 2 (errors 1)  mean EPDMS {np.mean([0.9, 0.0, 0.6]):.3f}"


def test_tally_of_eval_rows_leaves_two_stage_groups_out():
    tally = Tally("score")
    tally.add({"status": "ok", "score": 0.5, "filtered": {"nc": 1.0}})
    tally.add({"status": "ok", "score": 0.1, "filtered": {}, "group": "x@0040"})
    assert tally.scores == [0.5] and tally.info() == "failures 0 (errors 0)  mean score 0.500"


@pytest.mark.usefixtures("fixture_scenarios")
def test_a_resumed_run_reports_what_it_already_has_before_the_rest(tmp_path):
    ids = load_suite("fixtures").scenario_ids
    run_suite(RunConfig("constant_velocity", "fixtures", ids[:1], tmp_path / "run", workers=1, record="none"))
    resumed = RunConfig("constant_velocity", "fixtures", ids, tmp_path / "run", workers=1, resume=True, record="none")
    # As if the whole suite's run had stopped after its first scenario (a resume continues only that run).
    (tmp_path / "run" / "config.json").write_text(json.dumps(run_config_record(resumed, "1")))
    seen: list[tuple[str, object]] = []
    run_suite(resumed,
            on_result=lambda r: seen.append(("result", r["scenario_id"])),
            on_resume=lambda records: seen.append(("resume", [r["scenario_id"] for r in records])))
    assert seen[0] == ("resume", [ids[0]])
    assert sorted(s for kind, s in seen[1:]) == sorted(ids[1:]) and all(kind == "result" for kind, _ in seen[1:])
