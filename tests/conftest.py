"""Shared fixtures: tests that drive SUMO use the fixture scenarios in tests/scenarios and a private build cache."""

from __future__ import annotations

import pytest
from fixture_scenarios import FIXTURES


@pytest.fixture
def fixture_scenarios(monkeypatch, tmp_path_factory):
    monkeypatch.setenv("SIMBENCH_SCENARIOS", str(FIXTURES))
    monkeypatch.setenv("SIMBENCH_CACHE", str(tmp_path_factory.getbasetemp() / "sumo-cache"))

