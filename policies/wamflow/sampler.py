"""The CTMC Euler sampler for the metric-induced path (FUDOKI / WAM-Flow §6; written from the formulas).

Time grid: n steps, h = 1/n, step k at t_k = k h (k = 0..n-1). At every step the posterior gives logits
of p_{1|t}(. | x_t) over the numeric slice and x_1 is drawn from it (temperature 0: the argmax, as the
paper's evaluation; T > 0: softmax(logits / T)). The last step outputs x_1. Before that, per position,
with P = p_{t_k}(. | x_1) and D = d(., x_1):

    w(x) = P(x) [D(x_t) - D(x)]_+            (w(x_t) = 0; mass moves only toward x_1)
    Lambda = sum_x w(x)
    jump with probability 1 - exp(-dbeta_k Lambda), to x' with probability w(x') / Lambda

This is the kinetic-optimal rate u(x) = P(x) beta_dot(t) [D(x_t) - D(x)]_+ integrated over the step with
dbeta_k = beta(t_k + h) - beta(t_k) in place of h beta_dot(t_k): equal to first order, and finite at
t = 0, where beta_dot is infinite (WAM-Flow's solver sets it to 0 there, so its first step never moves).
Hence:

- n = 1 is one network evaluation (NFE): x_1 of the noise;
- n = 2 jumps once toward the x_1 predicted from the noise, with dbeta = beta(0.5) = 3, and returns the
  x_1 predicted at t = 0.5: unlike WAM-Flow's code, it differs from n = 1;
- n = 5 moves at t = 0, 0.2, 0.4, 0.6 and outputs x_1 at t = 0.8.

Randomness: every draw of row b comes from ``generators[b]`` as uniforms (inverse-CDF categorical draws,
never torch.multinomial): the initial noise (L uniforms, when no x_init is given), then 3 L per step (x_1,
jump, target), whatever the temperature; so a row's result does not depend on the rest of the batch.

Log-probabilities (for GRPO): ``step_log_probs[b, k, i]`` is the log-probability of the step's transition
given the drawn x_1: -dbeta Lambda for a stay, log(1 - exp(-dbeta Lambda)) + log(w(x') / Lambda) for a jump
to x', 0 on the last step. ``posterior_log_probs[b, k, i]`` is log p_{1|t}(x_1 | x_t) under the sampling
distribution (softmax(logits / T); softmax(logits) at T = 0); it keeps the posterior's autograd graph. The
sum of both over steps and positions is the exact log-likelihood of the sampler's choices. The path
quantities use the embedding as a fixed metric (no gradient).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch

from .path import MetricPath, categorical
from .schedule import beta
from .tokenizer import NUM_CODES

PosteriorFn = Callable[[torch.Tensor, float], torch.Tensor]  # (x_t (B, L) int64, t) -> logits (B, L, NUM_CODES)


class SamplerError(ValueError):
    """Bad input to the sampler, or a posterior that returned the wrong thing: names it and what was expected."""


@dataclass(frozen=True)
class SampleResult:
    """One sampler run over B rows of L numeric positions with n steps.

    codes: (B, L) int64, x at the end (the last step's x_1).
    step_log_probs: (B, n, L) float32, log-probability of each step's transition given that step's x_1.
    posterior_log_probs: (B, n, L) float32, log p_{1|t}(x_1 drawn | x_t) at each step (carries the posterior's grad).
    x_t: (B, n, L) int64, the state the posterior saw at each step (x_t[:, 0] is the initial noise).
    x_1: (B, n, L) int64, the x_1 drawn at each step.
    """

    codes: torch.Tensor
    step_log_probs: torch.Tensor
    posterior_log_probs: torch.Tensor
    x_t: torch.Tensor
    x_1: torch.Tensor

    def log_likelihood(self) -> torch.Tensor:
        """(B,): the log-probability of every choice the sampler made for each row (steps and positions summed)."""
        return (self.step_log_probs + self.posterior_log_probs).sum(dim=(1, 2))


def euler_step(
    path: MetricPath,
    x_t: torch.Tensor,
    x_1: torch.Tensor,
    t: float,
    t_next: float,
    jump_uniforms: torch.Tensor,
    target_uniforms: torch.Tensor,
    table: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """One Euler step from t to t_next < 1 toward x_1: (x_next (B, L) int64, log-probability (B, L) float32).

    x_t, x_1 (B, L) int64; jump_uniforms, target_uniforms (B, L) in [0, 1); ``table``: the metric's unit
    rows (default: read from the path now). Runs without autograd; three (B, L, NUM_CODES) tensors at most.
    """
    with torch.no_grad():
        d = path.distances(x_1, table)  # D(x) = d(x, x_1), (B, L, K)
        d_now = d.gather(-1, x_t[..., None])  # D(x_t)
        # P(x) = exp(-beta D(x)) / Z. Unnormalised is safe: D(x_1) ~ 0, so the largest term is ~1 and Z >= ~1.
        w = d.mul(-beta(t)).exp_()
        z = w.sum(dim=-1)
        w.mul_(torch.sub(d_now, d, out=d).clamp_(min=0))  # Z P(x) [D(x_t) - D(x)]_+
        del d
        w.scatter_(-1, x_t[..., None], 0.0)
        lam = w.sum(dim=-1) / z  # Lambda = sum_x P(x) [D(x_t) - D(x)]_+
        rate = (beta(t_next) - beta(t)) * lam
        p_jump = -torch.expm1(-rate)
        jump = jump_uniforms < p_jump
        target = categorical(w, target_uniforms)
        w_target = w.gather(-1, target[..., None]).squeeze(-1) / z
        log_jump = torch.log(p_jump) + torch.log(w_target) - torch.log(lam)
        return torch.where(jump, target, x_t), torch.where(jump, log_jump, -rate)


def _check_request(batch: int, length: int, steps: int, generators: Sequence[torch.Generator], temperature: float) -> None:
    for name, value in (("batch", batch), ("length", length), ("steps", steps)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise SamplerError(f"{name}: expected a positive int, got {value!r}")
    if len(generators) != batch or not all(isinstance(g, torch.Generator) for g in generators):
        raise SamplerError(f"generators: expected {batch} torch.Generator (one per row), got {len(generators)} items")
    if not (isinstance(temperature, (int, float)) and math.isfinite(temperature) and temperature >= 0):
        raise SamplerError(f"temperature: expected a finite number >= 0 (0 = greedy), got {temperature!r}")


def _check_logits(logits: torch.Tensor, batch: int, length: int, t: float) -> None:
    if not isinstance(logits, torch.Tensor) or tuple(logits.shape) != (batch, length, NUM_CODES):
        shape = tuple(logits.shape) if isinstance(logits, torch.Tensor) else type(logits).__name__
        raise SamplerError(f"posterior at t = {t:g}: expected logits of shape {(batch, length, NUM_CODES)}, got {shape}")
    if not logits.is_floating_point():
        raise SamplerError(f"posterior at t = {t:g}: expected floating-point logits, got {logits.dtype}")


class EulerSampler:
    """Samples numeric codes by running the CTMC of ``path`` with a posterior p_{1|t} (see the module doc)."""

    def __init__(self, path: MetricPath):
        self.path = path

    def sample(
        self,
        posterior: PosteriorFn,
        batch: int,
        length: int,
        steps: int,
        generators: Sequence[torch.Generator],
        temperature: float = 0.0,
        x_init: torch.Tensor | None = None,
    ) -> SampleResult:
        """Run ``steps`` Euler steps from x_init (default: uniform noise over the slice) and return the result."""
        _check_request(batch, length, steps, generators, temperature)
        device = self.path.embedding.weight.device
        x_t = self._initial(x_init, batch, length, generators, device)
        with torch.no_grad():
            table = self.path.embedding.unit()
        records = []
        for k in range(steps):
            t, t_next = k / steps, (k + 1) / steps
            uniforms = _row_uniforms(generators, (3, length), device)  # (B, 3, L)
            logits = posterior(x_t, t)
            _check_logits(logits, batch, length, t)
            x_1, posterior_log_prob = _draw_x_1(logits, temperature, uniforms[:, 0], t)
            if k == steps - 1:
                x_next, step_log_prob = x_1, torch.zeros(batch, length, device=device)
            else:
                x_next, step_log_prob = euler_step(self.path, x_t, x_1, t, t_next, uniforms[:, 1], uniforms[:, 2], table)
            records.append((x_t, x_1, step_log_prob, posterior_log_prob))
            x_t = x_next
        states, drawn, step_lp, post_lp = (torch.stack(column, dim=1) for column in zip(*records))
        return SampleResult(codes=x_t, step_log_probs=step_lp, posterior_log_probs=post_lp, x_t=states, x_1=drawn)

    @staticmethod
    def _initial(x_init, batch: int, length: int, generators, device) -> torch.Tensor:
        if x_init is None:
            uniforms = _row_uniforms(generators, (length,), device)
            return (uniforms * NUM_CODES).floor().to(torch.int64).clamp_(max=NUM_CODES - 1)
        if not isinstance(x_init, torch.Tensor) or x_init.dtype != torch.int64 or tuple(x_init.shape) != (batch, length):
            got = f"{tuple(x_init.shape)} {x_init.dtype}" if isinstance(x_init, torch.Tensor) else type(x_init).__name__
            raise SamplerError(f"x_init: expected ({batch}, {length}) int64 numeric codes, got {got}")
        if bool(((x_init < 0) | (x_init >= NUM_CODES)).any()):
            lo, hi = int(x_init.min()), int(x_init.max())
            raise SamplerError(f"x_init: expected codes in [0, {NUM_CODES}), got values in [{lo}, {hi}]")
        return x_init.to(device)


def _row_uniforms(generators: Sequence[torch.Generator], shape: tuple[int, ...], device) -> torch.Tensor:
    """(B, *shape) float32 uniforms in [0, 1), row b drawn from generators[b] alone."""
    rows = [torch.rand(shape, generator=g, device=g.device) for g in generators]
    return torch.stack([row.to(device) for row in rows])


def _draw_x_1(logits: torch.Tensor, temperature: float, uniforms: torch.Tensor, t: float) -> tuple[torch.Tensor, torch.Tensor]:
    """x_1 (B, L) int64 from logits (B, L, K) and its log-probability under the sampling distribution (with grad)."""
    logits = logits.float()  # draws and log-probabilities in float32 even from half-precision models
    scaled = logits / temperature if temperature > 0 else logits
    log_z = torch.logsumexp(scaled, dim=-1)
    if not bool(torch.isfinite(log_z).all()):
        raise SamplerError(f"posterior at t = {t:g}: the logits contain NaN or +inf, or a position has no finite logit")
    if temperature > 0:
        x_1 = categorical(torch.exp(scaled.detach() - log_z.detach()[..., None]), uniforms)
    else:
        x_1 = logits.detach().argmax(dim=-1)
    return x_1, scaled.gather(-1, x_1[..., None]).squeeze(-1) - log_z
