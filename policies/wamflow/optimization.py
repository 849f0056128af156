"""One training step of WAM-Flow (either stage) or of its AR twin, and what makes a run a pure function of its settings.

- :class:`Recipe`: the settings that shape the weights, with the stage and learning rate of every step;
- :func:`train_step`: one AdamW step on one batch;
- :func:`make_ema`: the exponential moving average of the weights that a run with ``--ema`` validates and ships;
- :func:`batch_rows` and :func:`step_generator`: every random draw of step s (batch order, t, x_t, the uniform
  source, triplets, dropout) comes from generators seeded by (seed, s) alone, so a resumed run draws exactly
  what the straight run would have, with no RNG state to carry over.

Stages: ``stage1`` (dfm) cross-entropy on x_1 given x_t at t = 0, i.e. x_t uniform over the numeric slice (the
path is uniform there, so it needs no metric yet), plus ``num_weight`` x the triplet-margin loss L_num with the
metric embedding; ``sft`` (dfm) the numeric table frozen (it is the metric: WAM-Flow's ``train_llm_emb: false``),
t ~ U[0, 1 - 0.001) per sample, x_t ~ MetricPath.sample(x_1, t), cross-entropy on x_1 at the 16 answer
positions; ``ar`` teacher-forced next-token cross-entropy, the whole model trained, no path and no L_num.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

from policies.wamflow.data import TrainingSet
from policies.wamflow.embedding import triplet_margin_loss
from policies.wamflow.model import WamFlowModel
from policies.wamflow.path import MetricPath
from policies.wamflow.tokenizer import NUM_CODES

TIME_EPSILON = 1e-3  # t ~ U[0, 1 - TIME_EPSILON) in SFT (WAM-Flow's time_epsilon)
BETAS, WEIGHT_DECAY, GRAD_CLIP, LR_FLOOR = (0.9, 0.95), 0.05, 1.0, 0.1
ORDER, NOISE, TRIPLETS, DROPOUT, INIT = range(5)  # generator streams of a step


@dataclass(frozen=True)
class Recipe:
    """``objective`` "dfm" | "ar"; ``embedding`` "metric" | "plain"; ``stage1_steps`` + ``sft_steps`` steps of
    ``batch_size``; peak ``lr`` after ``warmup`` linear steps, then cosine to LR_FLOOR x lr at the last step."""

    objective: str
    embedding: str
    stage1_steps: int
    sft_steps: int
    batch_size: int
    lr: float
    warmup: int
    num_weight: float
    seed: int

    @property
    def total(self) -> int:
        return self.stage1_steps + self.sft_steps

    def stage(self, step: int) -> str:
        """The stage of (0-based) ``step``: "stage1" | "sft" (dfm), "ar" (all steps of the AR twin)."""
        if self.objective == "ar":
            return "ar"
        return "stage1" if step < self.stage1_steps else "sft"

    def lr_at(self, step: int) -> float:
        return lr_at(step, self.total, self.lr, self.warmup)


def lr_at(step: int, total: int, peak: float, warmup: int) -> float:
    """Learning rate of (0-based) ``step``: linear warm-up over ``warmup`` steps, then cosine from ``peak`` to
    LR_FLOOR * peak at ``total``."""
    if step < warmup:
        return peak * (step + 1) / warmup
    progress = (step - warmup) / max(1, total - warmup)
    return peak * (LR_FLOOR + (1 - LR_FLOOR) * 0.5 * (1 + math.cos(math.pi * min(1.0, progress))))


def make_optimizer(model: WamFlowModel, lr: float) -> torch.optim.AdamW:
    """AdamW (betas 0.9, 0.95) with weight decay 0.05 on matrices (the numeric table too), none on biases, norms and
    scalars. A frozen parameter keeps its moments; AdamW skips it while its grad is None."""
    decay = [p for p in model.parameters() if p.ndim >= 2]
    rest = [p for p in model.parameters() if p.ndim < 2]
    groups = [{"params": decay, "weight_decay": WEIGHT_DECAY}, {"params": rest, "weight_decay": 0.0}]
    return torch.optim.AdamW(groups, lr=lr, betas=BETAS, foreach=False)


def make_ema(model: WamFlowModel, decay: float) -> AveragedModel | None:
    """The weights' exponential moving average, W_ema <- decay * W_ema + (1 - decay) * W after every optimizer step
    (torch's ``AveragedModel``; its first update copies the weights), or None for ``decay`` 0 (no average).

    Flow and diffusion models are usually sampled from such an average (e.g. the EDM and flow_matching image
    recipes): the last iterate of a noisy optimizer is one draw around the minimum, the average sits nearer it.
    """
    if not 0.0 <= decay < 1.0:
        raise ValueError(f"ema decay: expected a number in [0, 1), got {decay!r}")
    if decay == 0.0:
        return None
    return AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(decay), use_buffers=False)


def prepare_model(model: WamFlowModel, recipe: Recipe) -> None:
    """Before the first step: with the plain embedding (dfm), re-draw the numeric table value-blind, N(0, 1/dim) per
    element, as a plain learned embedding starts (the smooth initialisation would already be a metric)."""
    if recipe.embedding == "plain" and recipe.objective == "dfm":
        with torch.no_grad():
            std = 1.0 / math.sqrt(model.numeric.weight.shape[1])
            model.numeric.weight.normal_(0.0, std, generator=step_generator(recipe.seed, 0, INIT))


def freeze_table(model: WamFlowModel) -> None:
    """Freeze the numeric embedding (the metric of the path) for SFT."""
    model.numeric.weight.requires_grad_(False)
    model.numeric.weight.grad = None


def train_step(model: WamFlowModel, optimizer: torch.optim.Optimizer, data: TrainingSet, rows: np.ndarray,
               recipe: Recipe, step: int) -> dict[str, float]:
    """One optimizer step (0-based ``step``) on a batch of ``rows`` (the training rows of ``data``); the losses."""
    stage = recipe.stage(step)
    if stage == "sft" and model.numeric.weight.requires_grad:
        freeze_table(model)
    for group in optimizer.param_groups:
        group["lr"] = recipe.lr_at(step)
    torch.manual_seed(_seed(recipe.seed, step, DROPOUT))
    batch = rows[batch_rows(len(rows), recipe.batch_size, step, recipe.seed)]
    inputs = data.inputs(batch).to_torch()
    x_1 = torch.from_numpy(data.target[batch])
    noise = step_generator(recipe.seed, step, NOISE)
    if stage == "ar":
        x = x_1
    elif stage == "stage1":
        x = torch.randint(0, NUM_CODES, x_1.shape, generator=noise)
    else:
        t = torch.rand(len(x_1), generator=noise) * (1 - TIME_EPSILON)
        x = MetricPath(model.numeric).sample(x_1, t, noise)
    ce = F.cross_entropy(model(inputs, x).flatten(0, 1), x_1.flatten())
    loss, losses = ce, {"ce": float(ce.detach())}
    if stage == "stage1" and recipe.embedding == "metric":
        l_num = triplet_margin_loss(model.numeric, step_generator(recipe.seed, step, TRIPLETS))
        loss = ce + recipe.num_weight * l_num
        losses["l_num"] = float(l_num.detach())
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_([p for p in model.parameters() if p.grad is not None], GRAD_CLIP)
    optimizer.step()
    return losses | {"loss": float(loss.detach())}


def batch_rows(n: int, batch: int, step: int, seed: int) -> np.ndarray:
    """(batch,) indices into n rows for ``step``: consecutive slices of one random permutation per epoch (each epoch's
    from (seed, epoch)), so every row is seen once per epoch and the batch of a step needs no state."""
    position = np.arange(step * batch, (step + 1) * batch, dtype=np.int64)
    epoch = position // n
    out = np.empty(batch, dtype=np.int64)
    for e in np.unique(epoch):
        order = torch.randperm(n, generator=step_generator(seed, int(e), ORDER)).numpy()
        out[epoch == e] = order[position[epoch == e] % n]
    return out


def step_generator(seed: int, step: int, stream: int) -> torch.Generator:
    """A CPU generator for one stream of one step (or epoch), seeded from (seed, step, stream) alone."""
    return torch.Generator().manual_seed(_seed(seed, step, stream))


def _seed(seed: int, step: int, stream: int) -> int:
    words = [w % 2**32 for w in (seed, seed >> 32, step, step >> 32, stream)]
    return int(np.random.SeedSequence(words).generate_state(1, np.uint64)[0])


__all__ = ["Recipe", "batch_rows", "freeze_table", "lr_at", "make_ema", "make_optimizer", "prepare_model", "step_generator",
           "train_step"]
