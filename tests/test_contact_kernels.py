"""NC's and TTC's compiled contact classification and the compiled multiple-lanes test against the numpy code
they replaced (kept in benchmarks/legacy_scoring.py), on representative scenes with 50 agents and plans that
brake, speed, leave the road and cross lanes."""

from __future__ import annotations

import functools
import sys
from pathlib import Path

import numpy as np
import pytest

from simbench.metrics.collision import classify_contacts, no_at_fault_collision
from simbench.metrics.rollout import EgoRollout
from simbench.metrics.ttc import time_to_collision
from simbench.scene.index import SceneIndex
from simbench.scoring import _simulate

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import legacy_scoring  # noqa: E402
from scenes import curved_scene, road_plans  # noqa: E402

SEEDS = (0, 1, 2)


@functools.cache
def _rollout(seed: int) -> tuple[EgoRollout, SceneIndex]:
    index = SceneIndex.build(curved_scene(num_agents=50, seed=seed))
    plans = road_plans(index.scene, 96, seed=10 + seed)
    plans.poses[:8] *= np.linspace(0.0, 0.05, 8)[:, None, None]  # near standstill: the stopped-ego rules
    return EgoRollout.build(_simulate(index, [plans]), index), index


@pytest.mark.parametrize("seed", SEEDS)
def test_nc_classification_matches_numpy(seed):
    rollout, index = _rollout(seed)
    # Every (plan, state, agent) within 15 m, not only the overlapping ones: all the rules get exercised.
    agents = index.scene.agents
    gap = np.linalg.norm(rollout.center[:, :, None, :2] - agents.center[None, : rollout.states.shape[1]], axis=-1)
    g, t, n = np.nonzero((gap < 15.0) & agents.valid[None, : rollout.states.shape[1]])
    assert len(g) > 5000
    got, want = classify_contacts(rollout, index, g, t, n), legacy_scoring.classify_contacts(rollout, index, g, t, n)
    assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
    assert 0.1 < got[0].mean() < 0.9 and (got[1] == 0.5).any()  # both outcomes, and static objects


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("drop_initial", [False, True])
def test_nc_and_ttc_match_numpy(seed, drop_initial):
    rollout, index = _rollout(seed)
    nc, nc_want = no_at_fault_collision(rollout, index, drop_initial), legacy_scoring.no_at_fault_collision(
        rollout, index, drop_initial)
    assert np.array_equal(nc.value, nc_want.value) and np.array_equal(nc.first_step, nc_want.first_step)
    assert (nc.value < 1).any() and (nc.value == 1).any()
    for truncate in (0, 9):
        ttc = time_to_collision(rollout, index, truncate, drop_initial)
        want = legacy_scoring.time_to_collision(rollout, index, truncate, drop_initial)
        assert np.array_equal(ttc.value, want.value) and np.array_equal(ttc.first_step, want.first_step)
        assert (ttc.value < 1).any() and (ttc.value == 1).any()


@pytest.mark.parametrize("seed", SEEDS)
def test_multiple_lanes_matches_numpy(seed):
    rollout, index = _rollout(seed)
    g, t = np.indices(rollout.states.shape[:2]).reshape(2, -1)
    got = rollout.multiple_lanes_at(g, t)
    want = legacy_scoring.multiple_lanes_at(rollout, g, t)
    assert np.array_equal(got, want)
    assert 0 < got.sum() < len(got)
    # Quads made to sit on lane seams and vertices, and far off the map.
    rng = np.random.default_rng(seed)
    vertices = index.scene.map.lanes.polygons.values
    jitter = rng.normal(0.0, 0.5, (4000, 4, 2)) * (rng.random((4000, 1, 1)) < 0.7)
    quads = vertices[rng.integers(0, len(vertices), (4000, 4))] + jitter
    quads[:50] += 1e4
    lanes = index.lanes
    assert np.array_equal(lanes.straddles(quads), _straddles_numpy(lanes, quads))


def _straddles_numpy(lanes, quads: np.ndarray) -> np.ndarray:
    point, lane = lanes.contains(quads.reshape(-1, 2))
    out = np.zeros(len(quads), bool)
    for q in range(len(quads)):
        held = [lane[(point == 4 * q + c)] for c in range(4)]
        touched = set(np.concatenate(held).tolist())
        full = any(all(x in h for h in held) for x in touched)
        out[q] = len(touched) > 1 and not full
    return out


