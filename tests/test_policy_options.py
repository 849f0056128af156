"""Policy options: a policy's ``Options`` dataclass, ``--policy-option KEY=VALUE`` read as typed values, the errors
that name an option and list the known ones, ``make_policy`` wiring, the JSON form config.json records, and the
resume refusal of another option value."""

from __future__ import annotations

import inspect
import json
import pickle
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from policies.constant_velocity import ConstantVelocity
from policies.idm import IDMOptions, IDMPolicy
from policies.pdm_closed import PDMClosed, PDMClosedCorrected
from policies.remote import RemoteOptions
from simbench.cli import build_parser, main
from simbench.eval import closed_loop, open_loop
from simbench.eval.closed_loop import RunConfig, check_resume, is_reference_policy, run_config_record
from simbench.eval.open_loop import _check_resume as check_eval_resume
from simbench.policy import (
    PolicyOptionError,
    load_policy,
    make_policy,
    options_from_json,
    options_to_json,
    parse_policy_options,
    policy_options,
)
from simbench.scene.cache import write_scene_cache
from simbench.scene.files import load_scene
from simbench.scene.observation import observation_from_scene

EXAMPLES = Path(__file__).resolve().parents[1] / "scenarios" / "examples"
DOCS = Path(__file__).resolve().parents[1] / "docs" / "policy-api.md"
BUILT_IN = ("constant_velocity", "idm", "pdm_closed", "pdm_closed_corrected", "remote", "expert")


@dataclass(frozen=True)
class ToyOptions:
    steps: int = 10
    temperature: float = 1.0
    device: str = "cpu"
    greedy: bool = False
    checkpoint: str | None = None
    seed: int | None = 3


class Toy:
    name = "toy"
    version = "1"
    Options = ToyOptions


class Bare:  # a third-party policy without Options
    name = "bare"
    version = "1"


# --- parsing ------------------------------------------------------------------------------------------------------


def test_values_are_read_as_their_fields_types_and_the_rest_keep_their_defaults():
    got = parse_policy_options(Toy, ["steps=5", "temperature=0.25", "device=cuda:0", "greedy=YES", "checkpoint=a=b.pt"])
    assert got == ToyOptions(steps=5, temperature=0.25, device="cuda:0", greedy=True, checkpoint="a=b.pt", seed=3)
    assert type(got.steps) is int and type(got.temperature) is float
    assert parse_policy_options(Toy, []) == ToyOptions()
    assert parse_policy_options(Toy, ["seed=none", "checkpoint=None"]) == ToyOptions(seed=None, checkpoint=None)
    assert parse_policy_options(Toy, ["device="]).device == ""


@pytest.mark.parametrize("text, value", [("true", True), ("1", True), ("Yes", True), ("FALSE", False), ("0", False),
                                         ("no", False)])
def test_bool_words(text, value):
    assert parse_policy_options(Toy, [f"greedy={text}"]).greedy is value


KNOWN = ("its options: steps: int = 10, temperature: float = 1.0, device: str = 'cpu', greedy: bool = False, "
         "checkpoint: str | None = None, seed: int | None = 3")


@pytest.mark.parametrize(
    "pairs, message",
    [
        (["stepz=5"], "policy 'toy': unknown option 'stepz'; " + KNOWN),
        (["steps"], "policy 'toy': option 'steps': expected KEY=VALUE; " + KNOWN),
        (["=5"], "policy 'toy': option '=5': expected KEY=VALUE; " + KNOWN),
        (["steps=5.5"], "policy 'toy': option steps='5.5': expected int; " + KNOWN),
        (["steps=none"], "policy 'toy': option steps='none': expected int; " + KNOWN),
        (["temperature=hot"], "policy 'toy': option temperature='hot': expected float; " + KNOWN),
        (["temperature=inf"], "policy 'toy': option temperature='inf': expected float, a finite number; " + KNOWN),
        (["greedy=maybe"], "policy 'toy': option greedy='maybe': expected bool (true/false, 1/0, yes/no); " + KNOWN),
        (["seed=x"], "policy 'toy': option seed='x': expected int | None; " + KNOWN),
        (["steps=5", "steps=6"], "policy 'toy': option 'steps' given twice ('5' and '6')"),
    ],
)
def test_a_bad_option_names_it_and_lists_the_known_ones(pairs, message):
    with pytest.raises(PolicyOptionError, match=re.escape(message)) as e:
        parse_policy_options(Toy, pairs)
    assert isinstance(e.value, ValueError)


