"""The JSON and binary Scene forms: exact round trips, agreement, and errors that name the field."""

from __future__ import annotations

import dataclasses
import json
import re
import warnings
from pathlib import Path

import numpy as np
import pytest

from simbench.scene.binary_form import load_scene_binary, save_scene_binary, scene_to_arrays
from simbench.scene.builder import (
    agent,
    agent_tracks,
    constant_speed_plan,
    make_scene,
    straight_road,
    with_area,
)
from simbench.scene.json_form import (
    SceneFormatError,
    load_scene_json,
    save_scene_json,
    scene_from_json,
    scene_to_json,
)
from simbench.scene.record import AgentType, Ragged, RedLights
from simbench.scene.trajectory_json import TrajectoryFormatError, load_trajectories, parse_trajectories
from simbench.trajectory import Trajectory
from simbench.util.arrayfile import read_arrays, write_arrays

DOCS = Path(__file__).resolve().parents[1] / "docs"


@pytest.fixture
def scene():
    map_ = with_area(straight_road(lanes=2, oncoming_lanes=1), [[20, -2], [30, -2], [30, 9], [20, 9]])
    lights = RedLights(("tl",), Ragged.from_rows([[[40, -1.75], [42, -1.75], [42, 1.75], [40, 1.75]]]), np.zeros((51, 1), bool))
    lights.active[10:30, 0] = True
    scene = make_scene(
        map_,
        ego_speed=8.0,
        red_lights=lights,
        human=constant_speed_plan(7.0),
        scene_id="io-test",
        agents=[
            agent("lead", x=30.0, speed=5.0, frames=(3, 40)),
            agent("cone", x=60.0, y=3.5, kind=AgentType.STATIC, length=0.5, width=0.5),
        ],
    )
    past = agent_tracks([agent("lead", x=22.5, speed=5.0, frames=(2, 16))], num_frames=16)
    return dataclasses.replace(scene, past_agents=past).validate()


def assert_same(a, b):
    arrays_a, meta_a = scene_to_arrays(a)
    arrays_b, meta_b = scene_to_arrays(b)
    assert meta_a == meta_b
    assert set(arrays_a) == set(arrays_b)
    for name in arrays_a:
        assert arrays_a[name].dtype == arrays_b[name].dtype, name
        assert np.array_equal(arrays_a[name], arrays_b[name]), name


def test_json_round_trip_is_exact(scene, tmp_path):
    save_scene_json(scene, tmp_path / "s.json")
    again = load_scene_json(tmp_path / "s.json")
    assert_same(scene, again)
    assert scene_to_json(again) == json.loads((tmp_path / "s.json").read_text())


def test_binary_round_trip_is_exact_and_agrees_with_json(scene, tmp_path):
    save_scene_binary(scene, tmp_path / "s.bin")
    from_binary = load_scene_binary(tmp_path / "s.bin")
    assert_same(scene, from_binary)
    save_scene_json(from_binary, tmp_path / "s.json")
    assert_same(load_scene_json(tmp_path / "s.json"), from_binary)


def test_binary_arrays_are_read_only_views(scene, tmp_path):
    save_scene_binary(scene, tmp_path / "s.bin")
    loaded = load_scene_binary(tmp_path / "s.bin")
    with pytest.raises(ValueError):
        loaded.agents.center[0, 0, 0] = 1.0


def test_arrayfile_rejects_garbage_and_truncation(tmp_path):
    (tmp_path / "junk").write_bytes(b"not an array file at all")
    with pytest.raises(ValueError, match="bad magic"):
        read_arrays(tmp_path / "junk")
    write_arrays(tmp_path / "a", {"x": np.arange(1000.0)}, {"k": 1})
    data = (tmp_path / "a").read_bytes()
    (tmp_path / "b").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="truncated"):
        read_arrays(tmp_path / "b")


def test_binary_of_another_version_is_refused(scene, tmp_path):
    arrays, meta = scene_to_arrays(scene)
    meta["version"] = 99
    write_arrays(tmp_path / "s.bin", arrays, meta)
    with pytest.raises(ValueError, match="version 1, got 99"):
        load_scene_binary(tmp_path / "s.bin")


def _mutated(scene, edit):
    data = json.loads(json.dumps(scene_to_json(scene)))
    edit(data)
    return data