def test_area_tests_run_in_the_compiled_call_and_decide_side_contacts(monkeypatch):
    # NC's lateral and TTC's side contacts are infractions only by the map-area tests. The compiled call asks them itself
    # (once, for all such candidates, when its walk first needs one): no call back into Python. They decide results:
    # with empty lane and intersection indexes some plans score otherwise. The results stay the numpy code's
    # (test_nc_and_ttc_match_numpy).
    import dataclasses

    from simbench.scene.polygon_index import PolygonIndex
    from simbench.scene.record import Ragged

    calls = []
    lanes = EgoRollout.multiple_lanes_at
    monkeypatch.setattr(EgoRollout, "multiple_lanes_at", lambda self, g, t: calls.append(len(g)) or lanes(self, g, t))
    nothing = PolygonIndex.build(Ragged.from_rows([]))
    differ = 0
    for seed in SEEDS:
        rollout, index = _rollout(seed)
        blind = dataclasses.replace(index, lanes=nothing, intersections=nothing)
        for metric in (no_at_fault_collision, lambda r, i: time_to_collision(r, i, 0)):
            got, without = metric(rollout, index), metric(rollout, blind)
            differ += not (np.array_equal(got.value, without.value) and np.array_equal(got.first_step, without.first_step))
    assert calls == []
    assert differ


def test_posed_agents_are_made_once_and_posed_as_the_log_says():
    import fcl

    _, index = _rollout(0)
    agents = index.scene.agents
    n, f = 3, 7
    obj = index.posed_agent(n, f)
    assert index.posed_agent(n, f) is obj and index.posed_agent(n, f + 1) is not obj
    assert np.allclose(obj.getTranslation()[:2], agents.center[f, n])
    c, s = np.cos(agents.heading[f, n]), np.sin(agents.heading[f, n])
    assert np.allclose(obj.getRotation()[:2, :2], [[c, -s], [s, c]])
    # The box is the agent's: a probe just inside its front edge touches, one just outside does not.
    probe = fcl.CollisionObject(fcl.Box(0.01, 0.01, 2.0), fcl.Transform())
    ahead = agents.center[f, n] + np.array([c, s]) * (agents.length[n] / 2.0)
    for offset, touches in ((-0.01, True), (0.02, False)):
        probe.setTranslation(np.array([*(ahead + np.array([c, s]) * offset), 0.0]))
        assert (fcl.collide(obj, probe, fcl.CollisionRequest(), fcl.CollisionResult()) > 0) == touches


@pytest.mark.parametrize("seed", SEEDS)
def test_speculative_sweep_matches_the_walk_with_fcl_at_each_step(seed, monkeypatch):
    # The compiled walk assumes FCL confirms every candidate it reaches and falls back to the walk with FCL deciding
    # each step when it does not. Candidates here are ego boxes placed on agents' boxes (touching) or just beside
    # them (not), in random order within each proposal, with random infractions, penalties and area tests.
    from simbench.metrics import contacts

    _, index = _rollout(seed)
    agents = index.scene.agents
    rng = np.random.default_rng(seed)
    frame_count = min(agents.num_frames, 41)
    fallbacks = []
    walk = contacts._walk
    monkeypatch.setattr(contacts, "_walk", lambda *a: fallbacks.append(1) or walk(*a))
    outcomes = set()
    for trial in range(60):
        g_count = int(rng.integers(1, 5))
        k_count = int(rng.integers(1, 40))
        g = np.sort(rng.integers(0, g_count, k_count))
        n = rng.integers(0, agents.num_agents, k_count)
        frame = rng.integers(0, frame_count, k_count)
        step = frame.copy()
        touching = rng.random(k_count) < (0.97 if trial % 2 else 0.6)
        heading = agents.heading[frame, n]
        along = np.stack([np.cos(heading), np.sin(heading)], axis=1)
        # Beside the agent: its box edge plus the ego's half width plus 0.5 m, to the agent's left.
        left = np.stack([-along[:, 1], along[:, 0]], axis=1)
        shift = np.where(touching, 0.0, agents.width[n] / 2 + index.ego_size[1] / 2 + 0.5)
        ego_xy = np.ascontiguousarray(agents.center[frame, n] + left * shift[:, None])
        infraction = rng.random(k_count) < 0.3
        penalty = np.where(rng.random(agents.num_agents) < 0.3, 0.5, 0.0)[n]  # an agent's own, as NC's
        undecided = ~infraction & (rng.random(k_count) < 0.5)
        answers = rng.random(k_count) < 0.5
        args = (index, g_count, g, step, n, frame, ego_xy, np.cos(heading), np.sin(heading), infraction, penalty, undecided,
                lambda k: answers[k])
        got, want = contacts.sweep_contacts(*args), walk(*args)
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
        outcomes.update(got[0].tolist())
    assert fallbacks and len(fallbacks) < 60  # both paths taken
    assert {0.0, 0.5, 1.0} <= outcomes
