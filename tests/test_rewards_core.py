"""The reward core: reward specs on simbench's presets, group advantages, and batched scoring from a cache.

Two hand-built scenes in a cache written by the test: ``busy`` (a slow lead car, a parked car, a cone at the
road edge, an oncoming car, a junction, a red light, a human row) and ``open`` (an empty road).
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

import simbench
from rewards import (
    ADVANTAGES,
    REWARDS,
    RewardInputError,
    RewardScorer,
    UnknownScene,
    group_advantages,
    reward_spec,
    score_batch,
)
from simbench.scene.builder import agent, constant_speed_plan, make_scene, straight_road, with_area

K = np.arange(1, 9) * 0.5  # [s] the plan's pose times


def _box(x0, x1, y0, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


@functools.cache
def _scenes() -> dict[str, simbench.Scene]:
    road = with_area(straight_road(lanes=2, oncoming_lanes=1), _box(60.0, 80.0, -10.0, 15.0))
    busy = make_scene(
        road,
        ego_speed=8.0,
        agents=[
            agent("lead", x=25.0, speed=4.0),
            agent("parked", x=45.0, y=3.5),
            agent("cone", x=18.0, y=-1.2, kind=simbench.AgentType.STATIC, length=0.5, width=0.5),
            agent("oncoming", x=90.0, y=7.0, heading=np.pi, speed=10.0),
        ],
        red_lights=simbench.RedLights(("tl",), simbench.Ragged.from_rows([_box(26.0, 30.0, 1.75, 5.25)]), np.ones((51, 1), bool)),
        reference=constant_speed_plan(6.0),
        human=constant_speed_plan(6.0, y=0.2),
        scene_id="busy",
    )
    open_road = make_scene(straight_road(), ego_speed=10.0, reference=constant_speed_plan(10.0), scene_id="open")
    return {"busy": busy, "open": open_road}


def _group() -> np.ndarray:
    """Six plans ``(6, 8, 3)``: stop, slow, into the lead car, a lane change, off the road, curving left."""
    rows = [
        constant_speed_plan(0.0).poses[0],
        constant_speed_plan(4.0).poses[0],
        constant_speed_plan(12.0).poses[0],
        np.stack([8.0 * K, 3.5 * np.clip(K / 2.0, 0, 1), np.zeros(8)], axis=-1),
        np.stack([8.0 * K, -4.0 * np.clip(K / 2.0, 0, 1), np.zeros(8)], axis=-1),
        np.stack([8.0 * K, 0.3 * K**2, 0.15 * K], axis=-1),
    ]
    return np.stack(rows)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return simbench.write_scene_cache(tmp_path_factory.mktemp("rewards") / "cache", list(_scenes().values()))


@pytest.fixture(scope="module")
def scorer(cache):
    return RewardScorer(cache)


@pytest.fixture(scope="module")
def pdms(scorer):
    return scorer.score_batch(["busy", "open"], np.stack([_group(), _group()]), "pdms")


# ---------------------------------------------------------------------------------------------
# Reward specs
# ---------------------------------------------------------------------------------------------


def test_pdms_is_navsim_v1_1_and_epdms_is_v2_2():
    assert REWARDS["pdms"].preset is simbench.NAVSIM_V1_1
    assert REWARDS["epdms"].preset is simbench.NAVSIM_V2_2
    assert dict(REWARDS["pdms"].weights) == {"ep": 5.0, "ttc": 5.0, "c": 2.0, "ddc": 0.0}


@pytest.mark.parametrize("reward", ["pdms", "epdms"])
def test_the_reward_is_the_scorers_score(pdms, scorer, reward):
    batch = pdms if reward == "pdms" else scorer.score_batch(["busy", "open"], np.stack([_group(), _group()]), reward)
    p = REWARDS[reward].preset
    for b, scene in enumerate(_scenes().values()):
        alone = simbench.score_trajectories(scene, simbench.Trajectory(_group()), p)
        assert np.array_equal(batch.rewards[b], alone.score)
        assert batch.sub_scores.keys() == alone.filtered.keys()
        for name, values in alone.filtered.items():
            assert np.array_equal(batch.sub_scores[name][b], values), name
        for name, steps in alone.filtered_first_step().items():
            assert np.array_equal(batch.first_violation_s[name][b], np.where(steps < 0, np.nan, steps / 10), equal_nan=True)
    assert np.array_equal(simbench.combine(batch.sub_scores, p), batch.rewards)
    assert len(np.unique(batch.rewards)) >= 4  # the plans differ, or the comparison proves little


def test_pdms_is_eq_9(pdms):
    s = pdms.sub_scores
    eq9 = s["nc"] * s["dac"] * (5 * s["ep"] + 5 * s["ttc"] + 2 * s["c"]) / 12
    np.testing.assert_allclose(pdms.rewards, eq9, rtol=0, atol=1e-12)


def test_weights_5_20_2_change_the_reward_as_the_formula_says(scorer, pdms):
    spec = reward_spec("pdms", {"ep": 5, "ttc": 20, "c": 2})
    assert spec.preset.multipliers == ("nc", "dac") and dict(spec.weights) == {"ep": 5.0, "ttc": 20.0, "c": 2.0}
    batch = scorer.score_batch(["busy", "open"], np.stack([_group(), _group()]), "pdms", {"ep": 5, "ttc": 20, "c": 2})
    s = pdms.sub_scores
    expected = s["nc"] * s["dac"] * (5 * s["ep"] + 20 * s["ttc"] + 2 * s["c"]) / 27
    np.testing.assert_allclose(batch.rewards, expected, rtol=0, atol=1e-12)
    assert not np.allclose(batch.rewards, pdms.rewards)  # some plan has TTC < 1 and NC * DAC > 0
    assert np.array_equal(scorer.score_batch(["busy"], _group()[None], spec).rewards, batch.rewards[:1])


@pytest.mark.parametrize(
    "name, weights, match",
    [
        ("pdmx", None, r"reward: unknown reward 'pdmx'; known: pdms, epdms, navsim-v1.1, navsim-v2.2"),
        ("pdms", {"speed": 1.0}, r"weights\['speed'\]: .*unknown metrics \['speed'\]; known: .*'ttc'"),
        ("pdms", {"nc": 1.0}, r"weights\['nc'\]: nc multiplies the pdms reward"),
        ("pdms", {"ep": -1.0}, r"weights\['ep'\]: expected a finite non-negative number, got -1.0"),
        ("pdms", {"ep": float("nan")}, r"weights\['ep'\]: expected a finite non-negative number, got nan"),
        ("pdms", {"ep": "5"}, r"weights\['ep'\]: expected a number, got '5'"),
        ("pdms", {"ep": 0.0}, r"weights: expected at least one positive weight"),
        ("pdms", {}, r"weights: expected at least one positive weight"),
    ],
)
def test_bad_reward_specs_name_the_field(name, weights, match):
    with pytest.raises(RewardInputError, match=match):
        reward_spec(name, weights)


# ---------------------------------------------------------------------------------------------
# Group advantages
# ---------------------------------------------------------------------------------------------


def test_advantages_follow_their_formulas():
    r = np.array([[1.0, 0.5, 0.0], [0.2, 0.2, 0.8]])
    mean = r.mean(axis=1, keepdims=True)
    assert np.allclose(group_advantages(r), r - mean)
    assert np.allclose(group_advantages(r, "std", eps=1e-6), (r - mean) / (r.std(axis=1, keepdims=True) + 1e-6))
    others = np.array([[np.delete(row, i).mean() for i in range(3)] for row in r])
    assert np.allclose(group_advantages(r, "loo"), r - others)
    assert np.allclose(group_advantages(r).sum(axis=1), 0.0)


@pytest.mark.parametrize("kind", ADVANTAGES)
def test_a_group_of_one_or_of_equal_rewards_has_no_advantage(kind):
    assert np.array_equal(group_advantages(np.array([[0.7], [0.1]]), kind), np.zeros((2, 1)))
    assert np.array_equal(group_advantages(np.full((1, 4), 0.3), kind), np.zeros((1, 4)))


@pytest.mark.parametrize(
    "rewards, kind, match",
    [
        (np.zeros((2, 3)), "rank", r"advantage: unknown kind 'rank'; known: mean, std, loo"),
        (np.zeros(3), "mean", r"rewards: expected shape \(B, G\), got \(3,\)"),
        (np.array([[0.0, np.nan]]), "mean", r"rewards\[0, 1\]: expected a finite number, got nan"),
    ],
)
def test_bad_advantage_input_names_the_field(rewards, kind, match):
    with pytest.raises(RewardInputError, match=match):
        group_advantages(rewards, kind)


# ---------------------------------------------------------------------------------------------
# Batched scoring
# ---------------------------------------------------------------------------------------------


def test_each_plan_gets_what_it_gets_scored_alone(scorer, pdms):
    for g in range(len(_group())):
        alone = scorer.score_batch(["busy", "open"], np.stack([_group(), _group()])[:, g : g + 1])
        assert np.array_equal(alone.rewards[:, 0], pdms.rewards[:, g]), g
        for name, values in alone.sub_scores.items():
            assert np.array_equal(values[:, 0], pdms.sub_scores[name][:, g]), (g, name)


def test_scores_do_not_depend_on_the_batch_or_the_order_of_scenes(scorer, pdms):
    plans = np.stack([_group(), _group()])
    swapped = scorer.score_batch(["open", "busy"], plans[::-1])
    assert np.array_equal(swapped.rewards, pdms.rewards[::-1])
    repeated = scorer.score_batch(["busy", "busy", "open", "busy"], plans[[0, 0, 1, 0]])
    assert np.array_equal(repeated.rewards, pdms.rewards[[0, 0, 1, 0]])
    for name in pdms.first_violation_s:
        assert np.array_equal(swapped.first_violation_s[name], pdms.first_violation_s[name][::-1], equal_nan=True)


def test_advantages_are_per_scene(pdms):
    assert np.array_equal(pdms.advantages, group_advantages(pdms.rewards, "mean"))
    assert not np.array_equal(pdms.rewards[0], pdms.rewards[1])


def test_first_violation_is_in_seconds_and_nan_without_one(pdms):
    assert {"nc", "dac", "ttc", "c"} <= pdms.first_violation_s.keys()
    for name, seconds in pdms.first_violation_s.items():
        violated = pdms.sub_scores[name] < 1.0
        assert np.array_equal(np.isnan(seconds), ~violated), name
        steps = seconds[violated] * 10
        assert np.all((0 <= steps) & (steps <= 40)) and np.array_equal(steps, np.round(steps)), name
    assert np.isnan(pdms.first_violation_s["dac"][1, 0])  # standing on an open road
    assert 0.5 < pdms.first_violation_s["dac"][0, 4] < 4.0  # driving off the road, after a while


def test_the_lru_holds_max_scenes_and_an_evicted_scene_scores_the_same(cache, pdms):
    small = RewardScorer(cache, max_scenes=1)
    plans = np.stack([_group(), _group()])
    for _ in range(2):
        assert np.array_equal(small.score_batch(["busy", "open"], plans).rewards, pdms.rewards)
    # A call looks all its scenes up first: the second finds "open" (held since the first call) before building
    # "busy", which then evicts it.
    assert (small.hits, small.misses) == (1, 3)
    small.score_batch(["open"], plans[1:])
    assert (small.hits, small.misses) == (1, 4)
    small.score_batch(["open"], plans[1:])
    assert (small.hits, small.misses) == (2, 4)


def test_rewards_differing_only_in_weights_share_a_prepared_scene(cache):
    scorer = RewardScorer(cache)
    plans = _group()[None]
    scorer.score_batch(["busy"], plans, "pdms")
    scorer.score_batch(["busy"], plans, "pdms", {"ep": 5, "ttc": 20, "c": 2})
    assert (scorer.hits, scorer.misses) == (1, 1)
    scorer.score_batch(["busy"], plans, "epdms")
    assert (scorer.hits, scorer.misses) == (1, 2)


def test_the_module_level_score_batch_matches_the_scorer(cache, pdms):
    batch = score_batch(cache.folder, ["busy", "open"], np.stack([_group(), _group()]), advantage="loo")
    assert np.array_equal(batch.rewards, pdms.rewards)
    assert np.allclose(batch.advantages, group_advantages(pdms.rewards, "loo"))


def test_an_empty_batch_is_empty(scorer):
    batch = scorer.score_batch([], np.zeros((0, 3, 8, 3)))
    assert batch.rewards.shape == batch.advantages.shape == (0, 3)
    assert scorer.score_batch([], []).rewards.shape == (0, 0)


def _nan_at(index):
    plans = np.stack([_group(), _group()])
    plans[index] = np.nan
    return plans


@pytest.mark.parametrize(
    "ids, trajectories, error, match",
    [
        (["busy", "gone"], np.zeros((2, 3, 8, 3)), UnknownScene, r"scene_ids: unknown scene id 'gone' \(2 scenes in "),
        ("busy", np.zeros((1, 3, 8, 3)), RewardInputError, r"scene_ids: expected a list of scene id strings, got str"),
        ([3], np.zeros((1, 3, 8, 3)), RewardInputError, r"scene_ids\[0\]: expected a scene id string, got 3"),
        (["busy"], np.zeros((2, 3, 8, 3)), RewardInputError, r"expected shape \(1, G, 8, 3\) .*, got \(2, 3, 8, 3\)"),
        (["busy"], np.zeros((1, 3, 7, 3)), RewardInputError, r"expected shape \(1, G, 8, 3\) .*, got \(1, 3, 7, 3\)"),
        (["busy"], np.zeros((3, 8, 3)), RewardInputError, r"got \(3, 8, 3\)"),
        (["busy"], np.zeros((1, 0, 8, 3)), RewardInputError, r"with G >= 1, got \(1, 0, 8, 3\)"),
        (["busy", "open"], _nan_at((1, 2, 5, 0)), RewardInputError, r"trajectories\[1, 2, 5, 0\]: expected a finite .* got nan"),
        (["busy"], np.full((1, 3, 8, 3), np.inf), RewardInputError, r"trajectories\[0, 0, 0, 0\]: .* got inf"),
        (["busy"], np.full((1, 3, 8, 3), "1"), RewardInputError, r"trajectories: expected numbers .* got dtype <U1"),
        (["busy"], [[[[0.0] * 3] * 8], [[0.0] * 3]], RewardInputError, r"trajectories: expected numbers"),
    ],
)
def test_bad_batches_name_the_field(scorer, ids, trajectories, error, match):
    with pytest.raises(error, match=match):
        scorer.score_batch(ids, trajectories)


def test_bad_reward_or_advantage_in_a_batch_name_the_field(scorer):
    plans = _group()[None]
    with pytest.raises(RewardInputError, match="reward: unknown reward 'pdm'"):
        scorer.score_batch(["busy"], plans, "pdm")
    with pytest.raises(RewardInputError, match=r"weights\['ttc'\]: expected a finite non-negative number, got inf"):
        scorer.score_batch(["busy"], plans, "pdms", {"ttc": float("inf")})
    with pytest.raises(RewardInputError, match="advantage: unknown kind 'median'"):
        scorer.score_batch(["busy"], plans, advantage="median")
    with pytest.raises(ValueError):  # both errors are ValueErrors: a caller can catch client mistakes at once
        scorer.score_batch(["nowhere"], plans)


def test_threads_scoring_the_same_scenes_at_once_get_what_each_gets_alone(cache):
    # FCL objects are re-posed for every test: each thread poses its own (a shared ego box, posed by one thread while
    # another tested it, gave wrong NC and TTC values). Switching threads every microsecond puts the switches inside the
    # contact sweeps.
    import sys
    import threading

    scorer = RewardScorer(cache)
    plans = np.stack([np.concatenate([_group()] * 4), np.concatenate([_group()] * 4)])
    want = {r: scorer.score_batch(["busy", "open"], plans, r) for r in ("pdms", "epdms")}
    assert (want["pdms"].sub_scores["nc"] < 1).any()  # contacts, so the sweep poses boxes
    wrong: list[str] = []

    def score(reward: str) -> None:
        for _ in range(20):
            got = scorer.score_batch(["busy", "open"], plans, reward)
            if not all(np.array_equal(got.sub_scores[k], v) for k, v in want[reward].sub_scores.items()):
                wrong.append(reward)

    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    try:
        threads = [threading.Thread(target=score, args=(r,)) for r in ("pdms", "epdms") * 2]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        sys.setswitchinterval(interval)
    assert wrong == []