@pytest.mark.parametrize(
    "edit, message",
    [
        (
            lambda d: d["map"]["lanes"][1].__setitem__("width", -3),
            r"map\.lanes\[1\]\.width: expected a positive number \[m\], got -3",
        ),
        (lambda d: d["agents"]["tracks"][0].__setitem__("lenght", 4), r"agents\.tracks\[0\]\.lenght: .*did you mean 'length'"),
        (lambda d: d["ego"].pop("pose"), r"ego\.pose: expected a value \(required field is missing\)"),
        (lambda d: d["ego"].__setitem__("pose", [0, 0]), r"ego\.pose: expected \[x, y, heading\]"),
        (
            lambda d: d["agents"]["tracks"][1].__setitem__("type", "truck"),
            r"agents\.tracks\[1\]\.type: expected one of \['bicycle'",
        ),
        (lambda d: d["map"].__setitem__("route", ["nope"]), r"map\.route\[0\]: expected a lane id defined in map\.lanes"),
        (lambda d: d.__setitem__("version", 2), r"version: expected version 1"),
        (lambda d: d["agents"]["tracks"][0].__setitem__("heading", [0.0]), r"agents\.tracks\[0\]\.heading: expected 37 headings"),
        (
            lambda d: d["red_lights"][0].__setitem__("red_frames", [[5, 2]]),
            r"red_lights\[0\]\.red_frames\[0\]: expected \[start, stop\]",
        ),
    ],
)
def test_malformed_json_names_the_field(scene, edit, message):
    with pytest.raises(SceneFormatError, match=message):
        scene_from_json(_mutated(scene, edit), "scene.json")


def test_not_json_and_missing_file_are_clear(tmp_path):
    (tmp_path / "bad.json").write_text("{ nope")
    with pytest.raises(SceneFormatError, match=r"bad\.json: not valid JSON \(line 1"):
        load_scene_json(tmp_path / "bad.json")
    with pytest.raises(SceneFormatError, match="no such file"):
        load_scene_json(tmp_path / "missing.json")


def test_the_documented_example_is_a_valid_scene():
    text = (DOCS / "scene-format.md").read_text()
    block = re.search(r"```json\n(.*?)```", text, re.S).group(1)
    scene = scene_from_json(json.loads(block), "docs/scene-format.md")
    assert scene.agents.ids == ("lead", "cone")
    assert scene.red_lights.active[:20, 0].all() and not scene.red_lights.active[20:, 0].any()
    assert len(scene.map.lanes.polygons[0]) == 4  # derived from the centreline and width


# ---------------------------------------------------------------- trajectory files (issue 10, bug 7)

PLANS = Path(__file__).resolve().parents[1] / "scenarios" / "examples" / "lead_vehicle_plans.json"


def _plans(edit) -> dict:
    data = json.loads(PLANS.read_text())
    edit(data)
    return data


@pytest.mark.parametrize(
    "edit, message",
    [
        # Only the first plan is short: the error blames it, not the second.
        (
            lambda d: d["trajectories"][0]["poses"].pop(),
            r"plans\.json: trajectories\[0\] \('keep_speed'\)\.poses: expected 8 poses \(4 s at 0\.5 s\), got 7$",
        ),
        # Every plan is short: refused, not scored silently.
        (
            lambda d: [t["poses"].pop() for t in d["trajectories"]],
            r"trajectories\[0\] \('keep_speed'\)\.poses: expected 8 poses \(4 s at 0\.5 s\), got 7$",
        ),
        (
            lambda d: d["trajectories"][1]["poses"].append([45.0, 0.0, 0.0]),
            r"trajectories\[1\] \('follow'\)\.poses: expected 8 poses \(4 s at 0\.5 s\), got 9$",
        ),
        # The rule follows the file's interval.
        (
            lambda d: d.__setitem__("interval", 0.1),
            r"trajectories\[0\] \('keep_speed'\)\.poses: expected 40 poses \(4 s at 0\.1 s\), got 8$",
        ),
        (
            lambda d: d["trajectories"][2]["poses"][3].__setitem__(1, float("nan")),
            r"trajectories\[2\] \('stop'\)\.poses\[3\]\[1\]: expected a finite number, got NaN$",
        ),
        (
            lambda d: d["trajectories"][3]["poses"][0].__setitem__(2, float("-inf")),
            r"trajectories\[3\] \('swerve_left'\)\.poses\[0\]\[2\]: expected a finite number, got -Infinity$",
        ),
        (
            lambda d: d["trajectories"][0]["poses"][5].pop(),
            r"trajectories\[0\] \('keep_speed'\)\.poses\[5\]: expected an \[x, y, heading\] pose",
        ),
        (lambda d: d["trajectories"][1].__setitem__("name", 7), r"trajectories\[1\]\.name: expected a string, got 7$"),
        (lambda d: d["trajectories"][1].__setitem__("nmae", "x"), r"trajectories\[1\]\.nmae: .*did you mean 'name'"),
        (lambda d: d.__setitem__("interval", 10**400), r"interval: expected a number of seconds from 0\.01 to 4"),
    ],
)
def test_trajectory_file_names_the_plan_that_breaks_the_rule(edit, message):
    with pytest.raises(TrajectoryFormatError, match=message):
        parse_trajectories(_plans(edit), "plans.json")


