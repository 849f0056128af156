"""Parsers that never crash: mutated scene, trajectory-file and remote-answer JSON raise only the loader's own
format error, whose message names a field, and never any other exception (warnings count as errors)."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import re
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from simbench.scene.builder import agent, agent_tracks, constant_speed_plan, make_scene, straight_road, with_area
from simbench.scene.json_form import SceneFormatError, load_scene_json, scene_from_json, scene_to_json
from simbench.scene.observation_json import trajectory_from_json
from simbench.scene.record import AgentType, Ragged, RedLights
from simbench.scene.trajectory_json import TrajectoryFormatError, load_trajectories, parse_trajectories
from simbench.trajectory import Trajectory

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "scenarios" / "examples"

DEFAULT_RUN = settings(
    max_examples=300,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
SLOW_RUN = settings(DEFAULT_RUN, max_examples=10_000)
# A 10,000-example run split in two tests of 5,000, each derandomised from its own name, so that the slow step's two
# workers can share it (as one test, the scene documents' run took 165 s).
SLOW_HALF = settings(DEFAULT_RUN, max_examples=5_000)

# ---------------------------------------------------------------- the valid documents the mutations start from


def _builder_scene() -> dict:
    """A scene with every optional part: areas, oncoming lanes, red lights, human plan, partial tracks, past agents."""
    map_ = with_area(straight_road(lanes=2, oncoming_lanes=1), [[20, -2], [30, -2], [30, 9], [20, 9]])
    lights = RedLights(("tl",), Ragged.from_rows([[[40, -1.75], [42, -1.75], [42, 1.75], [40, 1.75]]]), np.zeros((51, 1), bool))
    lights.active[10:30, 0] = True
    scene = make_scene(
        map_,
        ego_speed=8.0,
        red_lights=lights,
        human=constant_speed_plan(7.0),
        scene_id="property-test",
        agents=[
            agent("lead", x=30.0, speed=5.0, frames=(3, 40)),
            agent("cone", x=60.0, y=3.5, kind=AgentType.STATIC, length=0.5, width=0.5),
        ],
    )
    past = agent_tracks([agent("lead", x=22.5, speed=5.0, frames=(2, 16))], num_frames=16)
    data = scene_to_json(dataclasses.replace(scene, past_agents=past).validate())
    # The forms the writer never uses: a partly valid track, a constant-velocity track, a light on a lane.
    data["agents"]["tracks"][1]["valid"] = [k % 2 == 0 for k in range(len(data["agents"]["tracks"][1]["center"]))]
    data["agents"]["tracks"].append(
        {
            "id": "bike",
            "type": "bicycle",
            "length": 1.8,
            "width": 0.6,
            "start_frame": 5,
            "end_frame": 30,
            "constant_velocity": {"center": [10.0, 3.5], "heading": 0.0, "velocity": [4.0, 0.0]},
        }
    )
    data["map"]["lanes"][0]["successors"] = ["east_1"]
    data["red_lights"].append({"id": "tl_lane", "lane": "east_1", "red_frames": [[0, 5], [20, 51]]})
    return data


def _docs_scene() -> dict:
    text = (ROOT / "docs" / "scene-format.md").read_text()
    return json.loads(re.search(r"```json\n(.*?)```", text, re.S).group(1))


SCENES = [json.loads((EXAMPLES / "lead_vehicle.json").read_text()), _builder_scene(), _docs_scene()]
SCENE_ROOTS = frozenset(_builder_scene()) | {"past_agents", "reference", "human"}

_PLANS = json.loads((EXAMPLES / "lead_vehicle_plans.json").read_text())
PLAN_FILES = [
    _PLANS,
    [t["poses"] for t in _PLANS["trajectories"]],  # the bare form
    {"trajectories": [{"poses": t["poses"]} for t in _PLANS["trajectories"]]},  # no names, default interval
    {
        "interval": 0.1,
        "trajectories": [{"name": "slow", "poses": constant_speed_plan(3.0, num=40, interval=0.1).poses[0].tolist()}],
    },
]
PLAN_ROOTS = frozenset({"format", "interval", "trajectories"})

ANSWERS = [{"poses": t["poses"], "interval": 0.5} for t in _PLANS["trajectories"]] + [{"poses": [[1.0, 0.0, 0.0]]}]
ANSWER_ROOTS = frozenset({"poses", "interval"})

# ---------------------------------------------------------------- mutations

NASTY = [
    math.nan,
    math.inf,
    -math.inf,
    1e308,
    -1e308,
    1.7976931348623157e308,
    5e-324,
    10**400,
    -(10**400),
    2**63,
    0,
    -1,
    0.0,
    -0.0,
    1,
    3.5,
    "",
    "x",
    "1.5",
    "NaN",
    "ünïcødé 🚗",
    "\x00",
    None,
    True,
    False,
    [],
    {},
    [[]],
    [None],
    [math.nan, 0.0],
    [0.0, 0.0],
    [[0.0, 0.0], [0.0, 0.0]],
    [[1e308, 0.0], [-1e308, 0.0]],
    {"": 1},
    [[[0.0]]],
    ["a", "b"],
]
nasty_values = st.one_of(
    st.sampled_from(NASTY).map(copy.deepcopy),  # a copy: later mutations must not change the constants (flaky generation)
    st.text(max_size=6),
    st.integers(),
    st.floats(),
    st.lists(st.floats(), max_size=4),
    st.lists(st.lists(st.floats(), min_size=0, max_size=4), max_size=3),
    st.dictionaries(st.text(max_size=4), st.integers(), max_size=2),
)
OPERATIONS = ("replace", "drop", "add", "empty", "wrap", "unwrap", "retype", "truncate", "duplicate", "swap", "negate", "scale")


def _children(node) -> list:
    if isinstance(node, dict):
        return list(node)
    if isinstance(node, list):
        return list(range(len(node)))
    return []


def _unwrapped(value):
    if isinstance(value, list) and value:
        return value[0]
    if isinstance(value, dict):
        return next(iter(value.values()), None)
    return value


def _retyped(value):
    """A bool as an int, a number as its text, a list as an object by index, an object as its values, text as a list."""
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, (int, float)):
        return str(value)
    if isinstance(value, list):
        return {str(k): v for k, v in enumerate(value)}
    if isinstance(value, dict):
        return list(value.values())
    return [value] if isinstance(value, str) else 1


@st.composite
def mutate(draw, doc):
    """``doc`` with one mutation at a node of a drawn depth, deep half the time (so that deep fields are reached too)."""
    holder = [doc]
    parent, key = holder, 0
    for _ in range(draw(st.one_of(st.integers(0, 3), st.integers(3, 8)))):
        keys = _children(parent[key])
        if not keys:
            break
        parent, key = parent[key], draw(st.sampled_from(keys))
    value = parent[key]
    op = draw(st.sampled_from(OPERATIONS))
    if op == "replace":
        parent[key] = draw(nasty_values)
    elif op == "drop":
        if parent is holder:
            parent[key] = draw(nasty_values)
        else:
            del parent[key]
    elif op == "add":
        if isinstance(value, dict):
            value[draw(st.one_of(st.text(max_size=8), st.sampled_from(sorted(SCENE_ROOTS | PLAN_ROOTS))))] = draw(nasty_values)
        elif isinstance(value, list):
            value.insert(draw(st.integers(0, len(value))), draw(nasty_values))
        else:
            parent[key] = [value, draw(nasty_values)]
    elif op == "empty":
        parent[key] = [] if not isinstance(value, dict) else {}
    elif op == "wrap":
        parent[key] = [value]
    elif op == "unwrap":
        parent[key] = _unwrapped(value)
    elif op == "retype":
        parent[key] = _retyped(value)
    elif op == "truncate" and isinstance(value, list):
        parent[key] = value[: draw(st.integers(0, max(len(value) - 1, 0)))]
    elif op == "duplicate" and isinstance(value, list) and value:
        value.append(copy.deepcopy(value[draw(st.integers(0, len(value) - 1))]))
    elif op == "swap" and isinstance(value, list) and len(value) >= 2:
        i, j = draw(st.integers(0, len(value) - 1)), draw(st.integers(0, len(value) - 1))
        value[i], value[j] = value[j], value[i]
    elif op in ("negate", "scale") and isinstance(value, (int, float)) and not isinstance(value, bool):
        factor = draw(st.sampled_from([0, 1e-300, 1e300, 10**300]))
        try:
            parent[key] = -value if op == "negate" else value * factor
        except OverflowError:  # a huge integer (a nasty value) times a float: the generator's error, not the parser's
            parent[key] = value * 10**300
    return holder[0]


@st.composite
def mutated(draw, seeds):
    doc = copy.deepcopy(draw(st.sampled_from(seeds)))
    for _ in range(draw(st.integers(1, 3))):
        doc = draw(mutate(doc))
    return doc


@st.composite
def file_bytes(draw, seeds):
    """A mutated document as a file, now and then with its text corrupted too (cut, spliced, mis-encoded)."""
    text = json.dumps(draw(mutated(seeds)))
    cut = draw(st.sampled_from(["none", "none", "none", "truncate", "splice", "bom", "latin-1", "nest"]))
    if cut == "truncate":
        text = text[: draw(st.integers(0, len(text)))]
    elif cut == "splice":
        at = draw(st.integers(0, len(text)))
        text = text[:at] + draw(st.text(max_size=4)) + text[at:]
    elif cut == "bom":
        text = "\ufeff" + text
    elif cut == "nest":
        text = "[" * 100_000 + "]" * 100_000
    return text.encode("latin-1" if cut == "latin-1" else "utf-8", errors="replace")


# ---------------------------------------------------------------- the property


def _assert_names_a_field(message: str, source: str, roots: frozenset, doc) -> None:
    """``source: <field path>: expected ...``, where the path starts at a field of the format (or at a key the document holds)."""
    assert message.startswith(f"{source}: "), message
    rest = message[len(source) + 2 :]
    if not isinstance(doc, dict) and rest.startswith("expected"):  # the document itself is not an object
        return
    keys = {k or '[""]' for k in doc} if isinstance(doc, dict) else set()  # an unknown key is named by itself
    assert any(rest.startswith(f"{root}") for root in roots | keys), message
    assert ": expected " in rest, message


def _loads_or_raises_its_own_error(call, error: type[ValueError], source: str, roots: frozenset, doc):
    """What ``call()`` returns, or None when it raised ``error`` naming a field; any other exception fails the test."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            return call()
        except error as e:
            if isinstance(doc, bytes):
                if "not valid JSON" in str(e) or "nested" in str(e):
                    return None
                doc = json.loads(doc.decode("utf-8-sig"))
            _assert_names_a_field(str(e), source, roots, doc)
            return None


