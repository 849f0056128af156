"""``simbench solvability``: per family, the share of seeds in which each run passes every multiplier."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from report_fixtures import error_record, make_run, run_record

from simbench.report.folder import load_results_folder
from simbench.report.solvability import family_passes, markdown, solvability


@pytest.fixture
def runs(tmp_path):
    expert = make_run(tmp_path / "expert-test", [
        run_record("cut_in-1000", "cut_in", 0.9), run_record("cut_in-1001", "cut_in", 0.5, nc=0.5),
        run_record("braking_lead-1000", "braking_lead", 0.8), run_record("braking_lead-1001", "braking_lead", 0.8),
    ], {"kind": "run", "policy": "expert", "suite": "test"})
    pdm = make_run(tmp_path / "pdm-test", [
        run_record("cut_in-1000", "cut_in", 0.0, dac=0.0, nc=0.0), error_record("cut_in-1001", "cut_in", "boom"),
        run_record("braking_lead-1000", "braking_lead", 0.0, nc=0.0),
        run_record("braking_lead-1001", "braking_lead", 0.0, ttc=0.0),
    ], {"kind": "run", "policy": "pdm_closed", "suite": "test"})
    return expert, pdm


def test_family_passes_count_every_multiplier_and_errors_as_not_passed(runs):
    expert, pdm = (family_passes(load_results_folder(r)) for r in runs)
    assert (expert["cut_in"].passed, expert["cut_in"].scenarios, expert["cut_in"].failing) == (1, 2, {"nc": 1})
    assert expert["braking_lead"].share == 1.0
    assert (pdm["cut_in"].passed, pdm["cut_in"].errors, pdm["cut_in"].failing) == (0, 1, {"nc": 1, "dac": 1})
    assert pdm["braking_lead"].passed == 1  # TTC is a weighted term, not a multiplier


def test_the_report_says_which_families_some_run_solves(runs, tmp_path):
    unsolved = make_run(tmp_path / "cv", [run_record("roundabout-1000", "roundabout", 0.0, dac=0.0)],
                        {"kind": "run", "policy": "constant_velocity", "suite": "test"})
    report = solvability([*runs, unsolved])
    assert report["runs"] == ["expert", "pdm_closed", "constant_velocity"]
    assert report["families"]["cut_in"]["solved"] and not report["families"]["roundabout"]["solved"]
    text = markdown(report)
    assert "| cut_in | 50% (1/2; NC 1) | 0% (0/2; NC 1, DAC 1, 1 errors) |  |" in text
    assert "| roundabout (no run passes) |" in text


def test_the_command_prints_the_table_and_json(runs):
    out = subprocess.run([sys.executable, "-m", "simbench.cli", "solvability", *map(str, runs)], capture_output=True, text=True)
    assert out.returncode == 0 and "| braking_lead | 100% (2/2) | 50% (1/2; NC 1) |" in out.stdout
    out = subprocess.run([sys.executable, "-m", "simbench.cli", "solvability", "--json", *map(str, runs)],
                         capture_output=True, text=True)
    assert json.loads(out.stdout)["families"]["cut_in"]["passes"]["expert"]["share"] == 0.5
    bad = subprocess.run([sys.executable, "-m", "simbench.cli", "solvability", "/nonexistent"], capture_output=True, text=True)
    assert bad.returncode == 2 and "simbench solvability:" in bad.stderr
