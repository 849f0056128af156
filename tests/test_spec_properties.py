"""Parsers that never crash: mutated family and suite YAML files raise only :class:`SpecError`, whose message
names the file and a field (or the line and column of a YAML syntax error), and never any other exception
(warnings count as errors). What they accept is a valid scenario spec or a suite of valid scenario ids."""

from __future__ import annotations

import copy
import math
import os
import shutil
import tempfile
import warnings
from pathlib import Path
from unittest import mock

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from simbench.sim.scenario import ScenarioSpec, load_spec
from simbench.sim.suites import SEARCH_PATH_VARIABLE, family_files, load_suite, parse_scenario_id
from simbench.sim.sumo_build import sumo_home
from simbench.util.typed_yaml import SpecError, field_path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_RUN = settings(max_examples=200, deadline=None, derandomize=True, database=None,
                       suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
SLOW_RUN = settings(DEFAULT_RUN, max_examples=10_000)
# A 10,000-example run split in two tests of 5,000, each derandomised from its own name, so that the slow step's two
# workers can share it: as one test, the family files' run was the slow step's longest (218 s of its 9 minutes).
SLOW_HALF = settings(DEFAULT_RUN, max_examples=5_000)

# ---------------------------------------------------------------- the valid files the mutations start from

FAMILY_FILES = [p for folder in ("scenarios", "tests/scenarios") for p in sorted((ROOT / folder / "families").glob("*.yaml"))]
FILE_NETWORK_FAMILY = {  # a network: file: family with a traffic-light programme (the net is copied beside it)
    "family": "grid6_file", "description": "d", "tests": "t", "network": {"file": "grid6.net.xml"},
    "traffic_lights": [
        {"junction": "0/0", "phases": [{"duration": 30.0, "state": "GGrrGGrr"}, {"duration": 3, "state": "yyrryyrr"}]},
    ],
    "ego": {"route": ["left0to0/0", "0/0to1/0"], "position": "$start"},
    "parameters": {"start": {"choice": [10, 20]}, "rate": {"uniform": [0, 600]}},
    "background": {"flows": [{"id": "f", "route": ["left0to0/0"], "rate": "$rate", "depart_lane": "0", "depart_speed": "5"}]},
}
FAMILIES = [yaml.safe_load(p.read_text()) for p in FAMILY_FILES] + [FILE_NETWORK_FAMILY]
FAMILY_KEYS = frozenset(f.name for f in ScenarioSpec.__dataclass_fields__.values())

SUITES = [yaml.safe_load(p.read_text()) for p in sorted((ROOT / "scenarios" / "suites").glob("*.yaml"))] + [
    {"families": ["tiny", "other"], "seeds": [1, 2, 2**31 - 1]},
    {"description": "explicit", "scenarios": ["tiny-0001", "other-0042"]},
]
SUITE_KEYS = frozenset({"description", "families", "seeds", "scenarios"})

# ---------------------------------------------------------------- mutations

NASTY = [
    math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, 10**400, -(10**400), 2**63, 2**31, 0, -1, 0.0, 1, 3.5,
    "", "x", "1.5", "all", ".nan", "ünïcødé 🚗", "a b", ":internal", "\x00", None, True, False, [], {}, [[]], [None],
    [math.nan, 0.0], [1e308, -1e308], {"": 1}, {"start": 0}, {"start": -1, "count": 10**9}, {"uniform": []},
    {"choice": []}, "$", "$nosuch", "$start / 0", "$start * 1e308 * 1e308", "$start ** 2", "1 +", "(" * 200, "+1" * 2000,
    "tiny-0001", "tiny-", "Tiny-٣", "braking_lead", ["left0to0/0"],
]
nasty_values = st.one_of(
    st.sampled_from(NASTY).map(copy.deepcopy),  # a copy: later mutations must not change NASTY itself
    st.text(max_size=6),
    st.integers(),
    st.floats(),
    st.lists(st.one_of(st.floats(), st.text(max_size=3)), max_size=3),
    st.dictionaries(st.text(max_size=4), st.integers(), max_size=2),
)
SPLICES = [":", "- ", "{", "]", "'", "&a", "*b", "!!python/object:os.system", "%", "? "]  # YAML syntax out of place
OPERATIONS = ("replace", "drop", "add", "empty", "wrap", "unwrap", "retype", "truncate", "duplicate", "negate", "scale")


def _children(node) -> list:
    if isinstance(node, dict):
        return list(node)
    if isinstance(node, list):
        return list(range(len(node)))
    return []


@st.composite
def mutate(draw, doc, keys: frozenset):
    """``doc`` with one mutation at a node drawn at a uniformly drawn depth (deep fields as often as shallow ones)."""
    holder = [doc]
    parent, key = holder, 0
    for _ in range(draw(st.integers(0, 6))):
        children = _children(parent[key])
        if not children:
            break
        parent, key = parent[key], draw(st.sampled_from(children))
    value = parent[key]
    op = draw(st.sampled_from(OPERATIONS))
    if op == "replace" or (op == "drop" and parent is holder):
        parent[key] = draw(nasty_values)
    elif op == "drop":
        del parent[key]
    elif op == "add":
        if isinstance(value, dict):
            name = draw(st.one_of(st.text(max_size=8), st.sampled_from(sorted(keys | {"seed", "from", "to_lane"}))))
            value[name] = draw(nasty_values)
        elif isinstance(value, list):
            value.insert(draw(st.integers(0, len(value))), draw(nasty_values))
        else:
            parent[key] = [value, draw(nasty_values)]
    elif op == "empty":
        parent[key] = {} if isinstance(value, dict) else []
    elif op == "wrap":
        parent[key] = [value]
    elif op == "unwrap":
        if isinstance(value, list) and value:
            parent[key] = value[0]
        elif isinstance(value, dict):
            parent[key] = next(iter(value.values()), None)
    elif op == "retype":
        parent[key] = (
            str(value) if isinstance(value, (int, float)) and not isinstance(value, bool)
            else {str(k): v for k, v in enumerate(value)} if isinstance(value, list)
            else list(value.values()) if isinstance(value, dict)
            else [value] if isinstance(value, str) else 1
        )
    elif op == "truncate" and isinstance(value, list):
        parent[key] = value[: draw(st.integers(0, max(len(value) - 1, 0)))]
    elif op == "duplicate" and isinstance(value, list) and value:
        value.append(copy.deepcopy(value[draw(st.integers(0, len(value) - 1))]))
    elif op in ("negate", "scale") and isinstance(value, (int, float)) and not isinstance(value, bool):
        factor = draw(st.sampled_from([0, 1e-300, 1e300, 10**300]))
        try:
            parent[key] = -value if op == "negate" else value * factor
        except OverflowError:  # a huge integer times a float
            parent[key] = value * 10**300
    return holder[0]


@st.composite
def yaml_file(draw, seeds: list, keys: frozenset) -> tuple[bytes, object, dict]:
    """A mutated document as YAML bytes (now and then with its text corrupted too), the document, and the one it started from."""
    original = draw(st.sampled_from(seeds))
    doc = copy.deepcopy(original)
    for _ in range(draw(st.integers(1, 3))):
        doc = draw(mutate(doc, keys))
    text = yaml.safe_dump(doc, allow_unicode=draw(st.booleans()), sort_keys=False)
    cut = draw(st.sampled_from(["none"] * 6 + ["truncate", "splice", "tab", "bom", "latin-1", "nest"]))
    if cut == "truncate":
        text = text[: draw(st.integers(0, len(text)))]
    elif cut == "splice":
        at = draw(st.integers(0, len(text)))
        text = text[:at] + draw(st.sampled_from(SPLICES)) + text[at:]
    elif cut == "tab":
        text = text.replace("  ", "\t", 1)
    elif cut == "bom":
        text = "\ufeff" + text
    elif cut == "nest":  # deeper still: test_yaml_nested_too_deeply_is_a_spec_error (PyYAML is slow on it)
        depth = draw(st.integers(1, 300))
        text = "a: " + "[" * depth + "]" * depth
    return text.encode("latin-1" if cut == "latin-1" else "utf-8", errors="replace"), doc, original


# ---------------------------------------------------------------- the property


def _assert_names_a_field(message: str, source: str, keys: frozenset, data: bytes) -> None:
    """``source: <field path>: ...`` where the path starts at a key of the format or of the file (an unknown
    key is named by itself); a YAML syntax error names its line and column instead."""
    assert "\n" not in message, message
    assert message.startswith(f"{source}: "), message
    rest = message[len(source) + 2 :]
    if rest.startswith(("line ", "not valid YAML", "expected a mapping")):
        return
    doc = yaml.safe_load(data)  # what the loader read (the text may have been corrupted after the mutation)
    present = {field_path("", k) for k in doc} if isinstance(doc, dict) else set()
    assert any(rest.startswith(f"{key}:") or rest.startswith(f"{key}.") or rest.startswith(f"{key}[")
               for key in keys | present | {"<top>"}), message


def _raises_only_spec_errors(call, source: str, keys: frozenset, data: bytes):
    """What ``call()`` returns, or None when it raised a SpecError naming a field; any other exception fails the test."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            return call()
        except SpecError as e:
            _assert_names_a_field(str(e), source, keys, data)
            return None


@pytest.fixture(scope="module")
def folders():
    """A scenario folder: ``families/`` (two family files and the grid6 net) and ``suites/`` for the mutated files."""
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        (root / "families").mkdir()
        (root / "suites").mkdir()
        shutil.copy(sumo_home() / "tools" / "game" / "grid6" / "grid6.net.xml", root / "families")
        for name in ("tiny", "other"):
            (root / "families" / f"{name}.yaml").write_text(f"family: {name}\n")
        yield root


def _check_family(root: Path, data: bytes, doc, original: dict, seed: int) -> None:
    path = root / "families" / f"{original['family']}.yaml"  # the name the unmutated file must have
    path.write_bytes(data)
    try:
        spec = _raises_only_spec_errors(lambda: load_spec(path, seed), str(path), FAMILY_KEYS, data)
    finally:
        path.unlink()
    if spec is not None:
        assert isinstance(spec, ScenarioSpec) and spec.seed == seed and spec.family == path.stem
        assert parse_scenario_id(spec.scenario_id) == (spec.family, seed)


def _check_suite(root: Path, data: bytes, doc, original: dict) -> None:
    path = root / "suites" / "mutated.yaml"
    path.write_bytes(data)
    with mock.patch.dict(os.environ, {SEARCH_PATH_VARIABLE: ""}):  # load_suite may put the suite's folder on the path
        suite = _raises_only_spec_errors(lambda: load_suite(str(path)), str(path), SUITE_KEYS, data)
        known = set(family_files(root)) | set(family_files())
    if suite is not None:
        assert suite.scenario_ids and len(set(suite.scenario_ids)) == len(suite.scenario_ids)
        assert all(parse_scenario_id(s)[0] in known for s in suite.scenario_ids)


seeds = st.one_of(st.sampled_from([0, 1, 9000]), st.integers(0, 2**31 - 1))


@DEFAULT_RUN
@given(file=yaml_file(FAMILIES, FAMILY_KEYS), seed=seeds)
def test_mutated_family_yaml_raises_only_spec_errors_naming_a_field(folders, file, seed):
    _check_family(folders, *file, seed)


@pytest.mark.slow
@SLOW_HALF
@given(file=yaml_file(FAMILIES, FAMILY_KEYS), seed=seeds)
def test_mutated_family_yaml_raises_only_spec_errors_naming_a_field_10k_part_1(folders, file, seed):
    _check_family(folders, *file, seed)


@pytest.mark.slow
@SLOW_HALF
@given(file=yaml_file(FAMILIES, FAMILY_KEYS), seed=seeds)
def test_mutated_family_yaml_raises_only_spec_errors_naming_a_field_10k_part_2(folders, file, seed):
    _check_family(folders, *file, seed)


@DEFAULT_RUN
@given(file=yaml_file(SUITES, SUITE_KEYS))
def test_mutated_suite_yaml_raises_only_spec_errors_naming_a_field(folders, file):
    _check_suite(folders, *file)


@pytest.mark.slow
@SLOW_RUN
@given(file=yaml_file(SUITES, SUITE_KEYS))
def test_mutated_suite_yaml_raises_only_spec_errors_naming_a_field_10k(folders, file):
    _check_suite(folders, *file)


def test_the_seed_files_are_valid(folders):
    for doc in FAMILIES:
        data = yaml.safe_dump(doc).encode()
        path = folders / "families" / f"{doc['family']}.yaml"
        path.write_bytes(data)
        assert load_spec(path, 1).family == doc["family"]
        path.unlink()
    with mock.patch.dict(os.environ, {SEARCH_PATH_VARIABLE: ""}):
        for doc in SUITES:
            (folders / "suites" / "seed.yaml").write_bytes(yaml.safe_dump(doc).encode())
            assert load_suite(str(folders / "suites" / "seed.yaml")).scenario_ids


def test_yaml_nested_too_deeply_is_a_spec_error(folders):
    path = folders / "families" / "deep.yaml"
    path.write_text("family: deep\nnetwork: " + "[" * 1000 + "]" * 1000 + "\n")
    with pytest.raises(SpecError, match=r"deep\.yaml: not valid YAML: nested too deeply"):
        load_spec(path)
    path.unlink()