def _check_scene(doc) -> None:
    scene = _loads_or_raises_its_own_error(
        lambda: scene_from_json(doc, "scene.json"), SceneFormatError, "scene.json", SCENE_ROOTS, doc
    )
    if scene is not None:  # what is accepted is a valid scene that writes back to a document it accepts again
        scene_from_json(json.loads(json.dumps(scene_to_json(scene))), "again.json")


def _check_scene_file(data: bytes) -> None:
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "scene.json"
        path.write_bytes(data)
        _loads_or_raises_its_own_error(lambda: load_scene_json(path), SceneFormatError, str(path), SCENE_ROOTS, data)


def _check_plans(doc) -> None:
    loaded = _loads_or_raises_its_own_error(
        lambda: parse_trajectories(doc, "plans.json"), TrajectoryFormatError, "plans.json", PLAN_ROOTS, doc
    )
    if loaded is not None:
        names, plans = loaded
        assert isinstance(plans, Trajectory) and len(names) == plans.num_trajectories
        assert plans.duration == pytest.approx(4.0, abs=plans.interval) and plans.duration >= 4.0 - 1e-9
        assert np.all(np.isfinite(plans.poses))


def _check_plan_file(data: bytes) -> None:
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "plans.json"
        path.write_bytes(data)
        _loads_or_raises_its_own_error(lambda: load_trajectories(path), TrajectoryFormatError, str(path), PLAN_ROOTS, data)