def test_a_policy_that_declares_no_options_takes_none():
    assert parse_policy_options(Bare, []) is None and policy_options(Bare) is None
    with pytest.raises(PolicyOptionError, match=r"policy 'bare' takes no options; given steps=5"):
        parse_policy_options(Bare, ["steps=5"])
    with pytest.raises(PolicyOptionError, match=r"policy 'expert' takes no options; given a=1"):  # an empty Options
        parse_policy_options(load_policy("expert"), ["a=1"])
    with pytest.raises(TypeError, match="expected a sequence of KEY=VALUE texts"):
        parse_policy_options(Toy, "steps=5")


def test_an_options_own_check_names_the_field_and_lists_the_options():
    with pytest.raises(PolicyOptionError, match=r"policy 'idm': interval: expected a multiple of the 0.1 s step, got 0.25; "
                                                 r"its options: horizon: float = 4.0"):
        parse_policy_options(IDMPolicy, ["interval=0.25"])
    with pytest.raises(PolicyOptionError, match=r"policy 'pdm_closed': preset: expected one of navsim-v1.1, navsim-v2.2, "
                                                 r"got 'x'"):
        parse_policy_options(PDMClosed, ["preset=x"])
    with pytest.raises(PolicyOptionError, match=r"policy 'remote': timeout: expected a positive number of seconds, got 0.0"):
        parse_policy_options(load_policy("remote"), ["timeout=0"])


def test_a_malformed_options_declaration_is_a_type_error_naming_the_field():
    @dataclass
    class Mutable:
        steps: int = 1

    @dataclass(frozen=True)
    class NoDefault:
        steps: int

    @dataclass(frozen=True)
    class Listed:
        sizes: list = field(default_factory=list)

    for options, message in (
        (Mutable, "expected a frozen dataclass"),
        (NoDefault, "NoDefault.steps: a policy option needs a default"),
        (Listed, "Listed.sizes: a policy option is int, float, str, bool or Optional of one"),
        (dict, "expected a frozen dataclass type"),
    ):
        with pytest.raises(TypeError, match=message):
            policy_options(type("P", (), {"Options": options}))


# --- JSON, pickling, make_policy ----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", BUILT_IN)
def test_every_built_in_policy_declares_options_that_round_trip_through_json(name):
    cls = load_policy(name)
    options = parse_policy_options(cls, [])
    assert policy_options(cls) is not None and options == cls.Options()
    data = json.loads(json.dumps(options_to_json(options)))
    assert options_from_json(cls, data) == options and pickle.loads(pickle.dumps(options)) == options


def test_json_values_are_type_checked_and_an_int_is_taken_for_a_float():
    assert options_from_json(Toy, {"temperature": 2, "seed": None}) == ToyOptions(temperature=2.0, seed=None)
    assert type(options_from_json(Toy, {"temperature": 2}).temperature) is float
    for data, message in (
        ({"steps": True}, "option steps=True: expected int"),
        ({"temperature": "1"}, "expected float"),
        ({"greedy": 1}, "expected bool"),
        ({"steps": None}, "expected int;"),
        ({"nope": 1}, "unknown option 'nope'"),
    ):
        with pytest.raises(PolicyOptionError, match=re.escape(message)):
            options_from_json(Toy, data)
    assert options_to_json(None) == {} and options_from_json(Bare, {}) is None


@pytest.fixture(scope="module")
def observation():
    return observation_from_scene(load_scene(EXAMPLES / "lead_vehicle.json"))


def test_make_policy_builds_the_policy_with_its_options_however_they_are_given(observation):
    parsed = parse_policy_options(ConstantVelocity, ["num_poses=4", "interval=1.0"])
    for given in (parsed, options_to_json(parsed), {"num_poses": 4, "interval": 1}):  # the instance, the workers' dict
        policy = make_policy("constant_velocity", options=given)
        assert policy.options == parsed
        plan = policy.plan(observation)
        speed = float(observation.ego.velocity[0])
        assert plan.poses.shape[-2:] == (4, 3) and plan.interval == 1.0
        np.testing.assert_allclose(plan.poses.reshape(4, 3)[:, 0], speed * np.arange(1.0, 5.0))
    default = make_policy("constant_velocity").plan(observation)
    assert default.poses.shape[-2:] == (8, 3) and default.interval == 0.5  # the usual behaviour by default


