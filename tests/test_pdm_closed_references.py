"""Which PDM-Closed plan normalises EP: the eval preset's own (NAVSIM's metric cache), and in the closed loop one
planned from each plan's own observation."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from fixture_scenarios import built

import scenarios
from policies.pdm_closed import PDMClosed
from simbench import Trajectory, observation_from_scene, score_trajectories
from simbench.eval.open_loop import evaluate
from simbench.policy import make_policy
from simbench.scene import load_scene
from simbench.scene.cache import CacheError, SceneCache, write_scene_cache
from simbench.sim.episode import run_episode
from simbench.sim.episode_scoring import PLAN_PRESETS, scene_at, score_episode, score_episode_plans

EXAMPLE = Path(scenarios.__file__).parent / "examples" / "lead_vehicle.json"


def _pdm_cache(folder: Path, preset: str, version: str = PDMClosed.version) -> Path:
    """A one-scene cache whose cache.json says PDM-Closed ``version`` planned its references under ``preset``."""
    scene = load_scene(EXAMPLE)
    scene = replace(scene, reference=PDMClosed(PDMClosed.Options(preset=preset)).plan(observation_from_scene(scene)))
    write_scene_cache(folder, [scene])
    meta = json.loads((folder / "cache.json").read_text())
    meta["options"].update(reference_policy="pdm_closed", reference_preset=preset, reference_version=version)
    (folder / "cache.json").write_text(json.dumps(meta))
    return folder


@pytest.mark.parametrize("preset", ["navsim-v1.1", "navsim-v2.2"])
def test_an_eval_normalises_ep_by_pdm_closed_planned_under_its_own_preset(tmp_path, preset):
    cache = _pdm_cache(tmp_path / "cache", "navsim-v1.1")
    records, _ = evaluate("policies_for_tests:StopPolicy", cache, preset, tmp_path / "out", record="none")
    (record,) = records
    note = json.loads((tmp_path / "out" / "config.json").read_text())["references"]
    scene = SceneCache(cache).load(record["scene_id"])
    obs = observation_from_scene(scene)
    expected_reference = PDMClosed(PDMClosed.Options(preset=preset)).plan(obs)
    if preset == "navsim-v1.1":
        assert note == "pdm_closed from the cache (planned under navsim-v1.1)"
    else:
        assert note == "pdm_closed re-planned under navsim-v2.2 (the cache's were planned under navsim-v1.1)"
    rescored = replace(scene, reference=expected_reference)
    plan = make_policy("policies_for_tests:StopPolicy").plan(obs)
    assert record["raw"]["ep"] == float(score_trajectories(rescored, plan, preset).raw["ep"][0])
    assert record["raw"]["ep"] < 1.0  # stopping makes less progress than PDM-Closed: EP has a real reference


def test_an_eval_refuses_references_an_older_pdm_closed_planned(tmp_path):
    cache = _pdm_cache(tmp_path / "cache", "navsim-v1.1", version="1")
    with pytest.raises(CacheError, match="planned by pdm_closed version 1; this simbench's is version 2: rebuild"):
        evaluate("constant_velocity", cache, "navsim-v1.1", tmp_path / "out", record="none")


def test_a_version_1_cache_is_refused(tmp_path):
    cache = _pdm_cache(tmp_path / "cache", "navsim-v1.1")
    meta = json.loads((cache / "cache.json").read_text())
    meta["version"] = 1
    (cache / "cache.json").write_text(json.dumps(meta))
    with pytest.raises(CacheError, match="cache format version 1; this simbench reads version 2: rebuild it"):
        SceneCache(cache)


@pytest.fixture(scope="module")
def stop_episode(tmp_path_factory):
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SIMBENCH_SCENARIOS", str(Path(__file__).parent / "scenarios"))
        mp.setenv("SIMBENCH_CACHE", str(tmp_path_factory.mktemp("sumo-cache")))
        return run_episode(built("empty_straight-0001"), make_policy("policies_for_tests:StopPolicy"))


def test_closed_loop_plans_are_scored_against_pdm_closed_from_their_own_observation(stop_episode):
    with_refs = score_episode(stop_episode, reference_progress=None)
    without = score_episode(stop_episode, reference_progress=None, plan_references=False)
    assert with_refs["plan_reference"] == "pdm_closed"
    assert without["plan_reference"] == "none (EP against the plan's own progress)"
    # Braking to a stop on an empty road: against its own progress every plan's EP is 1; against PDM-Closed's, far less.
    for name in ("navsim-v1.1", "navsim-v2.2"):
        ours, theirs = np.array(with_refs["plan_scores"][name]), np.array(without["plan_scores"][name])
        assert np.all(ours <= theirs + 1e-12) and ours.mean() < theirs.mean() - 0.1, name
    assert with_refs["scores"] == without["scores"]  # the run-level scores do not depend on it


def test_an_episodes_plans_scored_in_one_batch_score_what_each_scores_alone(stop_episode):
    # score_episode_plans scores every plan and plans every reference in batches; each plan's score must be what
    # scoring it alone gives: its own scene, PDM-Closed planned from that scene's observation, EC against the plan
    # before it.
    log = stop_episode
    batched = score_episode_plans(log)
    planner = PDMClosed()
    scenes = [scene_at(log, plan.step) for plan in log.plans]
    references = [planner.plan_under(observation_from_scene(s), PLAN_PRESETS) for s in scenes]
    for one, many in zip(references, PDMClosed().plan_under_batch([observation_from_scene(s) for s in scenes], PLAN_PRESETS)):
        for preset in PLAN_PRESETS:
            assert np.array_equal(one[preset].poses, many[preset].poses) and np.array_equal(one[preset].start, many[preset].start)
    for preset in PLAN_PRESETS:
        alone = []
        for k, (plan, scene) in enumerate(zip(log.plans, scenes)):
            previous = log.plans[k - 1].states[None] if k else None
            scored = score_trajectories(replace(scene, reference=references[k][preset]), Trajectory(plan.poses, plan.interval),
                                        preset, previous_states=previous, previous_shift=log.replan_steps)
            alone.append(float(scored.score[0]))
        assert batched[preset].tolist() == alone, preset
    assert len(set(batched["navsim-v2.2"].tolist())) > 1  # the plans score differently: the comparison can fail
