"""Shared fixtures: tests that drive SUMO use the fixture scenarios in tests/scenarios and a private build cache."""

from __future__ import annotations

import os

import pytest
from fixture_scenarios import FIXTURES

from simbench.sim.suites import SEARCH_PATH_VARIABLE


@pytest.fixture(autouse=True)
def _scenario_search_path_restored():
    """``load_suite`` of a suite file adds its families folder to the search path (for the worker processes it
    spawns); a test's folder must not stay on it for the next test."""
    before = os.environ.get(SEARCH_PATH_VARIABLE)
    yield
    if before is None:
        os.environ.pop(SEARCH_PATH_VARIABLE, None)
    else:
        os.environ[SEARCH_PATH_VARIABLE] = before


@pytest.fixture
def fixture_scenarios(monkeypatch, tmp_path_factory):
    monkeypatch.setenv("SIMBENCH_SCENARIOS", str(FIXTURES))
    monkeypatch.setenv("SIMBENCH_CACHE", str(tmp_path_factory.getbasetemp() / "sumo-cache"))

