"""Replays: the .rrd read back holds the episode; --record chooses which scenarios get one; the viewer command."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from urllib.parse import unquote

import numpy as np
import pytest
from fixture_scenarios import built
from PIL import Image

from simbench.cli import main
from simbench.eval.closed_loop import RunConfig, run_suite
from simbench.media.events import episode_events
from simbench.media.palette import (
    AGENT_COLORS,
    EGO,
    FUTURE_COLORS,
    HIGHLIGHT,
    LEGEND_BACKGROUND,
    LEGEND_TEXT,
    PATH,
    PLAN,
    RED_LIGHT,
    ROUTE,
)
from simbench.media.replay import write_replay, yaw_quaternions
from simbench.media.top_view import (
    LEGEND_MARGIN,
    LEGEND_PAD,
    LEGEND_ROW,
    PIXELS_PER_METRE,
    SWATCH,
    draw_top_view,
    legend_swatches,
)
from simbench.policy import make_policy
from simbench.records import is_failure
from simbench.report.pages import write_report
from simbench.scene.record import AgentType, Ragged, RedLights
from simbench.sim.episode import run_episode
from simbench.sim.episode_scoring import episode_metrics, score_episode
from simbench.sim.suites import load_suite
from simbench.states import PACIFICA, rear_axle_to_center
from simbench.util.jsonl import read_records

rr = pytest.importorskip("rerun")

pytestmark = pytest.mark.usefixtures("fixture_scenarios")


@pytest.fixture(scope="module")
def collision(tmp_path_factory):
    """constant_velocity driven into the parked car of ``parked_ahead-0001``, scored and recorded."""
    mp = pytest.MonkeyPatch()
    from fixture_scenarios import FIXTURES

    mp.setenv("SIMBENCH_SCENARIOS", str(FIXTURES))
    mp.setenv("SIMBENCH_CACHE", str(tmp_path_factory.getbasetemp() / "sumo-cache"))
    log = run_episode(built("parked_ahead-0001"), make_policy("constant_velocity"))
    metrics = episode_metrics(log)
    result = score_episode(log, None, metrics)
    path = write_replay(log, result, tmp_path_factory.mktemp("replay") / "parked_ahead-0001.rrd", metrics)
    yield log, metrics, result, path
    mp.undo()


def chunks(path: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    for chunk in rr.chunk.RrdReader(path).store().stream().to_chunks():
        out.setdefault(chunk.entity_path, []).append(chunk)
    return out


def column(chunk_list: list, name: str) -> list:
    return [v for c in chunk_list for v in c.to_record_batch().column(name).to_pylist()]


def seconds(values: list) -> np.ndarray:
    return np.array([v.total_seconds() for v in values])


def test_replay_holds_the_episode_entities_and_a_timeline_of_its_length(collision):
    log, _, _, path = collision
    found = chunks(path)
    for entity in (
        "/world/road",
        "/world/lanes",
        "/world/route",
        "/world/ego",
        "/world/ego/box",
        "/world/path",
        "/world/agents",
        "/world/plan",
        "/metrics/nc",
        "/metrics/dac",
        "/metrics/ttc",
        "/metrics/plan_pdms",
        "/ego/speed",
        "/events",
        "/summary",
    ):
        assert entity in found, f"{entity} missing from the recording"
    assert all(c.is_static for c in found["/world/road"])
    ego_times = seconds(column(found["/world/ego"], "sim_time"))
    assert len(ego_times) == len(log.ego_states)
    assert ego_times.max() == pytest.approx(log.duration)
    frames = column(found["/world/ego"], "frame")
    assert sorted(frames) == list(range(len(log.ego_states)))
    # One plan entry per replan, at its replan time.
    assert sorted(seconds(column(found["/world/plan"], "sim_time"))) == pytest.approx([p.step * 0.1 for p in log.plans])
    reader = rr.chunk.RrdReader(path)
    assert reader.blueprints(), "no default blueprint in the recording"


def test_replay_boxes_are_the_logged_agents_in_the_local_frame(collision):
    log, _, _, path = collision
    found = chunks(path)
    origin = np.round(log.ego_states[0, :2])
    batch_frames = column(found["/world/agents"], "frame")
    centers = column(found["/world/agents"], "Boxes3D:centers")
    labels = column(found["/world/agents"], "Boxes3D:labels")
    parked = log.agents.ids.index("parked")
    k = batch_frames.index(10)
    row = labels[k].index(next(l for l in labels[k] if l.startswith("parked ")))
    assert np.allclose(centers[k][row][:2], log.agents.center[10, parked] - origin, atol=1e-4)
    assert len(centers[k]) == int(log.agents.valid[10].sum())


def test_replay_logs_the_collision_event_at_the_time_nc_dropped(collision):
    log, metrics, result, path = collision
    found = chunks(path)
    texts = [t for row in column(found["/events"], "TextLog:text") for t in row]
    times = seconds(column(found["/events"], "sim_time"))
    hit = [i for i, t in enumerate(texts) if "collision with parked" in t]
    assert hit, texts
    assert "ego at fault" in texts[hit[0]]
    assert times[hit[0]] == pytest.approx(result["first_violation_s"]["nc"])
    drop = [i for i, t in enumerate(texts) if t.endswith("NC dropped to 0: at-fault collision")]
    assert drop and times[drop[0]] == pytest.approx(result["first_violation_s"]["nc"])
    # Independently of the metric: the boxes overlap (FCL) at that frame and at no frame before it.
    step = int(round(times[hit[0]] / 0.1))
    center = metrics.rollout.center[..., :2]
    _, frames, _ = metrics.index.overlaps(center, metrics.rollout.center[..., 2], np.arange(center.shape[1]))
    assert frames.min() == step
    # The NC plot is 1 before the hit and 0 from it on.
    nc = np.array([v[0] for v in column(found["/metrics/nc"], "Scalars:scalars")])
    nc_times = seconds(column(found["/metrics/nc"], "sim_time"))
    order = np.argsort(nc_times)
    nc, nc_times = nc[order], nc_times[order]
    assert np.all(nc[nc_times < result["first_violation_s"]["nc"] - 1e-9] == 1.0)
    assert np.all(nc[nc_times >= result["first_violation_s"]["nc"] - 1e-9] == 0.0)


def test_events_are_in_time_order_and_name_the_other_agent(collision):
    log, metrics, _, _ = collision
    events = episode_events(log, metrics)
    assert [e.step for e in events] == sorted(e.step for e in events)
    contacts = [e for e in events if e.kind == "contact"]
    assert [e.agent for e in contacts] == ["parked"]
    assert events[-1].kind == "termination"


def test_yaw_quaternions_rotate_about_z():
    q = yaw_quaternions(np.array([0.0, np.pi / 2, np.pi]))
    assert np.allclose(q, [[0, 0, 0, 1], [0, 0, np.sqrt(0.5), np.sqrt(0.5)], [0, 0, 1, 0]], atol=1e-12)


def test_failure_picture_shows_the_ego_and_the_highlighted_agent(collision, tmp_path):
    log, metrics, result, _ = collision
    step = int(round(result["first_violation_s"]["nc"] / 0.1))
    path = draw_top_view(log, step, tmp_path / "p.png", "NC dropped", highlight="parked")
    image = np.asarray(Image.open(path).convert("RGB"))
    plain = np.asarray(Image.open(draw_top_view(log, step, tmp_path / "q.png", "NC dropped")).convert("RGB"))
    h, w, _ = image.shape
    centre = image[h // 2 - 20 : h // 2 + 20, w // 2 - 40 : w // 2 + 40]
    assert np.any(np.all(centre == EGO, axis=-1)), "the ego box is not drawn at the centre"
    assert np.any(np.all(image == AGENT_COLORS[AgentType.VEHICLE], axis=-1)), "the parked vehicle is not drawn"
    # The highlight: a white outline around the parked car (PIXELS_PER_METRE px per metre from the ego's box centre),
    # absent without it.
    ego_center = rear_axle_to_center(log.ego_states[step, :3], PACIFICA)
    parked = log.agents.center[step, log.agents.ids.index("parked")]
    x, y = (np.array([w / 2, h / 2]) + (parked - ego_center[:2]) * [PIXELS_PER_METRE, -PIXELS_PER_METRE]).astype(int)

    def white_near_parked(picture):
        return int(np.all(picture[y - 25 : y + 25, x - 25 : x + 25] == (255, 255, 255), axis=-1).sum())

    assert white_near_parked(image) > white_near_parked(plain) + 20


def test_record_modes_write_none_the_failures_or_all(tmp_path):
    ids = load_suite("fixtures").scenario_ids
    replays = {}
    for mode in ("none", "failures", "all"):
        records, _ = run_suite(RunConfig("constant_velocity", "fixtures", ids, tmp_path / mode, workers=2, record=mode))
        folder = tmp_path / mode / "replays"
        replays[mode] = {p.stem for p in folder.glob("*.rrd")} if folder.exists() else set()
        failed = {r["scenario_id"] for r in records if is_failure(r)}
        assert failed and failed != set(ids), "the fixture suite should have both failures and passes"
        # Every failure has its picture in every mode; recorded files are named in the records.
        assert {r["scenario_id"] for r in records if r.get("picture")} == failed
        assert all((tmp_path / mode / r["picture"]).exists() for r in records if r.get("picture"))
        assert {r["scenario_id"] for r in records if r.get("replay")} == replays[mode]
        if mode == "failures":
            assert replays[mode] == failed
        # The run's report: one row per family, and every replay and picture linked from it.
        page = (write_report(tmp_path / mode)[0]).read_text()
        links = {unquote(v) for v in re.findall(r'(?:href|src)="([^"#]+)"', page)}
        assert all((tmp_path / mode / link).is_file() for link in links)
        assert {f"replays/{s}.rrd" for s in replays[mode]} | {f"pictures/{s}.png" for s in failed} <= links
        assert sorted(re.findall(r'data-family="([^"]+)"', page)) == sorted({r["family"] for r in records})
    assert replays["none"] == set()
    assert replays["all"] == set(ids)
    assert json.loads((tmp_path / "all" / "config.json").read_text())["record"] == "all"


def test_a_run_that_records_nothing_never_imports_rerun(tmp_path, monkeypatch):
    code = (
        "import sys\n"
        "from simbench.eval.closed_loop import run_scenario\n"
        f"a = run_scenario('follow_stop-0001', 'constant_velocity', {str(tmp_path / 'cache')!r}, 0, "
        f"{str(tmp_path / 'out')!r}, 'failures')\n"
        f"b = run_scenario('parked_ahead-0001', 'constant_velocity', {str(tmp_path / 'cache')!r}, 0, "
        f"{str(tmp_path / 'out')!r}, 'none')\n"
        "print('rerun' in sys.modules, a.get('replay'), b.get('replay'), b['scores']['nc'], b.get('picture'))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    # A passing scenario under 'failures' and a failing one under 'none': no replay, rerun never loaded;
    # the failure's picture is drawn.
    assert out == ["False", "None", "None", "0.0", "pictures/parked_ahead-0001.png"]


def test_replay_command_prints_the_viewer_command_without_a_display(tmp_path, monkeypatch, capsys):
    records, _ = run_suite(RunConfig("constant_velocity", "fixtures", ("parked_ahead-0001",), tmp_path / "run", workers=1))
    assert records[0]["replay"] == "replays/parked_ahead-0001.rrd"
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    assert main(["replay", str(tmp_path / "run")]) == 0
    captured = capsys.readouterr()
    assert "no display" in captured.err
    command = captured.out.strip().split()
    assert Path(command[0]).name == "rerun" and command[-1] == str(tmp_path / "run" / "replays" / "parked_ahead-0001.rrd")
    assert main(["replay", str(tmp_path / "run"), "--scenario", "curve-0001"]) == 2
    assert "recorded: parked_ahead-0001" in capsys.readouterr().err
    assert read_records(tmp_path / "run" / "results.jsonl")[0]["scenario_id"] == "parked_ahead-0001"


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_replay_web_serves_the_viewer_on_localhost_and_ctrl_c_stops_it(tmp_path):
    import signal
    import time
    import urllib.request

    run_suite(RunConfig("constant_velocity", "fixtures", ("parked_ahead-0001",), tmp_path / "run", workers=1))
    port, grpc = _free_port(), _free_port()
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "simbench.cli",
            "replay",
            str(tmp_path / "run"),
            "--web",
            "--port",
            str(port),
            "--grpc-port",
            str(grpc),
        ],
        start_new_session=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        # started with SIGINT ignored, as a child of a process that ignores it inherits (CI's pytest workers did,
        # after a worker pool's start): Ctrl-C must still stop it
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),
    )
    try:
        body, deadline = None, time.monotonic() + 60
        while body is None and time.monotonic() < deadline and process.poll() is None:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2) as response:
                    assert response.status == 200
                    body = response.read().decode(errors="replace")
            except OSError:
                time.sleep(0.5)
        assert body is not None, (
            f"the web viewer never answered: {process.stderr.read1().decode() if process.poll() is not None else ''}"
        )
        assert "rerun" in body.lower()
        process.send_signal(signal.SIGINT)  # what Ctrl-C sends the foreground process
        assert process.wait(timeout=20) == 130
        time.sleep(0.5)
        with pytest.raises(OSError):  # the viewer it started is gone too
            urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
        # the viewer runs in a session of its own (run_viewer), out of reach of the kill above: a failed run of this
        # test once left three viewers serving, and eating CPU, for the rest of the CI run
        subprocess.run(["pkill", "-KILL", "-f", f"web-viewer-port {port} "], check=False)


def test_running_a_red_light_names_the_light_at_the_step_tlc_dropped():
    log = run_episode(built("red_light-0001"), make_policy("constant_velocity"))
    metrics = episode_metrics(log)
    result = score_episode(log, None, metrics)
    assert result["scores"]["tlc"] == 0.0
    events = [e for e in episode_events(log, metrics) if e.text.startswith("TLC dropped to 0: ran a red light (")]
    assert len(events) == 1
    assert events[0].time == pytest.approx(result["first_violation_s"]["tlc"])
    light = events[0].text.split("(")[1].rstrip(")")
    assert light in log.red_lights.ids
    assert log.red_lights.active[events[0].step, log.red_lights.ids.index(light)]


def test_the_rerun_viewer_renders_the_replay_headless(collision, tmp_path):
    """The recording opens in the real viewer with its blueprint: the ego's red box in the top view on the left."""
    import shutil

    from simbench.media.viewer import rerun_binary

    if shutil.which("xvfb-run") is None:
        pytest.skip("xvfb-run not installed: apt-get install xvfb mesa-vulkan-drivers (the .ci/run script installs them)")
    _, _, _, path = collision
    shot = tmp_path / "shot.png"
    run = subprocess.run(
        [
            "xvfb-run",
            "-a",
            rerun_binary(),
            "--renderer",
            "vulkan",
            "--window-size",
            "1280x720",
            "--screenshot-to",
            str(shot),
            str(path),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    if run.returncode != 0 and any(w in (run.stderr + run.stdout).lower() for w in ("adapter", "vulkan", "render context")):
        pytest.skip(f"no Vulkan adapter for the viewer (mesa-vulkan-drivers): {run.stderr[-300:]}")
    assert run.returncode == 0, run.stderr[-2000:]
    image = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    red = (image[..., 0] > 180) & (image[..., 1] < 90) & (image[..., 2] < 90)
    top_view = red[:, : image.shape[1] * 3 // 5]
    # The ego's solid box fills a 10 x 10 pixel square somewhere in the top view; the thin red path line cannot.
    sums = np.pad(top_view.cumsum(0).cumsum(1), ((1, 0), (1, 0)))
    k = 10
    window = sums[k:, k:] - sums[:-k, k:] - sums[k:, :-k] + sums[:-k, :-k]
    assert window.max() >= 0.9 * k * k, "no ego box in the top view"
    assert image.std() > 10, "a blank screenshot"


def test_plans_start_at_the_ego_of_their_replan_step_and_lights_are_recorded(tmp_path):
    log = run_episode(built("red_light-0001"), make_policy("constant_velocity"))
    metrics = episode_metrics(log)
    path = write_replay(log, score_episode(log, None, metrics), tmp_path / "r.rrd", metrics)
    found = chunks(path)
    origin = np.round(log.ego_states[0, :2])
    plan_steps = column(found["/world/plan"], "frame")
    strips = column(found["/world/plan"], "LineStrips3D:strips")
    for step, (planned, _tracked) in zip(plan_steps, strips):
        assert np.allclose(planned[0][:2], log.ego_states[step, :2] - origin, atol=1e-3)
    light_frames = column(found["/world/lights"], "frame")
    colors = column(found["/world/lights"], "LineStrips3D:colors")
    assert sorted(light_frames) == list(range(log.red_lights.active.shape[0]))
    red = np.array([c[0] for c in colors]) == 0xE61E1EFF  # rerun packs RGBA into one u32 (palette.RED_LIGHT)
    assert np.array_equal(red[np.argsort(light_frames)], log.red_lights.active[:, 0])


def test_a_picture_that_cannot_be_drawn_costs_the_media_not_the_score(tmp_path, monkeypatch):
    import simbench.media.writer
    from simbench.eval.closed_loop import run_scenario

    def broken(*args, **kwargs):
        raise OSError("No space left on device")

    monkeypatch.setattr(simbench.media.writer, "draw_top_view", broken)

    record = run_scenario("parked_ahead-0001", "constant_velocity", str(tmp_path / "cache"), 0, str(tmp_path / "out"), "none")
    assert record["scores"]["nc"] == 0.0 and record["picture"] is None
    assert record["media_error"] == "OSError: No space left on device"
    assert not list((tmp_path / "out").rglob("*.tmp"))


def test_file_stems_keep_distinct_ids_distinct():
    from simbench.media.writer import file_stem

    assert file_stem("free_lane-1000@0035") == "free_lane-1000@0035"
    assert file_stem("a b-1") != file_stem("a_b-1") and "/" not in file_stem("../x/y-1")


def _legend_box(image: np.ndarray) -> np.ndarray:
    """The legend box: the run of legend background up from its bottom edge and right from its left edge."""
    bottom, left = image.shape[0] - LEGEND_MARGIN, LEGEND_MARGIN

    def run(pixels: np.ndarray) -> int:
        inside = np.all(pixels == LEGEND_BACKGROUND, axis=-1)
        return len(inside) if inside.all() else int(np.argmin(inside))

    height = run(image[bottom::-1, left + 1])
    width = run(image[bottom, left:])
    return image[bottom - height + 1 : bottom + 1, left : left + width]


def test_failure_picture_has_a_legend_of_the_lines_it_draws_and_no_others(collision, tmp_path):
    def legend_of(image: np.ndarray, expected: list[tuple[str, tuple]], absent: list[tuple]) -> None:
        box = _legend_box(image)
        assert box.shape[0] == len(expected) * LEGEND_ROW + 2 * LEGEND_PAD + 1, "one legend row per entry"
        labels = box[:, LEGEND_PAD + SWATCH[0] + LEGEND_PAD :]  # right of the swatches: only the labels' grey text
        assert np.all(labels > np.array(LEGEND_TEXT) // 2, axis=-1).sum() > 20 * len(expected), "the labels are not written"
        for (name, colour), (x0, y0, x1, y1) in zip(expected, legend_swatches(len(expected))):
            swatch = image[y0 : y1 + 1, x0 : x1 + 1]
            assert np.all(swatch == colour, axis=-1).sum() >= 2 * SWATCH[0], f"no {name} swatch in row {name!r}"
        for colour in absent:
            assert not np.all(box == colour, axis=-1).any(), f"the legend shows {colour}, which the picture does not draw"

    log, _, result, _ = collision
    step = int(round(result["first_violation_s"]["nc"] / 0.1))
    hit = np.asarray(Image.open(draw_top_view(log, step, tmp_path / "hit.png", "NC dropped", highlight="parked")).convert("RGB"))
    legend_of(hit, [("plan", PLAN), ("executed path", PATH), ("route", ROUTE), ("agent hit", HIGHLIGHT)],
              absent=[RED_LIGHT, *FUTURE_COLORS])

    # At the first step: no executed path yet and no agent outlined; a red light 5 m ahead and two futures drawn.
    ego = log.ego_states[0, :2]
    square = ego + np.array([[5.0, -2.0], [7.0, -2.0], [7.0, 2.0], [5.0, 2.0]])
    always_red = np.ones((log.red_lights.active.shape[0], 1), bool)
    lit = replace(log, red_lights=RedLights(("tl",), Ragged.from_rows([square]), always_red))
    ahead = np.c_[np.linspace(0, 20, 9), np.zeros(9)]
    futures = {"human": ego + ahead + [0.0, 3.0], "pdm_closed": ego + ahead - [0.0, 3.0]}
    first = np.asarray(Image.open(draw_top_view(lit, 0, tmp_path / "first.png", paths=futures)).convert("RGB"))
    expected = [("plan", PLAN), ("route", ROUTE), ("human future", FUTURE_COLORS[0]), ("PDM-Closed future", FUTURE_COLORS[1]),
                ("red light", RED_LIGHT)]
    legend_of(first, expected, absent=[PATH, HIGHLIGHT])