def _check_answer(doc) -> None:
    plan = _loads_or_raises_its_own_error(
        lambda: trajectory_from_json(doc, "response"), ValueError, "response", ANSWER_ROOTS, doc
    )
    if plan is not None:
        assert plan.num_trajectories == 1 and np.all(np.isfinite(plan.poses))


@DEFAULT_RUN
@given(doc=mutated(SCENES), data=file_bytes(SCENES))
def test_mutated_scene_json_raises_only_scene_format_errors(doc, data):
    _check_scene(doc)
    _check_scene_file(data)


@pytest.mark.slow
@SLOW_HALF
@given(doc=mutated(SCENES), data=file_bytes(SCENES))
def test_mutated_scene_json_raises_only_scene_format_errors_10k_part_1(doc, data):
    _check_scene(doc)
    _check_scene_file(data)


@pytest.mark.slow
@SLOW_HALF
@given(doc=mutated(SCENES), data=file_bytes(SCENES))
def test_mutated_scene_json_raises_only_scene_format_errors_10k_part_2(doc, data):
    _check_scene(doc)
    _check_scene_file(data)


@DEFAULT_RUN
@given(doc=mutated(PLAN_FILES), data=file_bytes(PLAN_FILES))
def test_mutated_trajectory_json_raises_only_trajectory_format_errors(doc, data):
    _check_plans(doc)
    _check_plan_file(data)


