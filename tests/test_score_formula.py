"""One score formula: every total simbench reports (closed-loop runs, eval scenes, ``simbench score``) is
``simbench.scoring.combine`` of the record's own sub-scores under the preset, and that is NAVSIM's formula."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from fixture_scenarios import built

import scenarios
from simbench.cli import main
from simbench.eval.open_loop import evaluate_scenario
from simbench.metrics import MetricResult
from simbench.policy import make_policy
from simbench.presets import NAVSIM_V1_1, NAVSIM_V2_2, PRESETS
from simbench.scene import load_scene
from simbench.scene.cache import write_scene_cache
from simbench.scoring import combine
from simbench.sim.episode import run_episode
from simbench.sim.episode_scoring import episode_metrics, score_episode

EXAMPLES = Path(scenarios.__file__).parent / "examples"
# Sub-scores that make every term of both formulas count (no multiplier at 0, no metric at 1 alone).
CHOSEN = {"nc": 0.5, "dac": 1.0, "ddc": 0.5, "tlc": 1.0, "ttc": 0.0, "lk": 0.0, "c": 0.0}


def _pdms(s: dict) -> float:
    """NAVSIM v1.1's PDMS, written out: NC DAC (5 EP + 5 TTC + 2 C) / 12."""
    return s["nc"] * s["dac"] * (5 * s["ep"] + 5 * s["ttc"] + 2 * s["c"]) / 12


def _epdms(s: dict) -> float:
    """NAVSIM v2.2's EPDMS, written out, with EC's weight dropped when EC is absent."""
    weighted = [(s["ep"], 5), (s["ttc"], 5), (s["lk"], 2), (s["hc"], 2)] + ([(s["ec"], 2)] if "ec" in s else [])
    return s["nc"] * s["dac"] * s["ddc"] * s["tlc"] * sum(v * w for v, w in weighted) / sum(w for _, w in weighted)


@pytest.fixture(scope="module")
def idm_episode(tmp_path_factory):
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SIMBENCH_SCENARIOS", str(Path(__file__).parent / "scenarios"))
        mp.setenv("SIMBENCH_CACHE", str(tmp_path_factory.mktemp("sumo-cache")))
        log = run_episode(built("parked_ahead-0001"), make_policy("idm"))
    return log, episode_metrics(log)


def test_closed_loop_totals_are_the_presets_formula(idm_episode):
    log, metrics = idm_episode
    results = {name: MetricResult(np.array([CHOSEN[name]]), np.array([3])) for name in metrics.results}
    record = score_episode(
        log, reference_progress=log.route_progress() / 0.8, metrics=dataclasses.replace(metrics, results=results)
    )
    scores = record["scores"]
    assert scores["ep"] == pytest.approx(0.8) and scores["ttc"] == 0.0 and scores["nc"] == 0.5
    for p in (NAVSIM_V1_1, NAVSIM_V2_2):
        assert scores[p.score_name] == float(combine(scores, p))
    assert scores["pdms"] == pytest.approx(_pdms(scores), rel=1e-15) and scores["pdms"] > 0
    assert scores["epdms"] == pytest.approx(_epdms(scores), rel=1e-15) and scores["epdms"] > 0


def test_closed_loop_totals_of_the_real_episode_are_combine(idm_episode):
    log, metrics = idm_episode
    scores = score_episode(log, reference_progress=None, metrics=metrics)["scores"]
    assert scores["pdms"] == float(combine(scores, NAVSIM_V1_1)) and scores["epdms"] == float(combine(scores, NAVSIM_V2_2))


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_eval_scene_totals_are_combine_of_their_filtered_sub_scores(tmp_path, name):
    scene = load_scene(EXAMPLES / "lead_vehicle.json")
    cache = write_scene_cache(tmp_path / "cache", [scene])
    (record,) = evaluate_scenario(str(cache.folder), [scene.meta.scene_id], "policies_for_tests:StopPolicy", name)
    assert record["status"] == "ok"
    assert record["score"] < 1.0  # braking to a stop costs progress: the formula's terms are not all 1
    assert record["score"] == float(combine(record["filtered"], PRESETS[name]))
    formula = _pdms if name == "navsim-v1.1" else _epdms
    assert record["score"] == pytest.approx(formula(record["filtered"]), rel=1e-15)


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_simbench_score_totals_are_combine_of_their_rows(capsys, name):
    code = main(
        [
            "score",
            "--scene",
            str(EXAMPLES / "lead_vehicle.json"),
            "--trajectories",
            str(EXAMPLES / "lead_vehicle_plans.json"),
            "--preset",
            name,
            "--json",
        ]
    )
    assert code == 0
    rows = json.loads(capsys.readouterr().out)["trajectories"]
    assert len({r["score"] for r in rows}) > 2  # the example plans score differently
    for row in rows:
        subs = {k: v for k, v in row.items() if k in PRESETS[name].metric_names}
        assert row["score"] == float(combine(subs, PRESETS[name])), row["name"]