def test_make_policy_takes_options_as_keyword_arguments_and_keeps_other_arguments():
    pdm = make_policy("pdm_closed", preset="navsim-v2.2")
    assert pdm.options.preset == pdm.preset == "navsim-v2.2" and pdm.num_poses == 40
    corrected = make_policy("pdm_closed_corrected", options={"num_poses": 20}, preset="navsim-v2.2")
    assert (corrected.preset, corrected.num_poses, corrected.quirks) == ("navsim-v2.2", 20, PDMClosedCorrected().quirks)
    remote = make_policy("remote", url="http://localhost:1", timeout=0.5)
    assert (remote.url, remote.timeout, remote.options) == ("http://localhost:1", 0.5, RemoteOptions("http://localhost:1", 0.5))
    with pytest.raises(TypeError, match=r"PDMClosed: options: expected PDMClosedOptions"):
        PDMClosed("navsim-v2.2")
    with pytest.raises(TypeError, match=r"policy 'idm': options: expected IDMOptions, a mapping or None, got ToyOptions"):
        make_policy("idm", options=ToyOptions())


def test_idm_options_reach_its_plan(observation):
    slow, default = IDMPolicy(IDMOptions(accel=0.3, fallback_speed=5.0)), IDMPolicy()
    assert default.options == IDMOptions() and default.options.headway == 1.5 and default.options.accel == 1.5
    assert not np.allclose(slow.plan(observation).poses, default.plan(observation).poses)
    assert IDMPolicy(IDMOptions(horizon=2.0)).plan(observation).poses.shape[-2:] == (4, 3)


def test_a_file_policy_without_options_keeps_working(tmp_path):
    (tmp_path / "crawl.py").write_text("class Crawl:\n    name = 'crawl'\n    version = '1'\n"
                                       "    def reset(self, s): pass\n    def plan(self, o): pass\n")
    name = f"{tmp_path}/crawl.py:Crawl"
    assert make_policy(name).name == "crawl" and make_policy(name, options={}).name == "crawl"
    with pytest.raises(PolicyOptionError, match="policy 'crawl' takes no options"):
        make_policy(name, options={"steps": 5})


def test_the_reference_policy_is_its_own_reference_only_with_its_default_options():
    assert is_reference_policy("pdm_closed", None, "pdm_closed")
    assert is_reference_policy("pdm_closed", {"preset": "navsim-v1.1", "num_poses": 40}, "pdm_closed")
    assert not is_reference_policy("pdm_closed", {"preset": "navsim-v2.2", "num_poses": 40}, "pdm_closed")
    assert not is_reference_policy("idm", {}, "pdm_closed")


# --- config.json and --resume -------------------------------------------------------------------------------------


def test_a_run_records_every_option_and_refuses_to_resume_with_another_value(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    config = RunConfig("idm", "smoke", ("curve-0001",), out, policy_options=("headway=2",))
    record = json.loads(json.dumps(run_config_record(config, "1")))
    assert record["policy_options"] == {**options_to_json(IDMOptions()), "headway": 2.0}
    (out / "config.json").write_text(json.dumps(record))
    check_resume(RunConfig("idm", "smoke", ("curve-0001",), out, resume=True, policy_options=("headway=2.0",)), "1")
    with pytest.raises(ValueError, match=r"was made with policy option headway 2.0, not 1.5; resume with those settings"):
        check_resume(RunConfig("idm", "smoke", ("curve-0001",), out, resume=True), "1")
    with pytest.raises(ValueError, match=r"policy option accel 1.5, not 1.0; policy option headway 2.0, not 3.0"):
        check_resume(RunConfig("idm", "smoke", ("curve-0001",), out, resume=True, policy_options=("headway=3", "accel=1")), "1")
    del record["policy_options"]  # a folder from before options: resumes as before
    (out / "config.json").write_text(json.dumps(record))
    check_resume(RunConfig("idm", "smoke", ("curve-0001",), out, resume=True, policy_options=("headway=3",)), "1")


def test_an_eval_refuses_to_resume_with_another_option_value_even_one_unset_since(tmp_path):
    recorded = {"kind": "eval", "policy": "remote", "policy_options": {"url": "http://a:1", "timeout": None, "raster": False}}
    (tmp_path / "config.json").write_text(json.dumps(recorded))
    check_eval_resume(tmp_path, dict(recorded))
    with pytest.raises(ValueError, match=r"policy option url 'http://a:1', not None; policy option raster False, not True"):
        check_eval_resume(tmp_path, recorded | {"policy_options": {"url": None, "timeout": None, "raster": True}})
    (tmp_path / "config.json").write_text(json.dumps({"kind": "eval", "policy": "remote"}))  # older: not compared
    check_eval_resume(tmp_path, recorded)


# --- the command line ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("command", ["run", "eval"])
def test_run_and_eval_take_repeated_policy_options_and_document_them(command, capsys):
    args = build_parser().parse_args([command, "--policy", "idm", "-O", "headway=2", "--policy-option", "accel=1"]
                                     + (["--cache", "c"] if command == "eval" else []))
    assert args.policy_option == ["headway=2", "accel=1"]
    with pytest.raises(SystemExit):
        build_parser().parse_args([command, "--help"])
    assert "-O KEY=VALUE, --policy-option KEY=VALUE" in capsys.readouterr().out


def test_an_unknown_option_on_the_command_line_is_a_usage_error_before_anything_runs(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "--policy", "idm", "--scenario", "curve-0001", "--out", str(out), "-O", "gap=3"]) == 2
    assert "simbench run: policy 'idm': unknown option 'gap'; its options: horizon: float = 4.0" in capsys.readouterr().err
    assert not out.exists()