@pytest.mark.slow
@SLOW_RUN
@given(doc=mutated(PLAN_FILES), data=file_bytes(PLAN_FILES))
def test_mutated_trajectory_json_raises_only_trajectory_format_errors_10k(doc, data):
    _check_plans(doc)
    _check_plan_file(data)


@DEFAULT_RUN
@given(doc=mutated(ANSWERS))
def test_mutated_remote_answer_raises_only_value_errors_naming_the_field(doc):
    _check_answer(doc)


@pytest.mark.slow
@SLOW_RUN
@given(doc=mutated(ANSWERS))
def test_mutated_remote_answer_raises_only_value_errors_naming_the_field_10k(doc):
    _check_answer(doc)


def test_the_seed_documents_are_valid():
    for doc in SCENES:
        scene_from_json(copy.deepcopy(doc), "seed")
    for doc in PLAN_FILES:
        parse_trajectories(copy.deepcopy(doc), "seed")
    for doc in ANSWERS:
        trajectory_from_json(copy.deepcopy(doc), "seed")


def _edited(doc, edit):
    doc = copy.deepcopy(doc)
    edit(doc)
    return doc


LEAD = SCENES[0]
# Documents that crashed the loaders before they were hardened (each found by the properties above).
SCENE_CRASHERS = {
    "a list as a choice": (lambda d: d.__setitem__("command", ["straight"]), r"command: expected one of \['left'"),
    "an int past float range": (
        lambda d: d["ego"]["pose"].__setitem__(0, 10**400),
        r"ego\.pose\[0\]: expected a finite number, got 1000",
    ),
    "an int past float range as a number": (lambda d: d.__setitem__("t0", 10**400), r"t0: expected a finite number, got 1000"),
    "a huge frame count": (
        lambda d: d["agents"].__setitem__("num_frames", 10**12),
        r"agents\.num_frames: expected an integer >= 1 and <= 10000",
    ),
    "a lane of one repeated point": (
        lambda d: d["map"]["lanes"][0].update(centerline=[[1.0, 2.0], [1.0, 2.0]], polygon=None),
        r"map\.lanes\[0\]\.centerline: expected at least two distinct \[x, y\] points",
    ),
    "a lane too large for its outline": (
        lambda d: d["map"]["lanes"][0].update(centerline=[[-1.7e308, 0.0], [1.7e308, 0.0]], polygon=None),
        r"map\.lanes\[0\]\.centerline: expected points with a direction everywhere",
    ),
    "a huge end frame": (
        lambda d: d["agents"]["tracks"].__setitem__(
            0,
            {
                "id": "a",
                "type": "vehicle",
                "length": 4.0,
                "width": 2.0,
                "end_frame": 10**12,
                "constant_velocity": {"center": [0.0, 0.0], "heading": 0.0, "velocity": [1.0, 0.0]},
            },
        ),
        None,
    ),
    "a velocity that overflows": (
        lambda d: d["agents"]["tracks"].__setitem__(
            0,
            {
                "id": "a",
                "type": "vehicle",
                "length": 4.0,
                "width": 2.0,
                "constant_velocity": {"center": [0.0, 0.0], "heading": 0.0, "velocity": [1e308, 0.0]},
            },
        ),
        r"agents\.tracks\[0\]\.constant_velocity\.velocity: expected a velocity \[m/s\] that keeps the centre finite",
    ),
    "history times that overflow a difference": (
        lambda d: d.__setitem__("history", [{"t": -1.7e308, "pose": [0, 0, 0]}, {"t": 1.7e308, "pose": [0, 0, 0]}]),
        r"history: expected entries with strictly increasing times t <= 0 s",
    ),
    "a bool as a number": (
        lambda d: d["ego"]["pose"].__setitem__(2, True),
        r"ego\.pose\[2\]: expected a finite number, got true",
    ),
    "a string as a number": (
        lambda d: d["ego"]["velocity"].__setitem__(0, "10"),
        r"ego\.velocity\[0\]: expected a finite number, got \"10\"",
    ),
    "an empty key": (lambda d: d.__setitem__("", 1), r'scene\.json: \[""\]: expected one of the known keys'),
}


