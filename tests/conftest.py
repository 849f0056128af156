"""Shared fixtures: tests that drive SUMO use the fixture scenarios in tests/scenarios and a private build cache."""

from __future__ import annotations

from pathlib import Path

import pytest

FIXTURES = Path(__file__).parent / "scenarios"


@pytest.fixture
def fixture_scenarios(monkeypatch, tmp_path_factory):
    monkeypatch.setenv("SIMBENCH_SCENARIOS", str(FIXTURES))
    monkeypatch.setenv("SIMBENCH_CACHE", str(tmp_path_factory.getbasetemp() / "sumo-cache"))


def built(scenario_id: str):
    """The compiled fixture scenario ``FAMILY-SEED``."""
    from simbench.suites import load_scenario
    from simbench.sumo_build import build

    spec, folder = load_scenario(scenario_id)
    return build(spec, folder)
