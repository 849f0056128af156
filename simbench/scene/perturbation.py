"""A scene with its ego moved: NAVSIM v2.2's second-stage starts (:mod:`simbench.eval.two_stage`) and any planner's
training copies (WAM-Flow's synthesized perturbations)."""

from __future__ import annotations

import dataclasses

import numpy as np

from simbench.geometry import to_local, to_world, wrap_angle
from simbench.scene.record import Scene, SceneMeta
from simbench.states import StateIndex as S


def perturbed_scene(scene: Scene, perturbation: tuple[float, float, float, float], index: int) -> Scene:
    """``scene`` with its ego moved by ``perturbation`` (ego frame), without human future or reference."""
    dx, dy, dh, speed_factor = perturbation
    pose = to_world(np.array([dx, dy, dh]), scene.ego.pose)
    pose[2] = wrap_angle(pose[2])
    ego = dataclasses.replace(scene.ego, pose=pose, velocity=scene.ego.velocity * speed_factor)
    history = scene.history
    if len(history.t):  # carry the past rigidly with the start (and scale its speeds) so that HC sees a continuous history
        states = history.states.copy()
        states[:, :3] = to_world(to_local(states[:, :3], scene.ego.pose), pose)
        states[:, S.VELOCITY_X : S.VELOCITY_Y + 1] *= speed_factor
        history = dataclasses.replace(history, states=states)
    meta = SceneMeta(f"{scene.meta.scene_id}~{index:02d}", scene.meta.scenario, scene.meta.seed, scene.meta.t0)
    return dataclasses.replace(scene, meta=meta, ego=ego, history=history, human=None, reference=None)


__all__ = ["perturbed_scene"]
