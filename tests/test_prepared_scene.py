"""PreparedScene: the reference and human rows scored once give bit-identical scores to the Scene path."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_api import _busy_scene as grid_of_plans_scene
from test_api import _plans as grid_of_plans
from test_metrics_scenes import _busy_scene as busy_scene
from test_metrics_scenes import _plans as busy_plans

from simbench import NAVSIM_V1_1, NAVSIM_V2_2, PreparedScene, SceneIndex, Trajectory, score_trajectories
from simbench.scene.builder import agent, constant_speed_plan, make_scene, straight_road
from simbench.scoring import score_prepared, score_scenes

PRESETS = ("navsim-v1.1", "navsim-v2.2")


def assert_identical(a, b):
    assert a.preset == b.preset
    for name in ("raw", "filtered", "first_step"):
        x, y = getattr(a, name), getattr(b, name)
        assert list(x) == list(y), name
        for k in x:
            assert x[k].dtype == y[k].dtype and np.array_equal(x[k], y[k]), (name, k, x[k], y[k])
    for name in ("score", "progress", "states"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


def _human_off_road_scene():
    # The human leaves the road too: the filter turns the plans' raw DAC 0 into 1 (v2.2).
    return make_scene(straight_road(lanes=2), ego_y=-1.0, ego_speed=5.0, human=constant_speed_plan(5.0))


def _slow_reference_scene():
    # The reference stops: its progress is below the 5 m threshold.
    road = straight_road(lanes=2, oncoming_lanes=1)
    return make_scene(road, ego_speed=2.0, agents=[agent("lead", x=15.0)], reference=constant_speed_plan(0.0))


def _no_reference_scene():
    return dataclasses.replace(_slow_reference_scene(), reference=None, human=constant_speed_plan(2.0))


SCENES = {
    "busy": (busy_scene, busy_plans),
    "grid64": (grid_of_plans_scene, lambda: Trajectory(grid_of_plans())),
    "human_off_road": (_human_off_road_scene, lambda: Trajectory(busy_plans().poses[[1, 2, 5]])),
    "slow_reference": (_slow_reference_scene, busy_plans),
    "no_reference": (_no_reference_scene, busy_plans),
}


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("scene_name", sorted(SCENES))
@pytest.mark.parametrize("ep_normalisation", ["reference", "batch"])
def test_prepared_scene_scores_are_bit_identical(scene_name, preset, ep_normalisation):
    make, plans_of = SCENES[scene_name]
    index = SceneIndex.build(make())
    plans = plans_of()
    prepared = PreparedScene.build(index, preset)
    expected = score_trajectories(index, plans, preset, ep_normalisation=ep_normalisation)
    assert_identical(score_trajectories(prepared, plans, ep_normalisation=ep_normalisation), expected)
    # Every plan alone, and a group of 3, score what they score in the full call (pairwise EP).
    if ep_normalisation == "reference":
        for rows in ([0], [0, 1, 2], [plans.num_trajectories - 1]):
            assert_identical(score_trajectories(prepared, plans[rows], preset), score_trajectories(index, plans[rows], preset))
            assert np.array_equal(score_trajectories(prepared, plans[rows]).score, expected.score[rows])


def test_the_filter_and_ep_normalisation_matter_in_these_scenes():
    # Otherwise the bit-identity test above would not exercise them.
    v22 = score_trajectories(PreparedScene.build(busy_scene(), "navsim-v2.2"), busy_plans())
    assert any(not np.array_equal(v22.raw[n], v22.filtered[n]) for n in v22.raw)
    off_road = score_trajectories(PreparedScene.build(_human_off_road_scene(), NAVSIM_V2_2), constant_speed_plan(5.0))
    assert off_road.raw["dac"].tolist() == [0.0] and off_road.filtered["dac"].tolist() == [1.0]
    ep = score_trajectories(PreparedScene.build(busy_scene(), "navsim-v1.1"), busy_plans()).raw["ep"]
    assert np.any((ep > 0.0) & (ep < 1.0)) and ep.max() == 1.0
    assert PreparedScene.build(_no_reference_scene()).reference_progress is None
    assert PreparedScene.build(_slow_reference_scene()).reference_progress < NAVSIM_V1_1.progress_threshold
    assert PreparedScene.build(busy_scene(), "navsim-v1.1").human is None  # no human filter in v1.1
    assert PreparedScene.build(busy_scene(), "navsim-v2.2").human is not None


@pytest.mark.parametrize("preset", PRESETS)
def test_prepared_scene_with_previous_states_for_ec(preset):
    index = SceneIndex.build(busy_scene())
    plans = busy_plans()
    previous = score_trajectories(make_scene(straight_road(lanes=2, oncoming_lanes=1), ego_x=-4.0, ego_speed=8.0), plans).states
    prepared = PreparedScene.build(index, preset)
    expected = score_trajectories(index, plans, preset, previous_states=previous)
    assert_identical(score_trajectories(prepared, plans, previous_states=previous), expected)
    assert ("ec" in expected.raw) == (preset == "navsim-v2.2")


def test_prepared_scene_accepts_other_weights_and_rejects_other_rows():
    scene = busy_scene()
    prepared = PreparedScene.build(scene, NAVSIM_V2_2)
    reweighted = dataclasses.replace(NAVSIM_V2_2, name="custom", weights=(("ep", 5.0), ("ttc", 20.0), ("lk", 2.0)))
    assert_identical(score_trajectories(prepared, busy_plans(), reweighted), score_trajectories(scene, busy_plans(), reweighted))
    with pytest.raises(ValueError, match="built for 'navsim-v2.2'.*'navsim-v1.1'"):
        score_trajectories(prepared, busy_plans(), "navsim-v1.1")
    with pytest.raises(ValueError, match="build one per preset"):
        score_trajectories(prepared, busy_plans(), dataclasses.replace(NAVSIM_V2_2, progress_threshold=1.0))
    assert score_trajectories(PreparedScene.build(scene), busy_plans()).preset == "navsim-v1.1"


@pytest.mark.parametrize("preset", PRESETS)
def test_score_prepared_rows_match_each_scene_scored_alone(preset):
    # Scenes with and without a reference and a human row, in one batch of G = 3 plans each.
    names = ["busy", "human_off_road", "slow_reference", "no_reference"]
    prepared = [PreparedScene.build(SCENES[n][0](), preset) for n in names]
    plans = np.stack([busy_plans().poses[[k, k + 2, (k + 5) % 8]] for k in range(len(names))])
    batch = score_prepared(prepared, plans, preset)
    assert batch.score.shape == (len(names), 3) and batch.states.shape == (len(names), 3, 41, 11)
    for b, scene in enumerate(prepared):
        alone = score_trajectories(scene, Trajectory(plans[b]), preset)
        for name in ("raw", "filtered", "first_step"):
            got, want = getattr(batch, name), getattr(alone, name)
            assert list(got) == list(want)
            for k in want:
                assert np.array_equal(got[k][b], want[k]), (name, k)
        assert np.array_equal(batch.score[b], alone.score) and np.array_equal(batch.states[b], alone.states)
    with pytest.raises(ValueError, match="plans: expected 4 groups"):
        score_prepared(prepared, plans[:2], preset)


def _with_ego(scene, vehicle=None, history=None):
    """``scene`` with another ego vehicle and/or history."""
    ego = scene.ego if vehicle is None else dataclasses.replace(scene.ego, vehicle=vehicle)
    return dataclasses.replace(scene, ego=ego, history=scene.history if history is None else history)


@pytest.mark.parametrize("preset", PRESETS)
def test_score_prepared_batches_unlike_egos_and_histories_exactly(preset):
    # score_prepared simulates all rows of one wheel base in one tracker call, computes the box geometry in one call
    # when the egos are alike, and C / HC for scenes with the same history length together: scenes with another
    # vehicle, a shorter history and no history must each still score as they do alone.
    from simbench.scene.record import EgoHistory
    from simbench.states import PACIFICA

    busy = busy_scene()
    short = EgoHistory(busy.history.t[-6:], busy.history.states[-6:])
    long_van = dataclasses.replace(PACIFICA, wheel_base=3.4, front=4.4, width=2.2)
    scenes = [busy, _with_ego(busy, long_van), _with_ego(busy, history=short), _with_ego(busy, history=EgoHistory.empty()),
              _with_ego(_slow_reference_scene(), long_van, short), busy]
    prepared = [PreparedScene.build(s, preset) for s in scenes]
    plans = np.stack([busy_plans().poses[[k, (k + 3) % 8, 7 - k]] for k in range(len(scenes))])
    batch = score_prepared(prepared, plans, preset)
    for b, scene in enumerate(prepared):
        alone = score_trajectories(scene, Trajectory(plans[b]), preset)
        for name in ("raw", "filtered", "first_step"):
            for k, want in getattr(alone, name).items():
                assert np.array_equal(getattr(batch, name)[k][b], want), (b, name, k)
        assert np.array_equal(batch.score[b], alone.score) and np.array_equal(batch.states[b], alone.states), b
    # The ego's size and history change the rows (so the grouping is exercised, not trivially equal).
    assert not np.array_equal(batch.states[0], batch.states[1])
    comfort = "hc" if preset == "navsim-v2.2" else "c"
    assert not np.array_equal(batch.raw[comfort][0], batch.raw[comfort][3]) or preset == "navsim-v1.1"


def test_score_prepared_names_the_bad_plan_element():
    prepared = [PreparedScene.build(busy_scene())] * 2
    plans = np.stack([busy_plans().poses[:3]] * 2)
    plans[1, 2, 4, 1] = np.nan
    with pytest.raises(ValueError, match=r"plans\[1, 2, 4, 1\]: expected a finite number, got nan"):
        score_prepared(prepared, plans)
    with pytest.raises(ValueError, match=r"plans: expected shape \(B, G, K, 3\), got \(2, 3, 8\)"):
        score_prepared(prepared, plans[..., 0])


def _pdm_like_plans(g: int, shift: float) -> Trajectory:
    """``g`` plans of 40 poses at 0.1 s, each with its own t0 pose (``start``), as PDM-Closed's proposals are."""
    t = np.arange(1, 41) * 0.1
    poses = np.zeros((g, 40, 3))
    poses[..., 0] = (4.0 + np.arange(g))[:, None] * t
    poses[..., 1] = shift * np.arange(g)[:, None] * t / 4.0
    start = np.column_stack([np.zeros(g), shift * np.arange(g) * 0.1, np.zeros(g)])
    return Trajectory(poses, 0.1, start=start)


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("ep_normalisation", ["reference", "batch"])
@pytest.mark.parametrize("with_previous", [False, True])
@pytest.mark.parametrize("names", [
    ["busy", "human_off_road", "slow_reference", "no_reference"],  # scenes with 1-2 extra rows: grouped by row count
    ["busy", "grid64", "busy"],
    ["busy", "human_off_road", "busy"],  # a reference and a human row each (v2.2): one group
])
def test_score_scenes_rows_match_each_scene_scored_alone(preset, ep_normalisation, with_previous, names):
    # The first batch mixes scenes with and without reference and human rows (as many rows each or not: both code
    # paths); plans with their own t0 poses in one scene, plain ones in the others.
    indexes = [SceneIndex.build(SCENES[n][0]()) for n in names]
    trajectories = [_pdm_like_plans(3, 0.5) if b == 1 else busy_plans()[[b, b + 2, (b + 5) % 8]] for b in range(len(names))]
    previous = None
    if with_previous:
        before = make_scene(straight_road(lanes=2, oncoming_lanes=1), ego_x=-4.0, ego_speed=8.0)
        earlier = score_trajectories(before, busy_plans())
        previous = np.stack([earlier.states[[b, b + 1, b + 3]] for b in range(len(names))])
    batch = score_scenes(indexes, trajectories, preset, previous_states=previous, ep_normalisation=ep_normalisation)
    assert batch.score.shape == (len(names), 3) and batch.states.shape == (len(names), 3, 41, 11)
    assert ("ec" in batch.raw) == (with_previous and preset == "navsim-v2.2")
    for b, index in enumerate(indexes):
        alone = score_trajectories(index, trajectories[b], preset, ep_normalisation=ep_normalisation,
                                   previous_states=None if previous is None else previous[b])
        assert_identical(batch.of_scene(b), alone)


