"""Synthesized perturbations for WAM-Flow training: the draws, the recovery label and the perturbed scene."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from policies.wamflow.perturbation import Perturbations, perturbed_copy, recovery_path
from simbench import load_scene
from simbench.geometry import to_world

EXAMPLE = Path(__file__).resolve().parents[1] / "scenarios" / "examples" / "lead_vehicle.json"
T = 0.5 * np.arange(1, 9)
STRAIGHT = np.column_stack([10.0 * T, np.zeros(8)])  # 10 m/s straight on


def test_draws_are_deterministic_and_within_their_bounds():
    config = Perturbations(lateral=0.8, heading=0.1, speed=0.2)
    draws = np.array([config.draw(f"s@{k}", c) for k in range(200) for c in range(2)])
    assert np.array_equal(draws, np.array([config.draw(f"s@{k}", c) for k in range(200) for c in range(2)]))
    assert np.abs(draws[:, 0]).max() <= 0.8 and np.abs(draws[:, 1]).max() <= 0.1
    assert np.abs(draws[:, 2] - 1.0).max() <= 0.2
    assert np.abs(draws[:, 0]).max() > 0.7 and len(np.unique(draws[:, 0])) == len(draws)  # spread, never repeated
    assert Perturbations(seed=1).draw("s@0", 0) != Perturbations(seed=0).draw("s@0", 0)


def test_a_lateral_offset_decays_to_the_human_path_within_the_recovery_time():
    config = Perturbations(recovery=2.0)
    path = recovery_path(STRAIGHT, 0.5, 10.0, 0.8, 0.0, 1.0, config)
    assert np.array_equal(path[:, 0], STRAIGHT[:, 0])
    assert np.all(np.diff(np.abs(path[:4, 1])) < 0) and path[0, 1] == pytest.approx(0.8 * (1 - 3 * 0.0625 + 2 * 0.015625))
    assert np.all(path[T >= 2.0, 1] == 0.0)


def test_a_heading_error_starts_the_recovery_moving_sideways_as_the_car_points():
    config = Perturbations(recovery=3.0)
    path = recovery_path(STRAIGHT, 0.5, 10.0, 0.0, 0.1, 1.0, config)
    assert path[0, 1] > 0.0 and path[0, 1] == pytest.approx(3.0 * 10.0 * np.sin(0.1) * (1 / 6 - 2 / 36 + 1 / 216))
    assert np.all(path[T >= 3.0, 1] == 0.0)


@pytest.mark.parametrize("factor", [1.3, 0.7])
def test_excess_speed_decays_and_leaves_the_ego_ahead_or_behind_by_its_integral(factor):
    config = Perturbations(speed_recovery=2.0)
    path = recovery_path(STRAIGHT, 0.5, 10.0, 0.0, 0.0, factor, config)
    # (c - 1) v0 * T/2 once recovered; the speed over the first 0.5 s is close to c v0
    assert path[T >= 2.0, 0] - STRAIGHT[T >= 2.0, 0] == pytest.approx(np.full(5, (factor - 1) * 10.0 * 1.0))
    assert path[0, 0] / 0.5 == pytest.approx(factor * 10.0, rel=0.03)


def test_a_slowed_standing_start_never_drives_backwards():
    standing = np.column_stack([np.minimum(0.5 * T, 0.4), np.zeros(8)])
    path = recovery_path(standing, 0.5, 0.5, 0.0, 0.0, 0.7, Perturbations())
    assert np.all(path[:, 0] >= 0.0) and np.all(np.diff(path[:, 0]) >= 0.0)


def test_a_perturbed_copy_moves_the_ego_and_its_label_rejoins_the_logged_future_in_the_world():
    scene = load_scene(EXAMPLE)
    config = Perturbations(speed=0.0, recovery=2.0)
    copy = perturbed_copy(scene, 3, config)
    dy, dh, c = config.draw(scene.meta.scene_id, 3)
    assert c == 1.0 and copy.meta.scene_id == f"{scene.meta.scene_id}~p3" and copy.reference is None
    assert copy.ego.pose == pytest.approx(to_world(np.array([0.0, dy, dh]), scene.ego.pose))
    world = to_world(np.column_stack([copy.human.poses[0, :, :2], np.zeros(8)]), copy.ego.pose)[:, :2]
    logged = to_world(scene.human.poses[0], scene.ego.pose)[:, :2]
    assert world[T >= 2.0] == pytest.approx(logged[T >= 2.0], abs=1e-9)
    assert np.hypot(*(world[0] - logged[0])) > 0.1 * abs(dy)


def test_bad_settings_name_the_field():
    with pytest.raises(ValueError, match="Perturbations.speed"):
        Perturbations(speed=1.5)
    with pytest.raises(ValueError, match="Perturbations.recovery"):
        Perturbations(recovery=0.0)
    with pytest.raises(ValueError, match="Perturbations.copies"):
        Perturbations(copies=0)
