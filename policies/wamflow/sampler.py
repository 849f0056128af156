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

Decoding the last step (``decode``; not the paper's, which takes the argmax): ``"argmax"`` draws x_1 as every other
step does (the argmax at T = 0); ``"mean"`` outputs, per position, the posterior mean of the code,
round(sum_k p(k) k), where p = softmax(logits / T) (T = 0: softmax(logits)), i.e. the mean numeric value rounded to the
0.01 grid; ``"window"`` the same mean over the codes within ``window`` of the argmax (p renormalised there), which a
multi-modal posterior cannot pull between its modes; ``"smooth"`` (for the policy's answer layout, interleaved
(x, y) pairs 0.5 s apart): the even (x, longitudinal) positions are the precision-weighted least-squares fit of a
cubic through the origin, c1 t + c2 t^2 + c3 t^3, to the window means (weights 1 / (window variance + 1 code^2)):
the MAP among cubic speed profiles under Gaussian approximations of the per-position posteriors, which are broad
along x (the shipped model's top code holds 0.3-2.4 % of the mass there); the odd (y, lateral) positions keep the
argmax (peaked posteriors, and lane-change steps a cubic would blur); ``"cautious"``: as ``"smooth"``, with each x
position's ``quantile``-quantile of its posterior in place of its window mean (the cubic fitted to those, with the same
weights): where an x posterior holds a braking mode beside a cruising one, a low quantile follows the braking one
as soon as it holds that share of the mass, where the window around the argmax would ignore it. These are
deterministic functions of the last posterior and draw nothing (the last step's uniforms are drawn and unused, as at
T = 0), so earlier steps and the random stream are unchanged; the last ``posterior_log_probs`` entry is then log
p(output) under the sampling distribution, which is not the probability of a choice (GRPO needs ``"argmax"`` with
T > 0).

:meth:`EulerSampler.sample_codes` is :meth:`EulerSampler.sample` for a caller that wants the codes only (the
policies): the same codes for the same generators, without the log-probabilities and records (at T = 0 no
logsumexp over the 20,001 codes: the finiteness check reads the argmax's logit, which is NaN or infinite exactly
when the logsumexp would be), and the metric's unit rows read only when a jump step needs them.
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
DECODES = ("argmax", "mean", "window", "smooth", "cautious")  # the last step's output (see the module doc)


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


def _check_request(batch: int, length: int, steps: int, generators: Sequence[torch.Generator], temperature: float,
                   decode: str = "argmax", window: int = 1, quantile: float = 0.3) -> None:
    if decode not in DECODES:
        raise SamplerError(f"decode: expected one of {', '.join(DECODES)}, got {decode!r}")
    if isinstance(quantile, bool) or not isinstance(quantile, (int, float)) or not 0.0 < quantile < 1.0:
        raise SamplerError(f"quantile: expected a number in (0, 1), got {quantile!r}")
    for name, value in (("batch", batch), ("length", length), ("steps", steps), ("window", window)):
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
        decode: str = "argmax",
        window: int = 50,
        table: torch.Tensor | None = None,
        quantile: float = 0.3,
    ) -> SampleResult:
        """Run ``steps`` Euler steps from x_init (default: uniform noise over the slice) and return the result.

        ``decode``, ``window``, ``quantile``: the last step's output (module doc); ``table``: the metric's unit rows
        (default: ``path.embedding.unit()``, read now)."""
        return self._run(posterior, batch, length, steps, generators, temperature, x_init, decode, window, table, True,
                         quantile)

    def sample_codes(
        self,
        posterior: PosteriorFn,
        batch: int,
        length: int,
        steps: int,
        generators: Sequence[torch.Generator],
        temperature: float = 0.0,
        x_init: torch.Tensor | None = None,
        decode: str = "argmax",
        window: int = 50,
        table: torch.Tensor | None = None,
        quantile: float = 0.3,
    ) -> torch.Tensor:
        """``sample(...).codes`` (B, L) int64, bit for bit, without the log-probabilities and records (module doc)."""
        return self._run(posterior, batch, length, steps, generators, temperature, x_init, decode, window, table, False,
                         quantile)

    def _run(self, posterior, batch, length, steps, generators, temperature, x_init, decode, window, table, keep,
             quantile):
        _check_request(batch, length, steps, generators, temperature, decode, window, quantile)
        device = self.path.embedding.weight.device
        x_t = self._initial(x_init, batch, length, generators, device)
        records = []
        for k in range(steps):
            t, t_next = k / steps, (k + 1) / steps
            uniforms = _row_uniforms(generators, (3, length), device)  # (B, 3, L)
            logits = posterior(x_t, t)
            _check_logits(logits, batch, length, t)
            last = k == steps - 1
            if last and decode != "argmax":
                x_1, posterior_log_prob = _decode(logits, temperature, decode, window, t, keep, quantile)
            else:
                x_1, posterior_log_prob = _draw_x_1(logits, temperature, uniforms[:, 0], t, keep)
            if last:
                x_next, step_log_prob = x_1, torch.zeros(batch, length, device=device) if keep else None
            else:
                if table is None:
                    with torch.no_grad():
                        table = self.path.embedding.unit()
                x_next, step_log_prob = euler_step(self.path, x_t, x_1, t, t_next, uniforms[:, 1], uniforms[:, 2], table)
            if keep:
                records.append((x_t, x_1, step_log_prob, posterior_log_prob))
            x_t = x_next
        if not keep:
            return x_t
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