def test_score_scenes_refuses_unlike_groups():
    indexes = [SceneIndex.build(busy_scene()) for _ in range(2)]
    with pytest.raises(ValueError, match=r"trajectories: expected one Trajectory per scene \(2\), got 1"):
        score_scenes(indexes, [busy_plans()])
    with pytest.raises(ValueError, match=r"expected 8 plans for every scene \(as the first\), got \[8, 3\]"):
        score_scenes(indexes, [busy_plans(), busy_plans()[[0, 1, 2]]])
    with pytest.raises(ValueError, match="ep_normalisation: expected 'reference' or 'batch'"):
        score_scenes(indexes, [busy_plans()] * 2, ep_normalisation="max")
    states = score_trajectories(indexes[0], busy_plans()).states
    with pytest.raises(ValueError, match=r"previous_states: expected shape \(2, 8 or 1, 41, 11\), got \(8, 41, 11\)"):
        score_scenes(indexes, [busy_plans()] * 2, previous_states=states)  # one scene's: it would broadcast to both
    with pytest.raises(ValueError, match=r"previous_states: expected shape \(2, 8 or 1, 41, 11\), got \(1, 8, 41, 11\)"):
        score_scenes(indexes, [busy_plans()] * 2, previous_states=states[None])
    with pytest.raises(ValueError, match=r"Scores.of_scene: expected a batch's \(B, G\) scores, got shape \(8,\)"):
        score_trajectories(indexes[0], busy_plans()).of_scene(0)
