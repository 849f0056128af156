"""``simbench score``: tables, JSON, and exit code 2 with a clear message for bad files."""

from __future__ import annotations

import json
from pathlib import Path

from simbench.cli import main

EXAMPLES = Path(__file__).resolve().parents[1] / "scenarios" / "examples"
SCENE, PLANS = str(EXAMPLES / "lead_vehicle.json"), str(EXAMPLES / "lead_vehicle_plans.json")


def test_score_json_output(capsys):
    assert main(["score", "--scene", SCENE, "--trajectories", PLANS, "--preset", "navsim-v2.2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    rows = {r["name"]: r for r in out["trajectories"]}
    assert out["preset"] == "navsim-v2.2"
    assert set(rows) == {"keep_speed", "follow", "stop", "swerve_left"}
    assert rows["keep_speed"]["score"] == 1.0
    assert rows["stop"]["hc"] == 0.0  # braking from 10 m/s to 0 in 0.5 s is not comfortable
    assert rows["swerve_left"]["lk"] == 0.0  # 3 m off the centreline for more than 2 s
    assert 0 < rows["follow"]["ep"] < 1


def test_score_table_output(capsys):
    assert main(["score", "--scene", SCENE, "--trajectories", PLANS]) == 0
    out = capsys.readouterr().out
    assert "navsim-v1.1" in out and "follow" in out and "TTC" in out


def test_bad_scene_file_exits_2_naming_the_field(tmp_path, capsys):
    bad = json.loads(Path(SCENE).read_text())
    bad["ego"]["velocity"] = "fast"
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    assert main(["score", "--scene", str(tmp_path / "bad.json"), "--trajectories", PLANS]) == 2
    assert "ego.velocity: expected [vx, vy]" in capsys.readouterr().err


def test_bad_trajectory_file_exits_2(tmp_path, capsys):
    (tmp_path / "t.json").write_text(json.dumps({"trajectories": [[[1, 2]]]}))
    assert main(["score", "--scene", SCENE, "--trajectories", str(tmp_path / "t.json")]) == 2
    assert "trajectories[0][0]: expected an [x, y, heading] pose, got [1, 2]" in capsys.readouterr().err
    assert main(["score", "--scene", str(tmp_path / "missing.json"), "--trajectories", PLANS]) == 2
    assert "no such file" in capsys.readouterr().err