class InProcessPool:
    """WorkerPool's interface, each task run here in turn (no worker process to spawn: the test stays fast); the
    task arguments are kept so that a test can read what a worker would get."""

    tasks: list = []

    def __init__(self, fn, workers, timeout=None):
        self.fn = fn

    def run(self, tasks):
        for key, args in tasks:
            InProcessPool.tasks.append(inspect.signature(self.fn).bind(*args).arguments)
            yield key, "ok", self.fn(*args)


def test_eval_hands_the_options_to_its_workers_records_them_and_refuses_a_resume_with_others(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(open_loop, "WorkerPool", InProcessPool)
    built, make = [], open_loop.make_policy
    monkeypatch.setattr(open_loop, "make_policy", lambda *a, **k: built.append(make(*a, **k)) or built[-1])
    cache = write_scene_cache(tmp_path / "cache", [load_scene(EXAMPLES / "lead_vehicle.json")]).folder
    out = tmp_path / "eval"
    base = ["eval", "--policy", "constant_velocity", "--cache", str(cache), "--out", str(out), "--record", "none"]
    assert main(base + ["-O", "num_poses=6"]) == 0
    assert InProcessPool.tasks[-1]["policy_options"] == {"num_poses": 6, "interval": 0.5}  # picklable: a JSON dict
    assert built[0].options == ConstantVelocity.Options(num_poses=6)
    assert json.loads((out / "config.json").read_text())["policy_options"] == {"num_poses": 6, "interval": 0.5}
    capsys.readouterr()
    assert main(base + ["--resume", "-O", "num_poses=4"]) == 2
    assert "policy option num_poses 6, not 4" in capsys.readouterr().err
    assert main(base + ["--resume", "--policy-option", "num_poses=6"]) == 0


def test_a_run_hands_the_options_to_its_workers(fixture_scenarios, tmp_path, monkeypatch):
    bound = []

    class NoWorkers(InProcessPool):
        def run(self, tasks):  # no SUMO: each task's arguments bound to the worker's signature, and an error record
            for key, args in tasks:
                bound.append(inspect.signature(closed_loop.run_scenario).bind(*args).arguments)
                yield key, "error", "stand-in"

    monkeypatch.setattr(closed_loop, "WorkerPool", NoWorkers)
    config = RunConfig("pdm_closed", "smoke", ("curve-0001",), tmp_path / "run", policy_options=("preset=navsim-v2.2",))
    closed_loop.run_suite(config)
    assert [task["policy_options"] for task in bound] == [{"preset": "navsim-v2.2", "num_poses": 40}]
    assert json.loads((tmp_path / "run" / "config.json").read_text())["policy_options"] == bound[0]["policy_options"]


def test_the_docs_list_every_built_in_option_with_its_type_and_default():
    section = DOCS.read_text().split("### The built-in policies' options", 1)[1]
    rows = {}
    for line in section.split("|---|---|\n", 1)[1].splitlines():
        if not line.startswith("| `"):
            break
        for name in re.findall(r"`(\w+)`", line.split("|")[1]):
            rows[name] = line
    for name in BUILT_IN:
        for key, value in options_to_json(load_policy(name).Options()).items():
            assert re.search(rf"`{key}: [a-zA-Z |\\]+ = {re.escape(repr(value))}`", rows[name]), (name, key)
