"""Every family of the built-in smoke suite runs end to end with idm and constant_velocity, and idm is better."""

from __future__ import annotations

import pytest

from simbench.eval.closed_loop import RunConfig, run_suite
from simbench.sim.suites import builtin_root, family_files, load_suite


@pytest.fixture(scope="module")
def smoke_runs(tmp_path_factory):
    cache = tmp_path_factory.mktemp("cache")
    ids = load_suite("smoke").scenario_ids
    # idm takes the default path (each plan scored against PDM-Closed); constant_velocity skips it, for time.
    return {
        policy: run_suite(RunConfig(policy, "smoke", ids, tmp_path_factory.mktemp(policy), workers=2, cache_dir=cache,
                                    plan_references=policy == "idm"))
        for policy in ("idm", "constant_velocity")
    }


@pytest.mark.parametrize("policy", ["idm", "constant_velocity"])
def test_every_smoke_family_runs_end_to_end(smoke_runs, policy):
    records, summary = smoke_runs[policy]
    errors = {r["scenario_id"]: r["error"].splitlines()[0] for r in records if r["status"] != "ok"}
    assert not errors, errors
    assert set(summary["families"]) == set(family_files(builtin_root()))  # the synthetic families
    for r in records:
        assert r["plans"] > 0 and r["duration_s"] > 0
        assert r["plan_reference"] == ("pdm_closed" if policy == "idm" else "none (EP against the plan's own progress)")
        assert 0.0 <= r["scores"]["epdms"] <= 1.0 and 0.0 <= r["scores"]["pdms"] <= 1.0


def test_idm_scores_higher_than_constant_velocity_overall(smoke_runs):
    idm = smoke_runs["idm"][1]["overall"]["means"]
    cv = smoke_runs["constant_velocity"][1]["overall"]["means"]
    assert idm["epdms"] > cv["epdms"] and idm["pdms"] > cv["pdms"]
    assert idm["nc"] >= cv["nc"]
