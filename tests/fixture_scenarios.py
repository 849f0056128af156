"""The fixture scenarios in tests/scenarios, compiled (importable by the tests: a conftest is not a module to import from)."""

from __future__ import annotations

from pathlib import Path

from simbench.sim.suites import load_scenario
from simbench.sim.sumo_build import BuiltScenario, build

FIXTURES = Path(__file__).parent / "scenarios"


def built(scenario_id: str) -> BuiltScenario:
    """The compiled fixture scenario ``FAMILY-SEED`` (the tests' environment points SIMBENCH_SCENARIOS at FIXTURES)."""
    spec, folder = load_scenario(scenario_id)
    return build(spec, folder)
