"""Scenario YAML: bad specs name the file, the field, what was expected and what was given."""

from __future__ import annotations

import os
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
        (lambda d: d["ego"].pop("route"),
         r"tiny\.yaml: ego\.route: expected exactly one of route \(a list of edge ids\) and draw_route, got neither"),
        (lambda d: d["ego"].__setitem__("lane_count", 2), r"ego\.lane_count: unknown key 'lane_count' \(did you mean 'lane'\?\)"),
        (lambda d: d.__setitem__("duration", "long"), r"duration: expected a number, got 'long'"),
        (
            lambda d: d["network"]["plain"]["edges"][0].__setitem__("lanes", 1.5),
            r"network\.plain\.edges\[0\]\.lanes: expected an integer, got 1\.5",
        ),
        (
            lambda d: d["actors"][0].__setitem__("kind", "truck"),
            r"actors\[0\]\.kind: expected one of 'vehicle', 'parked', 'bicycle', 'pedestrian', got 'truck'",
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
            r"actors\[0\]\.type: expected one of the vehicle types \['bicycle', 'car'\], got 'bus'",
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
    names = ("smoke", "test", "train", "val")
    suites = {n: load_suite(n) for n in names}
    families = set(family_files(BUILTIN))  # the synthetic families; the real-network ones have suites of their own
    for name in ("smoke", "val"):
        assert {parse_scenario_id(s)[0] for s in suites[name].scenario_ids} == families
    assert len(suites["test"].scenario_ids) >= 100 and len(suites["train"].scenario_ids) >= 500
    assert len(suites["val"].scenario_ids) == len(suites["test"].scenario_ids)  # as many as the figures it stands in for
    seeds = {name: {parse_scenario_id(s)[1] for s in suite.scenario_ids} for name, suite in suites.items()}
    for k, a in enumerate(names):
        for b in names[k + 1:]:
            assert not seeds[a] & seeds[b], (a, b)


def test_unknown_suite_and_bad_id_are_clear():
    with pytest.raises(SpecError, match="unknown suite 'nightly'; known: real, smoke, test, train, train-real, val"):
        load_suite("nightly")
    with pytest.raises(SpecError, match="expected FAMILY-SEED"):
        parse_scenario_id("braking lead")


# --- broken family files, values SUMO refuses, the search path (issue 10: bugs 2, 4, 5, 8) -----------------


def test_a_yaml_syntax_error_is_one_line_with_line_and_column(tmp_path):
    path = tmp_path / "tiny.yaml"
    path.write_text("family: tiny\ndescription: d\nego: {route: [AB], position: 10: 3}\n")
    with pytest.raises(SpecError) as error:
        load_spec(path)
    message = str(error.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: line 3, column ") and "not valid YAML: " in message
    assert "the line reads 'ego: {route: [AB], position: 10: 3}'" in message


def test_the_family_value_must_be_the_file_name(tmp_path):
    with pytest.raises(SpecError, match=r"tiny\.yaml: family: expected 'tiny' \(the file's name\), got 'tiny_v2'"):
        load_spec(write(tmp_path, edited(lambda d: d.__setitem__("family", "tiny_v2"))))
    bad_name = tmp_path / "tiny-2.yaml"
    bad_name.write_text(yaml.safe_dump(GOOD | {"family": "tiny-2"}))
    with pytest.raises(SpecError, match=r"family: expected a file name of letters, digits and _ .*, got 'tiny-2'"):
        load_spec(bad_name)


@pytest.mark.parametrize(
    "key, hint",
    [("lane_count", None), ("duraton", "duration"), ("vehicle_type", "vehicle_types"), ("desc", "description")],
)
def test_an_unknown_key_gets_a_suggestion_only_when_close(tmp_path, key, hint):
    with pytest.raises(SpecError, match=rf"{key}: unknown key '{key}'") as error:
        load_spec(write(tmp_path, edited(lambda d: d.__setitem__(key, 1))))
    if hint is None:
        assert "did you mean" not in str(error.value)
    else:
        assert f"(did you mean {hint!r}?)" in str(error.value)


def test_scenarios_list_lists_every_family_and_a_broken_ones_error_on_its_line(tmp_path, monkeypatch, capsys):
    from simbench.cli import main

    (tmp_path / "families").mkdir()
    (tmp_path / "families" / "broken.yaml").write_text("family: broken\ndescription: [unclosed\n")
    (tmp_path / "families" / "renamed.yaml").write_text(yaml.safe_dump(GOOD))  # family: tiny
    monkeypatch.setenv("SIMBENCH_SCENARIOS", str(tmp_path))
    assert main(["scenarios", "list"]) == 2
    lines = {line.split()[0]: line for line in capsys.readouterr().out.splitlines()}
    builtin = set(family_files(BUILTIN)) | set(family_files(BUILTIN / "real"))
    assert set(lines) == {"broken", "renamed"} | builtin  # the built-in ones too
    assert "BROKEN: " in lines["broken"] and "broken.yaml: line 3, column 1: not valid YAML" in lines["broken"]
    assert "family: expected 'renamed' (the file's name), got 'tiny'" in lines["renamed"]
    assert lines["braking_lead"].split(None, 1)[1].startswith("Two-lane road")


BUILTIN = Path(__file__).resolve().parent.parent / "scenarios"


def flow(**changes) -> dict:
    return edited(lambda d: d.__setitem__("background", {"flows": [{"id": "main", "route": ["AB"], "rate": 600} | changes]}))


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"rate": -1}, r"background\.flows\[0\]\.rate: expected a value >= 0 and <= 3\.6e\+06 veh/h \(0: no flow\), got -1"),
        ({"rate": 1e9}, r"background\.flows\[0\]\.rate: expected .*<= 3\.6e\+06"),
        ({"begin": 10, "end": 5}, r"background\.flows\[0\]\.end: expected a time >= begin \(10 s\), got 5"),
        ({"depart_lane": "prefer"}, r"background\.flows\[0\]\.depart_lane: expected one of random, free, .* or a lane index"),
        ({"depart_speed": "fast"}, r"background\.flows\[0\]\.depart_speed: expected one of random, max, .* or a speed >= 0"),
        ({"id": "main flow"}, r"background\.flows\[0\]\.id: expected a SUMO id .*, got 'main flow'"),
        ({"route": []}, r"background\.flows\[0\]\.route: expected a non-empty list of edge ids, got \[\]"),
    ],
)
def test_flow_values_sumo_would_refuse_are_refused_when_parsed(tmp_path, changes, message):
    with pytest.raises(SpecError, match=message):
        load_spec(write(tmp_path, flow(**changes)))


