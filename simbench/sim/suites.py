"""The built-in scenario families and suites under ``scenarios/``, and scenario ids ``family-SEED``.

A suite file lists ``families`` (names, or ``all``) and ``seeds`` (``{start: S, count: N}`` or a
list), or explicit ``scenarios`` ids. ``smoke``: one short scenario per family (seed 9000);
``test``: seeds 1000-1009 of every family; ``train``: seeds 0-49. Splits never share a seed.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import scenarios
from simbench.sim.scenario import ScenarioSpec, load_spec
from simbench.util.typed_yaml import SpecError, read_yaml_mapping

SCENARIO_ID = re.compile(r"^(?P<family>[A-Za-z0-9_]+)-(?P<seed>\d+)$")


def scenarios_root() -> Path:
    """The ``scenarios/`` folder (package data), or ``$SIMBENCH_SCENARIOS`` (a folder with ``families/`` and ``suites/``)."""
    override = os.environ.get("SIMBENCH_SCENARIOS")
    if override:
        return Path(override)

    return Path(scenarios.__file__).resolve().parent


def family_files(root: Path | None = None) -> dict[str, Path]:
    root = root or scenarios_root()
    return {p.stem: p for p in sorted((root / "families").glob("*.yaml"))}


def parse_scenario_id(scenario_id: str) -> tuple[str, int]:
    match = SCENARIO_ID.match(scenario_id)
    if not match:
        raise SpecError(f"scenario id {scenario_id!r}: expected FAMILY-SEED, e.g. braking_lead-0003")
    return match["family"], int(match["seed"])


def load_scenario(scenario_id: str, root: Path | None = None) -> tuple[ScenarioSpec, Path]:
    """The spec of ``family-SEED`` and the folder its family file lives in."""
    family, seed = parse_scenario_id(scenario_id)
    files = family_files(root)
    if family not in files:
        raise SpecError(f"scenario {scenario_id!r}: unknown family {family!r}; known: {', '.join(files)}")
    return load_spec(files[family], seed), files[family].parent


@dataclass(frozen=True, slots=True)
class Suite:
    name: str
    scenario_ids: tuple[str, ...]


def load_suite(name_or_file: str, root: Path | None = None) -> Suite:
    """A built-in suite by name (``smoke``, ``test``, ``train``) or a suite YAML file."""
    root = root or scenarios_root()
    path = Path(name_or_file)
    if not path.suffix:
        path = root / "suites" / f"{name_or_file}.yaml"
        if not path.exists():
            known = sorted(p.stem for p in (root / "suites").glob("*.yaml"))
            raise SpecError(f"unknown suite {name_or_file!r}; known: {', '.join(known)} (or give a suite .yaml file)")
    raw = read_yaml_mapping(path, "a mapping with 'families' and 'seeds', or 'scenarios'")
    unknown = sorted(set(raw) - {"description", "families", "seeds", "scenarios"})
    if unknown:
        raise SpecError(f"{path}: {unknown[0]}: unknown key; known keys: description, families, seeds, scenarios")
    if "scenarios" in raw:
        ids = [str(s) for s in raw["scenarios"]]
        for s in ids:
            parse_scenario_id(s)
        return Suite(path.stem, tuple(ids))
    families = list(family_files(root)) if raw.get("families", "all") == "all" else list(raw["families"])
    missing = [f for f in families if f not in family_files(root)]
    if missing:
        raise SpecError(f"{path}: families: unknown {missing}; known: {', '.join(family_files(root))}")
    seeds = raw.get("seeds", {"start": 0, "count": 1})
    seed_list = list(range(seeds["start"], seeds["start"] + seeds["count"])) if isinstance(seeds, dict) else list(seeds)
    return Suite(path.stem, tuple(f"{f}-{s:04d}" for s in seed_list for f in families))
