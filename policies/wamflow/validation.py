"""Open-loop validation during training: plan M held-out scenes with the model itself and score the plans.

Plans come from the model directly (not through the policy registry): the Euler sampler with ``steps`` steps at
temperature 0 (greedy x_1, the paper's evaluation) for ``dfm``, KV-cached greedy decoding for ``ar``; codes ->
poses by ``features.poses_from_codes``. Each plan is scored alone with ``simbench.score_trajectories(scene,
Trajectory(poses[None], 0.5), "navsim-v1.1")`` (PDMS), and compared with the human future: L2 is the mean
distance [m] over the 8 poses. Each scene's generator is seeded from (seed, scene id), the same at every
validation, so the curve follows the model, not the noise.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np
import torch

from policies.wamflow.data import TrainingSet
from policies.wamflow.features import INTERVAL, ModelInputs, poses_from_codes
from policies.wamflow.model import WamFlowModel
from policies.wamflow.path import MetricPath
from policies.wamflow.sampler import EulerSampler
from simbench import SceneCache, SceneIndex, Trajectory, score_trajectories

PRESET = "navsim-v1.1"
CHUNK = 32  # scenes per forward pass (bounds the (B, 16, NUM_CODES) tensors)


@dataclass(frozen=True)
class Validator:
    """M held-out scenes: their model inputs, scoring indexes, human futures (M, 8, 2) and per-scene seeds."""

    scene_ids: list[str]
    inputs: ModelInputs
    scenes: list[SceneIndex]
    human: np.ndarray
    seeds: list[int]
    steps: int

    def __len__(self) -> int:
        return len(self.scene_ids)

    @staticmethod
    def build(cache: SceneCache, data: TrainingSet, rows: np.ndarray, count: int, steps: int, seed: int) -> Validator | None:
        """``count`` of the held-out ``rows`` (evenly spaced in scene-id order), or None when there are none."""
        if count == 0 or len(rows) == 0:
            return None
        pick = np.unique(np.linspace(0, len(rows) - 1, min(count, len(rows))).round().astype(np.int64))
        chosen = np.asarray(rows)[pick]
        ids = [str(s) for s in data.scene_ids[chosen]]
        scenes = [cache.load(s) for s in ids]
        human = np.stack([s.human.poses[0, :, :2] for s in scenes])
        seeds = [int(hashlib.sha256(f"{seed}:{s}".encode()).hexdigest()[:16], 16) for s in ids]
        return Validator(ids, data.inputs(chosen), [SceneIndex.build(s) for s in scenes], human, seeds, steps)

    def plan(self, model: WamFlowModel) -> np.ndarray:
        """(M, 8, 3) rear-axle poses, ego frame, planned by ``model`` (left in the train/eval mode it had)."""
        was_training = model.training
        model.eval()
        try:
            with torch.no_grad():
                codes = [self._codes(model, k) for k in range(0, len(self), CHUNK)]
        finally:
            model.train(was_training)
        return poses_from_codes(torch.cat(codes))

    def evaluate(self, model: WamFlowModel) -> tuple[float, float]:
        """(mean PDMS, mean L2 [m] to the human future) of ``model``'s plans."""
        poses = self.plan(model)
        pdms = [float(score_trajectories(s, Trajectory(p[None], INTERVAL), PRESET).score[0]) for s, p in zip(self.scenes, poses)]
        l2 = np.linalg.norm(poses[:, :, :2] - self.human, axis=-1).mean()
        return float(np.mean(pdms)), float(l2)

    def _codes(self, model: WamFlowModel, start: int) -> torch.Tensor:
        rows = np.arange(start, min(start + CHUNK, len(self)))
        inputs = self.inputs.take(rows).to_torch()
        generators = [torch.Generator().manual_seed(self.seeds[r]) for r in rows]
        if model.config.objective == "ar":
            return model.generate(inputs, generators, temperature=0.0)
        sampler = EulerSampler(MetricPath(model.numeric))
        result = sampler.sample(lambda x_t, t: model(inputs, x_t), len(rows), model.config.answer_length, self.steps,
                                generators, temperature=0.0)
        return result.codes


__all__ = ["PRESET", "Validator"]