def test_a_flow_of_rate_zero_is_no_flow(tmp_path, fixture_scenarios):
    from simbench.sim.sumo_build import build

    spec = load_spec(write(tmp_path, flow(rate=0, depart_lane="0", depart_speed="5.5")), seed=1)
    assert spec.background.flows[0].rate == 0
    routes = build(spec, tmp_path).route_file.read_text()
    assert "<flow" not in routes and "route_main" not in routes  # SUMO refuses a flow of rate 0; none is written


@pytest.mark.parametrize(
    "change, message",
    [
        (
            lambda d: d.__setitem__("traffic_lights", [{"junction": "A", "phases": [{"duration": 30, "state": "G"}]}]),
            r"traffic_lights\[0\]\.junction: expected a node of type traffic_light \(none in this network\), got 'A'",
        ),
        (
            lambda d: d.update(network={"grid": {"traffic_lights": False}}, traffic_lights=[
                {"junction": "A0", "phases": [{"duration": 30, "state": "GGrr"}]}]),
            r"traffic_lights: expected none, as the grid has no traffic lights to programme",
        ),
        (
            lambda d: d["network"]["plain"].__setitem__("connections", [{"from": "AB", "to": "AB", "to_lane": 0}]),
            r"network\.plain\.connections\[0\]\.from_lane: expected from_lane and to_lane both >= 0 or both -1, got -1 and 0",
        ),
        (
            lambda d: d.__setitem__("traffic_lights", [{"junction": "A", "phases": [{"duration": 30, "state": "Gx"}]}]),
            r"traffic_lights\[0\]\.phases\[0\]\.state: expected one SUMO link state \(r, y, g, G, s, u, o, O\) per",
        ),
        (lambda d: d["network"].update(plain=None, file="maps/town.net.xml"), r"network\.file: no such file 'maps/town\.net"),
        (lambda d: d["network"].update(plain=None, file="town.shp"),
         r"network\.file: expected a \.net\.xml, \.net\.xml\.gz, \.osm, \.xodr file"),
        (lambda d: d["actors"][0].__setitem__("id", "ego"), r"actors\[0\]\.id: expected an id other than 'ego'"),
        (lambda d: d["parameters"].__setitem__("k", {"choice": []}), r"parameters\.k\.choice: expected a non-empty list"),
        (lambda d: d["actors"][0].__setitem__("speed", "$speed / 0"), r"actors\[0\]\.speed: cannot evaluate '\$speed / 0'"),
        (lambda d: d.__setitem__("duration", 10**400), r"duration: expected a finite number, got 1000000"),
    ],
)
def test_fields_a_network_or_sumo_cannot_honour_are_errors(tmp_path, change, message):
    with pytest.raises(SpecError, match=message):
        load_spec(write(tmp_path, edited(change)), seed=0)


