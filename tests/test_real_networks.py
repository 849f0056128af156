"""Families on real SUMO networks (the ones shipped in the eclipse-sumo wheel under tools/game/): zero-length
lanes give finite map geometry without numpy warnings, and ``traffic_lights:`` programmes file networks."""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import libsumo
import numpy as np
import pytest
import yaml

from simbench.policy import make_policy
from simbench.scene.builder import lane_polygon
from simbench.sim.episode import run_episode
from simbench.sim.episode_scoring import episode_metrics, score_episode
from simbench.sim.scenario import load_spec
from simbench.sim.sumo_build import TLS_PROGRAM, build, sumo_home
from simbench.sim.sumo_map import extract_map, load_net

GRID6 = sumo_home() / "tools" / "game" / "grid6" / "grid6.net.xml"  # six signalised junctions, zero-length junction lanes
ROUTE = ["left0to0/0", "0/0to1/0"]  # east through the traffic light 0/0 (8 links)


def family(tmp_path: Path, **changes) -> Path:
    """A family on a copy of grid6 in ``tmp_path/families``, with ``changes`` to its top-level keys."""
    folder = tmp_path / "families"
    folder.mkdir(exist_ok=True)
    shutil.copy(GRID6, folder / "grid6.net.xml")
    data = {
        "family": "grid6_file", "description": "d", "tests": "t", "duration": 3.0,
        "network": {"file": "grid6.net.xml"},
        "traffic_lights": [{"junction": "0/0", "phases": [{"duration": 1000.0, "state": "rrrrrrrr"}]}],
        "ego": {"route": ROUTE, "position": 50.0, "speed": 5.0},
    } | changes
    path = folder / "grid6_file.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_lane_polygon_of_repeated_points_is_finite_and_warns_nothing():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        point = lane_polygon(np.array([[3.0, 4.0], [3.0, 4.0]]), 3.2)  # a zero-length lane: its one point
        doubled = lane_polygon(np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 0.0], [20.0, 0.0]]), 2.0)
        back = lane_polygon(np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 0.0]]), 2.0)  # turns straight back
    np.testing.assert_array_equal(point, [[3.0, 4.0], [3.0, 4.0]])
    np.testing.assert_allclose(doubled, [[0, -1], [10, -1], [20, -1], [20, 1], [10, 1], [0, 1]])
    assert np.isfinite(back).all() and back.shape == (6, 2)


@pytest.mark.parametrize("net_file", ["grid6/grid6.net.xml", "ramp/ramp.net.xml", "A10KW/osm.net.xml"])
def test_maps_of_real_networks_with_zero_length_lanes_are_finite_without_warnings(net_file):
    net = load_net(sumo_home() / "tools" / "game" / net_file)
    lanes = [ln for e in net.getEdges(withInternal=True) for ln in e.getLanes()]
    assert any(np.ptp(np.asarray(ln.getShape())[:, :2], axis=0).max() == 0 for ln in lanes)  # the case this is about
    start = next(e for e in net.getEdges() if e.allows("passenger"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        geometry = extract_map(net, (start.getID(),), 0).geometry
        assert np.diff(geometry.areas.polygons.offsets).min() >= 3  # no zero-length lane's outline among the areas
        for rows in (geometry.lanes.polygons, geometry.lanes.centerlines, geometry.areas.polygons):
            assert np.isfinite(rows.values).all()
            for point in rows.values[:: max(len(rows.values) // 20, 1)]:
                assert np.isfinite(rows.distances(point)).all()
                assert np.isfinite(rows.distances(point, closed=True)).all()


def test_traffic_lights_programme_a_file_network_and_run_active(tmp_path):
    spec = load_spec(family(tmp_path), seed=1)
    built = build(spec, tmp_path / "families", tmp_path / "cache")
    libsumo.start(["sumo", "-n", str(built.net_file), "--no-step-log", "true", "--no-warnings", "true"])
    try:
        assert libsumo.trafficlight.getProgram("0/0") == TLS_PROGRAM
        assert libsumo.trafficlight.getRedYellowGreenState("0/0") == "rrrrrrrr"
        assert libsumo.trafficlight.getProgram("1/0") == "0"  # the net's own programmes stay for the other lights
    finally:
        libsumo.close()


@pytest.mark.parametrize(
    "light, message",
    [
        ({"junction": "left0", "phases": [{"duration": 9.0, "state": "rrrrrrrr"}]},
         r"traffic_lights\[0\]\.junction: expected a traffic light of the network \(0/0, 0/1, .*\), got 'left0'"),
        ({"junction": "0/0", "phases": [{"duration": 9.0, "state": "rrrr"}]},
         r"traffic_lights\[0\]\.phases\[0\]\.state: expected 8 link states \(one per link of '0/0'\), got 4"),
    ],
)
def test_a_programme_the_file_network_cannot_run_is_an_error(tmp_path, light, message):
    spec = load_spec(family(tmp_path, traffic_lights=[light]), seed=1)
    with pytest.raises(ValueError, match=message):
        build(spec, tmp_path / "families", tmp_path / "cache")


def test_an_episode_on_a_real_network_scores_without_numpy_warnings(tmp_path):
    spec = load_spec(family(tmp_path), seed=1)
    built = build(spec, tmp_path / "families", tmp_path / "cache")
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        log = run_episode(built, make_policy("constant_velocity"))
        metrics = episode_metrics(log)
        result = score_episode(log, None, metrics)
    assert log.plans and 0.0 <= result["scores"]["epdms"] <= 1.0


def test_an_ego_leaving_a_junction_lane_does_not_crash_sumo(tmp_path):
    # real_braunschweig-1004's PDM-Closed reference run: moved by moveToXY(keepRoute=2) from the internal lane ':6_0_4'
    # to no lane at t = 26.9 s, the ego made SUMO 1.28 segfault on the next step. A segfault kills the process, so the
    # run is a subprocess; the world now keeps the ego on its route while it is on an internal lane.
    import subprocess
    import sys

    code = ("import sys; from pathlib import Path; from simbench.eval.closed_loop import reference_progress; "
            "print(reference_progress('real_braunschweig-1004', Path(sys.argv[1])))")
    done = subprocess.run([sys.executable, "-c", code, str(tmp_path / "cache")], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert float(done.stdout.strip().splitlines()[-1]) > 100.0  # it drove on past the junction