def _draw_x_1(logits: torch.Tensor, temperature: float, uniforms: torch.Tensor, t: float,
              keep: bool = True) -> tuple[torch.Tensor, torch.Tensor | None]:
    """x_1 (B, L) int64 from logits (B, L, K) and its log-probability under the sampling distribution (with grad);
    ``keep`` False: the same x_1 and None (at T = 0 without the logsumexp)."""
    logits = logits.float()  # draws and log-probabilities in float32 even from half-precision models
    if temperature == 0 and not keep:
        x_1 = logits.argmax(dim=-1)
        # argmax picks a NaN or +inf where there is one, and -inf only where every logit is: the logsumexp's cases
        _check_finite(logits.gather(-1, x_1[..., None]), t)
        return x_1, None
    scaled = logits / temperature if temperature > 0 else logits
    log_z = torch.logsumexp(scaled, dim=-1)
    _check_finite(log_z, t)
    if temperature > 0:
        x_1 = categorical(torch.exp(scaled.detach() - log_z.detach()[..., None]), uniforms)
    else:
        x_1 = logits.detach().argmax(dim=-1)
    if not keep:
        return x_1, None
    return x_1, scaled.gather(-1, x_1[..., None]).squeeze(-1) - log_z


def _check_finite(values: torch.Tensor, t: float) -> None:
    if not bool(torch.isfinite(values).all()):
        raise SamplerError(f"posterior at t = {t:g}: the logits contain NaN or +inf, or a position has no finite logit")


def _decode(logits: torch.Tensor, temperature: float, decode: str, window: int, t: float,
            keep: bool, quantile: float = 0.3) -> tuple[torch.Tensor, torch.Tensor | None]:
    """The last step's output (B, L) int64 by ``decode`` (not "argmax"; module doc), and log p(output) (or None)."""
    logits = logits.float()
    scaled = logits / temperature if temperature > 0 else logits
    log_z = torch.logsumexp(scaled, dim=-1)
    _check_finite(log_z, t)
    with torch.no_grad():
        log_p = scaled.detach() - log_z.detach()[..., None]
        k = logits.shape[-1]
        if decode == "mean":
            codes = torch.arange(k, dtype=torch.float64, device=logits.device)
            mean = torch.exp(log_p).double() @ codes  # float64: 20,001 terms up to 20,000
        else:
            mode = scaled.detach().argmax(dim=-1, keepdim=True)  # the argmax decode's code (not log_p's: rounding)
            offsets = torch.arange(-window, window + 1, device=logits.device)
            index = mode + offsets  # (B, L, 2 window + 1)
            inside = (index >= 0) & (index < k)
            index = index.clamp(0, k - 1)
            weight = torch.exp(log_p.gather(-1, index)).double() * inside
            mass = weight.sum(-1)
            mean = (weight * index).sum(-1) / mass
            if decode in ("smooth", "cautious"):
                var = (weight * (index - mean[..., None]) ** 2).sum(-1) / mass
                if decode == "cautious":  # the x (even) positions' quantiles in place of their window means
                    mean = mean.clone()
                    mean[:, 0::2] = _quantile_codes(log_p[:, 0::2].contiguous(), quantile)  # (strided: 4x slower)
                smooth = _smooth(mean, var + 1.0)
                mean = torch.where(torch.arange(mean.shape[-1], device=mean.device) % 2 == 0, smooth,
                                   mode[..., 0].double())  # x smoothed, y the argmax
        out = torch.round(mean).to(torch.int64).clamp_(0, k - 1)
    if not keep:
        return out, None
    return out, scaled.gather(-1, out[..., None]).squeeze(-1) - log_z


def _quantile_codes(log_p: torch.Tensor, quantile: float) -> torch.Tensor:
    """(B, L) float64: the smallest code whose posterior CDF reaches ``quantile``, from log p (B, L, K)."""
    cdf = torch.cumsum(torch.exp(log_p).double(), dim=-1)  # (cumsum's dtype= argument is ~8x slower here)
    target = torch.full(cdf.shape[:-1] + (1,), quantile, dtype=cdf.dtype, device=cdf.device) * cdf[..., -1:]
    return torch.searchsorted(cdf, target).squeeze(-1).clamp_(max=cdf.shape[-1] - 1).double()


def _smooth(mean: torch.Tensor, var: torch.Tensor) -> torch.Tensor:
    """(B, L) float64 per-position means and variances (codes) of interleaved (x, y) pairs at equal time steps ->
    (B, L) the weighted least-squares fit of c1 t + c2 t^2 + c3 t^3 (through the origin: the code of 0.00 at t = 0)
    per coordinate, weights 1 / var: the MAP among cubic trajectories under Gaussian approximations of the posteriors."""
    if mean.shape[-1] % 2 or mean.shape[-1] < 6:
        raise SamplerError(f"decode 'smooth': expected interleaved (x, y) pairs, at least 3, got length {mean.shape[-1]}")
    b, length = mean.shape
    zero = float(NUM_CODES // 2)  # the code of 0.00
    y = (mean - zero).view(b, length // 2, 2).transpose(1, 2)  # (B, 2, K)
    w = (1.0 / var).view(b, length // 2, 2).transpose(1, 2)
    t = torch.arange(1, length // 2 + 1, dtype=torch.float64, device=mean.device)
    basis = torch.stack([t, t ** 2, t ** 3], dim=-1)  # (K, 3)
    lhs = torch.einsum("ki,bck,kj->bcij", basis, w, basis)
    rhs = torch.einsum("ki,bck->bci", basis, w * y)
    coef = torch.linalg.solve(lhs, rhs)  # (B, 2, 3)
    fit = coef @ basis.T  # (B, 2, K)
    return fit.transpose(1, 2).reshape(b, length) + zero
