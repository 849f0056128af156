"""Where scenario families and suites are found, the suite files, and scenario ids ``family-SEED``.

Families (``families/NAME.yaml``) and suites (``suites/NAME.yaml``) are looked up along a search path:
the folders of ``$SIMBENCH_SCENARIOS`` (``os.pathsep``-separated, each holding ``families/`` and/or
``suites/``), then the built-in ``scenarios/`` folder; where two folders hold the same name, the first wins.

A suite file lists ``families`` (names, or ``all``) and ``seeds`` (``{start: S, count: N}`` or a
list), or explicit ``scenarios`` ids. A suite file's own families are those in a ``families/`` folder
beside it (or, for a file in a ``suites/`` folder, beside that folder); its names are looked up there
first, then along the search path, and ``all`` means its own families. ``smoke``: one short scenario
per family (seed 9000); ``test``: seeds 1000-1009 of every family; ``train``: seeds 0-49. Splits never
share a seed. Every bad suite raises :class:`~simbench.util.typed_yaml.SpecError` naming the field.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import scenarios
from simbench.sim.scenario import FAMILY_NAME, ScenarioSpec, load_spec
from simbench.util.typed_yaml import FieldError, SpecError, parse, read_yaml_mapping, show_value, suggestion

SEARCH_PATH_VARIABLE = "SIMBENCH_SCENARIOS"
SCENARIO_ID = re.compile(rf"^(?P<family>{FAMILY_NAME.pattern[1:-1]})-(?P<seed>[0-9]+)$")
MAX_SEED = 2**31 - 1  # SUMO's --seed is a 32-bit integer
MAX_SUITE_SEEDS = 100_000  # seeds of one {start, count} range


def builtin_root() -> Path:
    """The built-in ``scenarios/`` folder (package data)."""
    return Path(scenarios.__file__).resolve().parent


def scenario_roots() -> tuple[Path, ...]:
    """The search path: each folder of ``$SIMBENCH_SCENARIOS`` in order, then the built-in ``scenarios/`` folder
    and its ``real/`` folder (the real-network families and their suites, ``real`` and ``train-real``)."""
    extra = [Path(p) for p in os.environ.get(SEARCH_PATH_VARIABLE, "").split(os.pathsep) if p]
    roots: list[Path] = []
    for root in [*extra, builtin_root(), builtin_root() / "real"]:
        if root.resolve() not in [r.resolve() for r in roots]:
            roots.append(root)
    return tuple(roots)


def add_to_search_path(root: Path) -> None:
    """Put ``root`` first on ``$SIMBENCH_SCENARIOS`` (for this process and the workers it starts), unless it is on it."""
    if root.resolve() in [r.resolve() for r in scenario_roots()]:
        return
    rest = os.environ.get(SEARCH_PATH_VARIABLE, "")
    os.environ[SEARCH_PATH_VARIABLE] = os.pathsep.join(p for p in (str(root.resolve()), rest) if p)


def family_files(root: Path | None = None) -> dict[str, Path]:
    """Family name -> file, from ``root`` alone or else along the search path (the first folder with a name wins)."""
    files: dict[str, Path] = {}
    for folder in (root,) if root else scenario_roots():
        for path in sorted((folder / "families").glob("*.yaml")):
            files.setdefault(path.stem, path)
    return files


def parse_scenario_id(scenario_id: str) -> tuple[str, int]:
    match = SCENARIO_ID.match(scenario_id) if isinstance(scenario_id, str) else None
    if not match:
        raise SpecError(f"scenario id {show_value(scenario_id)}: expected FAMILY-SEED, e.g. braking_lead-0003")
    return match["family"], int(match["seed"])


def _unknown_family(family: str, files: dict[str, Path]) -> str:
    close = suggestion(family, list(files))
    return f"unknown family {family!r}{f' (did you mean {close!r}?)' if close else ''}; known: {', '.join(sorted(files))}"


def load_scenario(scenario_id: str, root: Path | None = None) -> tuple[ScenarioSpec, Path]:
    """The spec of ``family-SEED`` and the folder its family file lives in."""
    family, seed = parse_scenario_id(scenario_id)
    files = family_files(root)
    if family not in files:
        raise SpecError(f"scenario {scenario_id!r}: {_unknown_family(family, files)}")
    return load_spec(files[family], seed), files[family].parent


@dataclass(frozen=True, slots=True)
class SeedRange:
    """``seeds: {start: S, count: N}``: seeds S .. S + N - 1."""

    start: int
    count: int

    def __post_init__(self) -> None:
        if not 0 <= self.start <= MAX_SEED:
            raise FieldError("start", f"expected a seed in [0, {MAX_SEED}], got {self.start}")
        if not 1 <= self.count <= min(MAX_SUITE_SEEDS, MAX_SEED - self.start + 1):
            raise FieldError("count", f"expected 1 to {min(MAX_SUITE_SEEDS, MAX_SEED - self.start + 1)} seeds, got {self.count}")


@dataclass(frozen=True, slots=True)
class SuiteFile:
    """A suite file as written: ``families`` and ``seeds``, or ``scenarios`` ids."""

    description: str = ""
    families: str | tuple[str, ...] = "all"
    seeds: SeedRange | tuple[int, ...] = SeedRange(0, 1)
    scenarios: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        if isinstance(self.families, str) and self.families != "all":
            raise FieldError("families", f"expected 'all' or a list of family names, got {show_value(self.families)}")
        for name in ("families", "seeds", "scenarios"):
            values = getattr(self, name)
            if isinstance(values, tuple):
                _check_list(name, values)
        if isinstance(self.seeds, tuple):
            for i, seed in enumerate(self.seeds):
                if not 0 <= seed <= MAX_SEED:
                    raise FieldError(f"seeds[{i}]", f"expected a seed in [0, {MAX_SEED}], got {seed}")

    def seed_list(self) -> list[int]:
        if isinstance(self.seeds, SeedRange):
            return list(range(self.seeds.start, self.seeds.start + self.seeds.count))
        return list(self.seeds)


def _check_list(field: str, values: tuple) -> None:
    if not values:
        raise FieldError(field, "expected a non-empty list, got []")
    seen = set()
    for i, value in enumerate(values):
        if value in seen:
            raise FieldError(f"{field}[{i}]", f"expected each entry once, got {show_value(value)} a second time")
        seen.add(value)


@dataclass(frozen=True, slots=True)
class Suite:
    name: str
    scenario_ids: tuple[str, ...]


def _own_families(path: Path) -> Path | None:
    """The scenario folder whose ``families/`` belongs to the suite file ``path``: beside it, or beside its ``suites/`` folder."""
    for root in (path.parent, path.parent.parent if path.parent.name == "suites" else None):
        if root is not None and (root / "families").is_dir():
            return root
    return None


def _find_suite(name: str, roots: tuple[Path, ...]) -> Path:
    for root in roots:
        if (root / "suites" / f"{name}.yaml").is_file():
            return root / "suites" / f"{name}.yaml"
    known = sorted({p.stem for root in roots for p in (root / "suites").glob("*.yaml")})
    raise SpecError(f"unknown suite {name!r}; known: {', '.join(known)} (or give a suite .yaml file)")


def load_suite(name_or_file: str, root: Path | None = None) -> Suite:
    """A suite by name (``smoke``, ``test``, ``train``, or one along the search path) or a suite YAML file.

    With ``root``, only that scenario folder is searched. A suite file whose own families folder is not
    on the search path is put on it (:func:`add_to_search_path`), so that the worker processes of a
    run, which look its scenario ids up there, find them.
    """
    roots = (root,) if root else scenario_roots()
    path = Path(name_or_file)
    path = path if path.suffix else _find_suite(name_or_file, roots)
    source = str(path)
    raw = read_yaml_mapping(path, "a mapping with 'families' and 'seeds', or 'scenarios'")
    if "scenarios" in raw and {"families", "seeds"} & set(raw):
        raise SpecError(f"{source}: scenarios: expected either scenarios or families and seeds, not both")
    suite = parse(SuiteFile, raw, source)
    own = _own_families(path)
    if own is not None and root is None:
        add_to_search_path(own)
    files = family_files(own) if own else {}
    for name, family_path in family_files(root).items():
        files.setdefault(name, family_path)  # the suite's own families first
    if suite.scenarios is not None:
        for i, scenario_id in enumerate(suite.scenarios):
            try:
                family, seed = parse_scenario_id(scenario_id)
            except SpecError as e:
                raise SpecError(f"{source}: scenarios[{i}]: {e}") from None
            if family not in files:
                raise SpecError(f"{source}: scenarios[{i}]: {_unknown_family(family, files)}")
            if seed > MAX_SEED:
                raise SpecError(f"{source}: scenarios[{i}]: expected a seed in [0, {MAX_SEED}], got {seed}")
        return Suite(path.stem, suite.scenarios)
    if suite.families == "all":
        families = list(family_files(own) if own else files)  # own families, or all on the search path
    else:
        families = list(suite.families)
        for i, family in enumerate(families):
            if family not in files:
                raise SpecError(f"{source}: families[{i}]: {_unknown_family(family, files)}")
    if not families:
        raise SpecError(f"{source}: families: 'all' found no family files (in {own / 'families' if own else 'the search path'})")
    return Suite(path.stem, tuple(f"{f}-{s:04d}" for s in suite.seed_list() for f in families))