def test_suite_seeds_without_count_name_the_field(tmp_path):
    (tmp_path / "families").mkdir()
    write(tmp_path / "families", GOOD)
    suite = tmp_path / "x.yaml"
    suite.write_text("families: [tiny]\nseeds: {start: 0}\n")
    with pytest.raises(SpecError, match=r"x\.yaml: seeds\.count: required field is missing \(expected int\)"):
        load_suite(str(suite), root=tmp_path)
    suite.write_text("families: [tiyn]\nseeds: [1]\n")
    with pytest.raises(SpecError, match=r"x\.yaml: families\[0\]: unknown family 'tiyn' \(did you mean 'tiny'\?\)"):
        load_suite(str(suite), root=tmp_path)


def test_simbench_scenarios_is_a_search_path_added_to_the_built_ins(tmp_path, monkeypatch):
    from simbench.sim.suites import load_scenario

    first, second = tmp_path / "first", tmp_path / "second"
    for folder in (first, second):
        (folder / "families").mkdir(parents=True)
    write(first / "families", GOOD)
    (second / "suites").mkdir()
    (second / "suites" / "mine.yaml").write_text("families: [tiny, braking_lead]\nseeds: [7]\n")
    monkeypatch.setenv("SIMBENCH_SCENARIOS", f"{first}{os.pathsep}{second}")
    assert len(load_suite("smoke").scenario_ids) == len(family_files(BUILTIN))  # the built-in suite still works
    assert load_suite("smoke").scenario_ids == load_suite("smoke", root=BUILTIN).scenario_ids  # 'all': its own families
    assert load_suite("mine").scenario_ids == ("tiny-0007", "braking_lead-0007")
    assert load_scenario("tiny-0007")[1] == first / "families"
    assert {"tiny", "braking_lead"} <= set(family_files())


def test_a_suite_file_finds_its_families_beside_it_in_this_and_worker_processes(tmp_path, monkeypatch):
    import subprocess
    import sys

    monkeypatch.delenv("SIMBENCH_SCENARIOS", raising=False)
    (tmp_path / "families").mkdir()
    write(tmp_path / "families", GOOD)
    suite = tmp_path / "x.yaml"
    suite.write_text("families: all\nseeds: {start: 3, count: 2}\n")
    assert load_suite(str(suite)).scenario_ids == ("tiny-0003", "tiny-0004")
    code = "from simbench.sim.suites import load_scenario; print(load_scenario('tiny-0003')[0].scenario_id)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=dict(os.environ))
    assert out.stdout.strip() == "tiny-0003", out.stderr  # a worker resolves the ids through the search path


def test_run_help_says_where_suites_and_families_are_found():
    from simbench.cli import build_parser

    run = next(a for a in build_parser()._subparsers._group_actions[0].choices.values() if a.prog.endswith(" run"))
    text = " ".join(run.format_help().split())
    assert "$SIMBENCH_SCENARIOS" in text and "a families/ folder beside it" in text and "path/to/file.py:Class" in text