@pytest.mark.parametrize("name", SCENE_CRASHERS)
def test_scene_documents_that_crashed_raise_scene_format_errors(name):
    edit, message = SCENE_CRASHERS[name]
    doc = _edited(LEAD, edit)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        if message is None:  # valid: a track's frames past num_frames are absent
            assert scene_from_json(doc, "scene.json").agents.valid[:, 0].all()
        else:
            with pytest.raises(SceneFormatError, match=message):
                scene_from_json(doc, "scene.json")


def test_a_document_that_is_not_an_object_is_named_as_the_document(tmp_path):
    with pytest.raises(SceneFormatError, match=r"^scene\.json: expected an object, got \[1, 2\]$"):
        scene_from_json([1, 2], "scene.json")
    (tmp_path / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(SceneFormatError, match=r"deep\.json: not valid JSON \(lists or objects nested too deeply\)"):
        load_scene_json(tmp_path / "deep.json")
    with pytest.raises(TrajectoryFormatError, match=r"deep\.json: not valid JSON"):
        load_trajectories(tmp_path / "deep.json")


@pytest.mark.parametrize(
    "doc, message",
    [
        (
            {"trajectories": [{"name": "a", "poses": [[10**400, 0, 0]] * 8}]},
            r"trajectories\[0\] \('a'\)\.poses\[0\]\[0\]: expected a finite number",
        ),
        ({"interval": 10**400, "trajectories": []}, r"interval: expected a number of seconds from 0\.01 to 4"),
        ({"interval": 5e-324, "trajectories": []}, r"interval: expected a number of seconds from 0\.01 to 4"),
        ({"trajectories": [{"name": ["a"], "poses": []}]}, r"trajectories\[0\]\.name: expected a string, got \[\"a\"\]"),
        ({"": 1}, r'plans\.json: \[""\]: expected one of the keys format, interval, trajectories'),
        (3, r"plans\.json: expected an object with 'interval' and 'trajectories', or a list of plans, got 3"),
    ],
)
def test_trajectory_documents_that_crashed_raise_trajectory_format_errors(doc, message):
    with pytest.raises(TrajectoryFormatError, match=message):
        parse_trajectories(doc, "plans.json")


@pytest.mark.parametrize(
    "doc, message",
    [
        ({"poses": [[10**400, 0, 0]]}, r"response: poses\[0\]\[0\]: expected a finite number"),
        ({"poses": [[1, 0, 0]], "interval": 10**400}, r"response: interval: expected a positive number of seconds"),
        ({"poses": [[1, 0, float("nan")]]}, r"response: poses\[0\]\[2\]: expected a finite number, got NaN"),
        ({"poses": [[1, 0]]}, r"response: poses\[0\]: expected an \[x, y, heading\] pose, got \[1, 0\]"),
        (
            {"pose": [[1, 0, 0]]},
            r"response: poses: expected a non-empty list of \[x, y, heading\] poses \(required field is missing\)",
        ),
    ],
)
def test_remote_answers_that_crashed_raise_value_errors_naming_the_field(doc, message):
    with pytest.raises(ValueError, match=message):
        trajectory_from_json(doc, "response")
