"""Scenario YAML: bad specs name the file, the field, what was expected and what was given."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from simbench.sim.scenario import load_spec, sample_parameters
from simbench.sim.suites import family_files, load_suite, parse_scenario_id
from simbench.util.typed_yaml import SpecError

GOOD = {
    "family": "tiny",
    "description": "d",
    "tests": "t",
    "network": {"plain": {"nodes": [{"id": "A", "x": 0.0, "y": 0.0}, {"id": "B", "x": 100.0, "y": 0.0}],
                          "edges": [{"id": "AB", "from": "A", "to": "B"}]}},
    "ego": {"route": ["AB"], "position": 10.0},
    "parameters": {"speed": {"uniform": [5.0, 10.0]}},
    "actors": [{"id": "lead", "kind": "vehicle", "route": ["AB"], "position": "$speed * 2 + 20", "speed": "$speed"}],
}


def write(tmp_path: Path, data: dict) -> Path:
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def edited(change) -> dict:
    data = yaml.safe_load(yaml.safe_dump(GOOD))
    change(data)
    return data


def test_a_good_spec_resolves_its_parameters_per_seed(tmp_path):
    a, b = load_spec(write(tmp_path, GOOD), seed=1), load_spec(write(tmp_path, GOOD), seed=2)
    assert 5.0 <= a.actors[0].speed <= 10.0
    assert a.actors[0].position == pytest.approx(a.actors[0].speed * 2 + 20)
    assert a.actors[0].speed != b.actors[0].speed
    assert load_spec(write(tmp_path, GOOD), seed=1) == a  # reproducible
    assert a.scenario_id == "tiny-0001" and a.content_hash() != b.content_hash()


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda d: d["ego"].pop("route"), r"tiny\.yaml: ego\.route: required field is missing \(expected list of str\)"),
        (lambda d: d["ego"].__setitem__("lane_count", 2), r"ego\.lane_count: unknown key 'lane_count' \(did you mean 'lane'\?\)"),
        (lambda d: d.__setitem__("duration", "long"), r"duration: expected a number, got 'long'"),
        (
            lambda d: d["network"]["plain"]["edges"][0].__setitem__("lanes", 1.5),
            r"network\.plain\.edges\[0\]\.lanes: expected an integer, got 1\.5",
        ),
        (
            lambda d: d["actors"][0].__setitem__("kind", "truck"),
            r"actors\[0\]\.kind: expected one of 'vehicle', 'parked', 'pedestrian', got 'truck'",
        ),
        (
            lambda d: d["actors"][0].__setitem__("speed", "$sped"),
            r"actors\[0\]\.speed: unknown parameter \$sped; parameters: speed",
        ),
        (lambda d: d["ego"].__setitem__("route", ["AB", "BC"]), r"ego\.route\[1\]: expected an edge id of the network, got 'BC'"),
        (
            lambda d: d["network"].__setitem__("grid", {"number": 3}),
            r"network: expected exactly one of plain, grid, file; got \['plain', 'grid'\]",
        ),
        (
            lambda d: d["actors"][0].__setitem__("type", "bus"),
            r"actors\[0\]\.type: expected one of the vehicle types \['car'\], got 'bus'",
        ),
    ],
)
def test_bad_specs_name_the_field(tmp_path, change, message):
    with pytest.raises(SpecError, match=message):
        load_spec(write(tmp_path, edited(change)), seed=0)


def test_parameter_draws_do_not_depend_on_the_process():
    # Fixed values: a change in how seeds map to draws would silently change every scenario.
    import subprocess
    import sys

    from simbench.sim.scenario import Parameter

    draws = sample_parameters({"gap": Parameter(uniform=(20.0, 40.0)), "k": Parameter(choice=(1.0, 2.0, 3.0))}, "braking_lead", 3)
    assert draws == {"gap": 29.821, "k": 2.0}  # pinned: every scenario of every suite is built from such draws
    code = (
        "from simbench.sim.scenario import Parameter, sample_parameters\n"
        "print(sample_parameters({'gap': Parameter(uniform=(20.0, 40.0)), 'k': Parameter(choice=(1.0, 2.0, 3.0))}, "
        "'braking_lead', 3))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, env={"PYTHONHASHSEED": "123", "PATH": ""}
    ).stdout
    assert out.strip() == str(draws)  # another process, another hash seed: the same draws


def test_suites_list_valid_ids_and_never_share_seeds():
    smoke, test, train = (load_suite(n) for n in ("smoke", "test", "train"))
    families = set(family_files())
    assert {parse_scenario_id(s)[0] for s in smoke.scenario_ids} == families
    assert len(test.scenario_ids) >= 100 and len(train.scenario_ids) >= 500
    seeds = {
        name: {parse_scenario_id(s)[1] for s in suite.scenario_ids}
        for name, suite in (("smoke", smoke), ("test", test), ("train", train))
    }
    assert not (seeds["test"] & seeds["train"]) and not (seeds["smoke"] & (seeds["test"] | seeds["train"]))


def test_unknown_suite_and_bad_id_are_clear():
    with pytest.raises(SpecError, match="unknown suite 'nightly'; known: smoke, test, train"):
        load_suite("nightly")
    with pytest.raises(SpecError, match="expected FAMILY-SEED"):
        parse_scenario_id("braking lead")
