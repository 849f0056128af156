"""v2.2 two-stage aggregation: Gaussian endpoint weights, the uniform fallback, the group formula, perturbed starts."""

from __future__ import annotations

import numpy as np
import pytest

from simbench import perturbed_scene
from simbench.eval.two_stage import PERTURBATIONS, SIGMA2, group_score, weights
from simbench.scene.builder import constant_speed_plan, make_scene, straight_road

STARTS = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 0.3], [-2.0, -0.3]])


def test_a_plan_ending_on_a_start_weighs_that_start_near_one():
    w = weights(np.array([2.0, 0.0]), STARTS)
    assert w[1] == pytest.approx(1.0, abs=1e-6) and w.sum() == pytest.approx(1.0)
    # Between two starts 0.3 m apart the nearer one weighs more, by the Gaussian with sigma^2 = 0.1.
    w = weights(np.array([0.0, 0.1]), STARTS)
    assert w[0] / w[2] == pytest.approx(np.exp(-(0.01 - 0.04) / (2 * SIGMA2)))


def test_far_from_every_start_the_weights_are_uniform():
    w = weights(np.array([50.0, 50.0]), STARTS)
    np.testing.assert_allclose(w, 0.25)


def test_group_score_is_navsims_formula():
    s2_now, s2_prev = np.array([1.0, 0.0, 0.5, 1.0]), np.array([0.0, 1.0, 1.0, 1.0])
    w_now, w_prev = np.array([0.7, 0.1, 0.1, 0.1]), np.array([0.25] * 4)
    expected = 0.5 * (0.9 * (0.7 + 0.05 + 0.1) + 0.6 * 0.75)
    assert group_score(0.9, 0.6, s2_now, w_now, s2_prev, w_prev) == pytest.approx(expected)
    assert group_score(0.0, 0.0, s2_now, w_now, s2_prev, w_prev) == 0.0  # a failed first stage zeroes the group


def test_perturbed_starts_move_the_ego_and_its_past_rigidly():
    scene = make_scene(straight_road(lanes=2), ego_x=10.0, ego_speed=8.0, human=constant_speed_plan(8.0))
    assert len(PERTURBATIONS) == 13
    moved = perturbed_scene(scene, (2.0, 0.3, 0.1, 1.2), 3)
    assert moved.human is None and moved.reference is None and moved.meta.scene_id.endswith("~03")
    np.testing.assert_allclose(moved.ego.pose, [12.0, 0.3, 0.1], atol=1e-12)
    assert moved.ego.velocity[0] == pytest.approx(9.6)
    # The history keeps its shape relative to the ego: the last past state is the new start.
    np.testing.assert_allclose(moved.history.states[-1, :3], moved.ego.pose, atol=1e-9)
    step = np.linalg.norm(np.diff(moved.history.states[:, :2], axis=0), axis=1)
    np.testing.assert_allclose(step, 0.8, atol=1e-9)
