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
    assert {"constant_velocity", "idm", "expert", "remote", "pdm_closed"} <= set(registered())
    with pytest.raises(ValueError, match="unknown policy 'pdm_open'; known: constant_velocity, expert, idm, pdm_closed, remote"):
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
        with pytest.raises(RuntimeError, match=r"poses: expected a non-empty list of finite \[x, y, heading\]"):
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