def test_trajectory_files_that_follow_the_rule_load(tmp_path):
    names, plans = load_trajectories(PLANS)
    assert names == ["keep_speed", "follow", "stop", "swerve_left"] and plans.poses.shape == (4, 8, 3)
    fine = {"interval": 0.1, "trajectories": [{"poses": constant_speed_plan(3.0, num=40, interval=0.1).poses[0].tolist()}]}
    (tmp_path / "fine.json").write_text(json.dumps(fine))
    names, plans = load_trajectories(tmp_path / "fine.json")
    assert names == ["plan_0"] and plans.poses.shape == (1, 40, 3) and plans.interval == 0.1
    bare = [[[5.0 * k, 0.0, 0.0] for k in range(1, 8)]]  # a bare list is at 0.5 s: 7 poses are too few
    with pytest.raises(TrajectoryFormatError, match=r"trajectories\[0\]: expected 8 poses \(4 s at 0\.5 s\), got 7$"):
        parse_trajectories(bare, "bare.json")


def test_trajectory_record_names_the_pose_that_is_not_finite():
    poses = constant_speed_plan(5.0).poses.copy()
    poses[0, 3, 1] = np.nan
    with pytest.raises(ValueError, match=r"Trajectory\.poses\[0, 3, 1\]: expected a finite number, got nan"):
        Trajectory(poses)
    with pytest.raises(TypeError, match=r"Trajectory\.interval: expected a number of seconds, got '0\.5'"):
        Trajectory(poses[:, :3].clip(0), "0.5")


def test_history_times_are_compared_without_overflow(scene):
    huge = dataclasses.replace(scene.history, t=np.array([-1.7e308, 1.7e308]), states=scene.history.states[:2])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a RuntimeWarning (overflow in a difference) would be an error
        with pytest.raises(ValueError, match=r"history\.t: expected strictly increasing times <= 0 s"):
            dataclasses.replace(scene, history=huge).validate()


def _with_lane_polygon(scene, ring):
    """``scene`` with its first lane's centreline and polygon set to ``ring`` (a zero-length lane, or a broken one)."""
    lanes = scene.map.lanes
    point = np.asarray(ring, dtype=np.float64)[:1]
    rows = [point.repeat(2, axis=0)] + [lanes.centerlines[i] for i in range(1, len(lanes.ids))]
    polygons = [np.asarray(ring, dtype=np.float64)] + [lanes.polygons[i] for i in range(1, len(lanes.ids))]
    lanes = dataclasses.replace(lanes, centerlines=Ragged.from_rows(rows), polygons=Ragged.from_rows(polygons))
    return dataclasses.replace(scene, map=dataclasses.replace(scene.map, lanes=lanes))


def test_a_zero_length_lane_s_one_point_polygon_is_valid_and_round_trips(scene, tmp_path):
    # SUMO's zero-length junction lanes give a polygon of one point twice (scene.builder.lane_polygon); a real
    # network's scene with one (real_koenigs_wusterhausen-1002) was refused by the scene cache
    zero = _with_lane_polygon(scene, [[5.0, 1.0], [5.0, 1.0]]).validate()
    save_scene_binary(zero, tmp_path / "s.bin")
    save_scene_json(load_scene_binary(tmp_path / "s.bin"), tmp_path / "s.json")
    assert_same(load_scene_json(tmp_path / "s.json"), zero)


def test_a_two_point_lane_polygon_that_is_not_one_point_is_refused(scene):
    with pytest.raises(ValueError, match=r"map.lanes.polygons\[0\]: expected a ring of at least 3 points"):
        _with_lane_polygon(scene, [[5.0, 1.0], [6.0, 1.0]]).validate()
