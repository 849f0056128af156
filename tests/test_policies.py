"""The policy API: the registry, every registered policy through a short episode, the remote adapter."""

from __future__ import annotations

import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest

from simbench.policy import load_policy, make_policy, registered
from simbench.sim.episode import observe, run_episode
from simbench.sim.suites import load_scenario
from simbench.sim.sumo_build import build
from simbench.sim.sumo_world import SumoWorld

FIXTURES = Path(__file__).parent / "scenarios"


@pytest.fixture(autouse=True)
def _fixture_scenarios(fixture_scenarios):
    pass


class _Planner(BaseHTTPRequestHandler):
    delay = 0.0
    answer = None

    def do_POST(self):
        body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
        time.sleep(self.delay)
        if "reset" in body:
            reply = {"ok": True}
        elif self.answer is not None:
            reply = self.answer
        else:
            v = body["observation"]["ego"]["velocity"][0]
            reply = {"poses": [[v * 0.5 * k, 0.0, 0.0] for k in range(1, 9)], "interval": 0.5}
        data = json.dumps(reply).encode()
        try:
            self.send_response(200)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(data)))
            self.end_headers()
            self.wfile.write(data)
        except BrokenPipeError:  # the client gave up (the timeout test)
            pass

    def log_message(self, *args):
        pass


@pytest.fixture
def planner_server():
    handler = type("Handler", (_Planner,), {})
    server = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_port}/plan", handler
    server.shutdown()


def test_registry_holds_the_baselines_and_unknown_names_list_them():
    assert {"constant_velocity", "idm", "expert", "remote", "pdm_closed", "pdm_closed_corrected"} <= set(registered())
    known = "constant_velocity, expert, idm, pdm_closed, pdm_closed_corrected, remote"
    with pytest.raises(ValueError, match=f"unknown policy 'pdm_open'; known: {known}"):
        load_policy("pdm_open")


def test_an_incomplete_policy_class_is_refused():
    with pytest.raises(TypeError, match="not a simbench policy, missing plan, version"):
        load_policy("tests_incomplete_policy:Incomplete")
    with pytest.raises(ValueError, match="cannot import"):
        load_policy("no_such_module:Thing")


@pytest.mark.parametrize("name", sorted(registered()))
def test_every_registered_policy_drives_a_short_episode(name, planner_server, monkeypatch):
    monkeypatch.setenv("SIMBENCH_REMOTE_URL", planner_server[0])
    spec, folder = load_scenario("follow_stop-0001")
    log = run_episode(build(spec, folder), make_policy(name))
    assert log.termination in ("duration", "goal") and log.duration > 5.0
    assert log.route_progress() > 30.0
    assert (len(log.plans) > 0) == (name != "expert")


def test_remote_policy_reports_timeouts_and_bad_answers(planner_server):
    url, handler = planner_server
    spec, folder = load_scenario("follow_stop-0001")
    policy = make_policy("remote", url=url, timeout=0.3)
    with SumoWorld(build(spec, folder)) as world:
        obs = observe(world, [world.ego_state])
        assert policy.plan(obs).poses.shape == (1, 8, 3)
        handler.delay = 1.0
        with pytest.raises(RuntimeError, match="no answer within 0.3 s"):
            policy.plan(obs)
        handler.delay, handler.answer = 0.0, {"poses": [[1, 2]]}
        with pytest.raises(RuntimeError, match=r"poses\[0\]: expected an \[x, y, heading\] pose, got \[1, 2\]"):
            policy.plan(obs)
    with pytest.raises(ValueError, match="expected an http"):
        make_policy("remote", url="localhost:8000")


def test_observation_raster_shows_road_route_and_agents():
    spec, folder = load_scenario("follow_stop-0001")
    with SumoWorld(build(spec, folder)) as world:
        for _ in range(3):
            world.step(world.ego_state)
        obs = observe(world, [world.ego_state] * 4)
    raster = obs.raster(size=100, resolution=1.0)
    assert raster.shape == (5, 100, 100)
    assert raster[0, 50, 50] == 1.0 and raster[0, 50, 5] == 0.0  # the ego stands on the road; 45 m to its left is off it
    assert raster[2].sum() > 50  # the route centreline runs through the picture
    # The follower is 30 m behind: ego-frame x = -30 -> row 50 + 30.
    assert raster[3, 78:83, 48:53].max() == 1.0 and raster[3, :40].max() == 0.0
    assert obs.agents.num_frames == 4 and obs.command.name == "STRAIGHT"


POLICY_FILE = '''
from dataclasses import dataclass

import numpy as np

from simbench.trajectory import Trajectory


@dataclass
class Gains:  # a dataclass needs its module in sys.modules: the file is imported under a name of its own
    speed: float = 2.0


class Crawl:
    name = "crawl"
    version = "7"

    def reset(self, scenario):
        self.gains = Gains()

    def plan(self, observation):
        x = self.gains.speed * 0.5 * np.arange(1, 9)
        return Trajectory(np.stack([x, np.zeros(8), np.zeros(8)], axis=-1))
'''


def test_a_policy_file_given_by_path_loads_here_and_in_workers(tmp_path, monkeypatch):
    from simbench.eval.closed_loop import RunConfig, run_suite

    (tmp_path / "mypol.py").write_text(POLICY_FILE)
    monkeypatch.chdir(tmp_path)  # a relative path, as typed on the command line
    cls = load_policy("mypol.py:Crawl")
    assert cls.name == "crawl" and load_policy(f"{tmp_path}/mypol.py:Crawl") is cls  # one module per file
    records, _ = run_suite(RunConfig("mypol.py:Crawl", "fixtures", ("follow_stop-0001",), tmp_path / "run", workers=1,
                                     cache_dir=tmp_path / "cache", record="none"))
    assert records[0]["status"] == "ok", records[0].get("error")
    with pytest.raises(ValueError, match=r"policy 'nosuch\.py:Crawl': cannot import: no such file 'nosuch\.py'"):
        load_policy("nosuch.py:Crawl")
    with pytest.raises(ValueError, match=r"module '.*mypol\.py' has no attribute 'Walk'"):
        load_policy("mypol.py:Walk")


def test_a_module_that_cannot_be_imported_hints_at_pythonpath():
    hint = r"cannot import module 'mypol' \(No module named 'mypol'\); put its folder on PYTHONPATH, or give the file as"
    with pytest.raises(ValueError, match=hint):
        load_policy("mypol:Crawl")
