"""WAM-Flow's math core: tokenizer, beta schedule, embedding metric and triplet loss, Gibbs path, Euler sampler."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from hypothesis import given, settings
from hypothesis import strategies as st

from policies.wamflow.embedding import NumericEmbedding, metric_distance, sample_triplets, triplet_margin_loss
from policies.wamflow.path import MetricPath, categorical
from policies.wamflow.sampler import EulerSampler, SamplerError, euler_step
from policies.wamflow.schedule import beta, beta_dot, beta_increment
from policies.wamflow.tokenizer import (
    NUM_CODES,
    NUM_MAX,
    NUM_MIN,
    NUM_STEP,
    VOCAB_SIZE,
    Special,
    TokenizerError,
    command_token,
    decode,
    encode,
)


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """Small tensors: one thread is faster than two fighting over a shared machine."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def embedding():
    return NumericEmbedding(16, torch.Generator().manual_seed(0))


def gens(*seeds):
    return [torch.Generator().manual_seed(s) for s in seeds]


# ---------------------------------------------------------------- tokenizer


def test_every_code_decodes_to_its_value_and_back():
    codes = np.arange(NUM_CODES)
    values = decode(codes)
    np.testing.assert_allclose(values, NUM_MIN + codes * NUM_STEP, rtol=0, atol=1e-10)
    assert values[0] == -100.0 and values[10000] == 0.0 and values[-1] == 100.0
    assert [f"{v:.2f}" for v in values[[0, 9999, 10001, 20000]]] == ["-100.00", "-0.01", "0.01", "100.00"]
    np.testing.assert_array_equal(encode(values).codes, codes)
    np.testing.assert_array_equal(encode(torch.from_numpy(values)).codes.numpy(), codes)
    np.testing.assert_array_equal(encode(decode(torch.from_numpy(codes))).codes.numpy(), codes)  # via float32


@settings(max_examples=150, deadline=None)
@given(st.integers(0, NUM_CODES - 1))
def test_a_code_round_trips(code):
    value = decode(np.array(code))
    assert abs(value - (NUM_MIN + code * NUM_STEP)) < 1e-10
    assert encode(value).codes == code


@settings(max_examples=150, deadline=None)
@given(st.floats(NUM_MIN, NUM_MAX, allow_nan=False))
def test_a_value_encodes_to_the_nearest_code(value):
    encoded = encode(np.array([value]))
    assert encoded.clipped == 0
    code = int(encoded.codes[0])
    error = abs(decode(np.array(code)) - value)
    assert error <= NUM_STEP / 2 + 1e-9
    for other in (code - 1, code + 1):
        if 0 <= other < NUM_CODES:
            assert abs(decode(np.array(other)) - value) >= error - 1e-12
    assert int(encode(torch.tensor([value], dtype=torch.float64)).codes[0]) == code
    assert int(encode(np.array([-value])).codes[0]) == NUM_CODES - 1 - code  # ties away from zero: mirror image


def test_out_of_range_values_are_clipped_and_counted():
    encoded = encode(np.array([[-150.0, 100.5], [3.0, 100.0]]))
    np.testing.assert_array_equal(encoded.codes, [[0, NUM_CODES - 1], [10300, NUM_CODES - 1]])
    assert encoded.clipped == 2
    on_torch = encode(torch.tensor([-1e6, 0.0, 1e6]))
    assert on_torch.codes.tolist() == [0, 10000, NUM_CODES - 1] and on_torch.clipped == 2
    assert on_torch.codes.dtype == torch.int64 and encode(np.array([0.0])).codes.dtype == np.int64


@pytest.mark.parametrize("bad, label", [(np.nan, "NaN"), (np.inf, "+inf"), (-np.inf, "-inf")])
def test_non_finite_values_are_named(bad, label):
    with pytest.raises(TokenizerError, match=rf"ego velocity: expected finite numbers, got {re_escape(label)} at index \(1,\)"):
        encode(np.array([1.0, bad]), name="ego velocity")
    with pytest.raises(TokenizerError, match=re_escape(label)):
        encode(torch.tensor([bad]))


def re_escape(text):
    import re

    return re.escape(text)


def test_decode_refuses_codes_outside_the_numeric_slice():
    with pytest.raises(TokenizerError, match=rf"got {NUM_CODES} at index \(1,\)"):
        decode(np.array([0, NUM_CODES]))
    with pytest.raises(TokenizerError, match="got -1"):
        decode(torch.tensor([-1]))
    with pytest.raises(TokenizerError, match="integer codes"):
        decode(torch.tensor([1.0]))
    assert decode(torch.tensor([10001])).dtype == torch.float32


def test_special_tokens_follow_the_slice_and_commands_map():
    assert min(Special) == NUM_CODES and VOCAB_SIZE == NUM_CODES + len(Special) == len({*Special, *range(NUM_CODES)})
    assert [command_token(c) for c in (0, 1, 2)] == [Special.CMD_LEFT, Special.CMD_STRAIGHT, Special.CMD_RIGHT]
    for bad in (3, -1, 1.0, True):
        with pytest.raises(TokenizerError, match="command"):
            command_token(bad)


# ---------------------------------------------------------------- schedule

TABLE = [(0.2, 0.862, 4.85), (0.4, 2.08, 7.81), (0.5, 3.0, 10.8), (0.6, 4.32, 16.2), (0.8, 10.45, 58.8)]


@pytest.mark.parametrize("t, b, b_dot", TABLE)
def test_beta_matches_the_reference_table(t, b, b_dot):
    assert beta(t) == pytest.approx(3.0 * (t / (1 - t)) ** 0.9, rel=1e-12)
    assert beta(t) == pytest.approx(b, abs=0.006)
    assert beta_dot(t) == pytest.approx(b_dot, abs=0.06)
    h = 1e-6
    assert beta_dot(t) == pytest.approx((beta(t + h) - beta(t - h)) / (2 * h), rel=1e-6)


def test_beta_on_arrays_and_tensors_and_its_ends():
    t = np.array([0.0, 0.2, 0.5, 1.0])
    np.testing.assert_allclose(beta(t)[:3], [0.0, 0.86152, 3.0], atol=1e-5)
    assert beta(t)[3] == np.inf and beta_dot(t)[0] == np.inf and beta_dot(t)[3] == np.inf
    on_torch = beta(torch.tensor(t, dtype=torch.float32))
    assert isinstance(on_torch, torch.Tensor) and on_torch.dtype == torch.float32
    np.testing.assert_allclose(on_torch.numpy(), beta(t), rtol=1e-6)
    np.testing.assert_allclose(beta_dot(torch.tensor(t[1:3])).numpy(), beta_dot(t[1:3]), rtol=1e-12)
    assert isinstance(beta(0.3), float) and beta_increment(0.0, 0.5) == pytest.approx(3.0)
    assert beta_increment(0.2, 0.4) == pytest.approx(beta(0.4) - beta(0.2))
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(ValueError, match="t: expected times in"):
            beta(bad)
    with pytest.raises(ValueError, match="t1 >= t0"):
        beta_increment(0.5, 0.4)


# ---------------------------------------------------------------- embedding


def test_metric_distance_is_the_fourth_power_of_the_unit_l2_distance():
    g = torch.Generator().manual_seed(1)
    table = F.normalize(torch.randn(50, 6, generator=g), dim=-1)
    query = F.normalize(torch.randn(2, 3, 6, generator=g), dim=-1)
    brute = ((query[..., None, :] - table) ** 2).sum(-1) ** 2
    torch.testing.assert_close(metric_distance(query, table), brute, atol=1e-5, rtol=1e-5)
    leaf = query.clone().requires_grad_()
    with_grad = metric_distance(leaf, table)
    torch.testing.assert_close(with_grad.detach(), metric_distance(query, table))
    with_grad.sum().backward()
    assert torch.isfinite(leaf.grad).all() and leaf.grad.abs().sum() > 0


def test_the_embedding_is_seeded_and_its_untrained_metric_nearly_monotone(embedding):
    again = NumericEmbedding(16, torch.Generator().manual_seed(0))
    assert torch.equal(again.weight, embedding.weight)
    assert not torch.equal(NumericEmbedding(16, torch.Generator().manual_seed(1)).weight, embedding.weight)
    unit = embedding.unit().detach()
    torch.testing.assert_close(unit.norm(dim=-1), torch.ones(NUM_CODES))
    assert embedding(torch.tensor([[3, 4]])).shape == (1, 2, 16)
    anchor, near, far, valid = sample_triplets(torch.Generator().manual_seed(2), 4000)
    d_near, d_far = (unit[anchor] - unit[near]).norm(dim=-1), (unit[anchor] - unit[far]).norm(dim=-1)
    assert ((d_near < d_far) & valid).sum() / valid.sum() > 0.85  # random rows would give 0.5
    d = (unit - unit[10000]).norm(dim=-1)  # from 0.00 outward, every metre
    assert (d[10100::100].diff() > 0).all() and (d[:9901].flip(0)[::100].diff() > 0).all()


def test_triplets_have_a_nearer_and_a_farther_value_at_every_scale():
    anchor, near, far, valid = sample_triplets(torch.Generator().manual_seed(3), 20000)
    assert ((near - anchor).abs()[valid] < (far - anchor).abs()[valid]).all() and valid.float().mean() > 0.8
    gap = (near - anchor).abs()
    assert (gap == 1).any() and (gap > 5000).any()  # local (0.01) and far (> 50) neighbours
    hard = ((far - anchor).abs() - gap)[valid] <= gap[valid] // 10  # far only 10 % farther than near
    assert hard.float().mean() > 0.1
    a, n, f, v = sample_triplets(torch.Generator().manual_seed(3), 500, span=(9000, 9100))
    assert a.min() >= 9000 and max(n.max(), f.max()) < 9100
    with pytest.raises(ValueError, match="span"):
        sample_triplets(torch.Generator(), 10, span=(5, 5))


def test_triplet_training_makes_the_metric_monotone():
    """From random rows (no monotone init to lean on), 200 Adam steps on the codes of -1.00..1.00."""
    embedding = NumericEmbedding(8, noise=0.0)
    with torch.no_grad():
        embedding.weight.copy_(torch.randn(embedding.weight.shape, generator=torch.Generator().manual_seed(1)))
    span = (9900, 10101)
    optimizer = torch.optim.Adam(embedding.parameters(), lr=0.1)
    generator = torch.Generator().manual_seed(3)
    losses = []
    for _ in range(200):
        loss = triplet_margin_loss(embedding, generator, num_anchors=512, span=span)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(float(loss.detach()))
    assert np.mean(losses[-20:]) < 0.3 * np.mean(losses[:20])
    unit = embedding.unit().detach()
    offsets = torch.tensor([1, 4, 16, 64])
    monotone = []
    for anchor in range(9964, 10037, 4):  # ladders inside the span
        for sign in (1, -1):
            d = (unit[anchor + sign * offsets] - unit[anchor]).norm(dim=-1)
            monotone.append(bool((d.diff() > 0).all()))
    assert np.mean(monotone) > 0.9


# ---------------------------------------------------------------- path


def test_the_path_is_uniform_at_t0_and_a_delta_at_t1(embedding):
    path = MetricPath(embedding)
    x_1 = torch.tensor([[0, 10000, 20000], [123, 4567, 17000]])
    p0 = path.probs(x_1, torch.zeros(2))
    assert p0.shape == (2, 3, NUM_CODES)
    torch.testing.assert_close(p0, torch.full_like(p0, 1.0 / NUM_CODES), atol=1e-12, rtol=1e-6)
    p1 = path.probs(x_1, torch.ones(2))
    assert torch.equal(p1, F.one_hot(x_1, NUM_CODES).float())
    assert torch.equal(path.sample(x_1, torch.ones(2), torch.Generator().manual_seed(0)), x_1)


def test_the_path_is_the_gibbs_softmax(embedding):
    path = MetricPath(embedding)
    x_1, t = torch.tensor([[50, 10000]]), torch.tensor([0.7])
    unit = embedding.unit().detach().double()
    d = ((unit[x_1][..., None, :] - unit) ** 2).sum(-1) ** 2
    expected = torch.softmax(-beta(0.7) * d, dim=-1)
    torch.testing.assert_close(path.probs(x_1, t).double(), expected, atol=1e-7, rtol=1e-4)


def test_the_path_concentrates_on_x1_as_t_goes_to_1(embedding):
    x_1 = torch.tensor([[0, 9000, 10000, 10350, 20000]])
    times = [0.0, 0.3, 0.6, 0.9, 0.99, 0.999, 1 - 1e-5, 1 - 1e-7, 1 - 1e-9]
    path = MetricPath(embedding)
    with torch.no_grad():
        mass = torch.stack([path.probs(x_1, torch.tensor([t])).gather(-1, x_1[..., None])[0, :, 0] for t in times])
    assert (mass.diff(dim=0) > 0).all()
    assert (mass[-1] > 0.9).all()
    # a metric with no close neighbours puts almost all mass on x_1 well before t = 1
    spread = NumericEmbedding(16, noise=0.0)
    with torch.no_grad():
        spread.weight.copy_(torch.randn(spread.weight.shape, generator=torch.Generator().manual_seed(4)))
    assert (MetricPath(spread).probs(x_1, torch.tensor([0.99])).gather(-1, x_1[..., None]) > 0.99).all()


def test_the_path_names_bad_input(embedding):
    path = MetricPath(embedding)
    with pytest.raises(ValueError, match=r"x_1: expected codes in \[0, 20001\), got values in \[0, 20001\]"):
        path.probs(torch.tensor([[0, NUM_CODES]]), torch.zeros(1))
    with pytest.raises(ValueError, match=r"x_1: expected \(B, L\) int64"):
        path.distances(torch.tensor([0, 1]))
    with pytest.raises(ValueError, match=r"t: expected one time per row, shape \(2,\)"):
        path.probs(torch.zeros(2, 3, dtype=torch.int64), torch.zeros(3))


def test_path_samples_follow_the_path(embedding):
    x_1 = torch.full((1, 1000), 10000)
    x_0 = MetricPath(embedding).sample(x_1, torch.zeros(1), torch.Generator().manual_seed(5))
    counts = torch.bincount(x_0[0] * 5 // NUM_CODES, minlength=5).double()  # five equal bins, 200 expected each
    assert ((counts - 200).abs() < 4 * math.sqrt(200 * 0.8)).all()
    x_t = MetricPath(embedding).sample(x_1, torch.tensor([0.95]), torch.Generator().manual_seed(5))
    assert (decode(x_t) - 0.0).abs().median() < (decode(x_0) - 0.0).abs().median() / 10


def test_categorical_never_draws_a_zero_weight():
    weights = torch.tensor([[0.0, 1.0, 0.0, 3.0, 0.0]]).expand(6, 5)
    u = torch.tensor([0.0, 0.2499, 0.25, 0.9, 1 - 1e-7, 0.9999999])
    assert categorical(weights, u).tolist() == [1, 1, 3, 3, 3, 3]
    draws = categorical(torch.tensor([1.0, 3.0]).expand(4000, 2), torch.rand(4000, generator=torch.Generator().manual_seed(0)))
    assert abs(draws.double().mean() - 0.75) < 4 * math.sqrt(0.75 * 0.25 / 4000)


# ---------------------------------------------------------------- sampler


def oracle(x_1):
    logits = torch.full((*x_1.shape, NUM_CODES), -math.inf)
    logits.scatter_(-1, x_1[..., None], 0.0)
    return lambda x_t, t: logits.expand(x_t.shape[0], -1, -1)


@pytest.mark.parametrize("temperature", [0.0, 1.0])
def test_an_oracle_posterior_gives_x1_for_every_step_count(embedding, temperature):
    x_1 = torch.tensor([[0, 10000, 20000, 10250], [9000, 9001, 15000, 3]])
    distances = MetricPath(embedding).distances(x_1).detach()
    for steps in range(1, 11):
        result = EulerSampler(MetricPath(embedding)).sample(oracle(x_1), 2, 4, steps, gens(1, 2), temperature)
        assert torch.equal(result.codes, x_1)
        assert result.x_t.shape == result.x_1.shape == result.step_log_probs.shape == (2, steps, 4)
        assert torch.equal(result.x_1, x_1[:, None].expand(-1, steps, -1))
        # mass only moves toward x_1: d(x_t, x_1) never rises along the run
        along = distances.gather(-1, result.x_t.permute(0, 2, 1))
        assert (along.diff(dim=-1) <= 0).all()
        assert (result.posterior_log_probs == 0).all()
        assert torch.isfinite(result.step_log_probs).all() and (result.step_log_probs <= 0).all()


def test_two_steps_move_at_t0_unlike_one():
    """beta(0.5) - beta(0) = 3 drives a jump at t = 0 (WAM-Flow's beta_dot(0) = 0 would not)."""
    embedding = NumericEmbedding(16, torch.Generator().manual_seed(0))
    x_1 = torch.full((1, 64), 10000)
    x_init = torch.full((1, 64), 19000)
    result = EulerSampler(MetricPath(embedding)).sample(oracle(x_1), 1, 64, 2, gens(0), x_init=x_init)
    moved = result.x_t[0, 1] != 19000
    assert moved.float().mean() > 0.5
    assert (result.step_log_probs[0, 0][~moved] < 0).all()  # a stay has probability exp(-dbeta * Lambda) < 1


@pytest.mark.parametrize("steps", [1, 2])
def test_a_two_mode_posterior_is_sampled_in_proportion(embedding, steps):
    """softmax(logits / T) = (0.3, 0.7) with T = 0.5, so a temperature applied wrongly (or not at all) fails."""
    a, b, n = 9000, 11000, 800
    logits = torch.full((NUM_CODES,), -math.inf)
    logits[a], logits[b] = 0.5 * math.log(0.3), 0.5 * math.log(0.7)
    posterior = lambda x_t, t: logits.expand(*x_t.shape, -1)  # noqa: E731
    result = EulerSampler(MetricPath(embedding)).sample(posterior, n, 1, steps, gens(*range(n)), temperature=0.5)
    codes = result.codes[:, 0]
    assert set(codes.tolist()) <= {a, b}
    share = (codes == a).double().mean().item()
    assert abs(share - 0.3) < 4 * math.sqrt(0.3 * 0.7 / n)  # 4 standard errors of a binomial share (0.065)
    log_p = result.posterior_log_probs[:, -1, 0]
    torch.testing.assert_close(log_p, torch.where(codes == a, math.log(0.3), math.log(0.7)).float())


def random_posterior(length, seed=0):
    weights = torch.randn(length, NUM_CODES, generator=torch.Generator().manual_seed(seed)) * 3
    return lambda x_t, t: weights[None] + 0.5 * torch.cos(x_t[..., None].float() * 1e-3 + t)


def test_the_same_generators_give_the_same_result_and_rows_do_not_depend_on_the_batch(embedding):
    sampler = EulerSampler(MetricPath(embedding))
    posterior = random_posterior(5)
    first = sampler.sample(posterior, 3, 5, 4, gens(7, 8, 9), temperature=1.0)
    second = sampler.sample(posterior, 3, 5, 4, gens(7, 8, 9), temperature=1.0)
    for name in ("codes", "x_t", "x_1", "step_log_probs", "posterior_log_probs"):
        assert torch.equal(getattr(first, name), getattr(second, name)), name
    assert not torch.equal(sampler.sample(posterior, 3, 5, 4, gens(1, 2, 3), temperature=1.0).x_t, first.x_t)
    for row, seed in enumerate((7, 8, 9)):
        alone = sampler.sample(posterior, 1, 5, 4, gens(seed), temperature=1.0)
        assert torch.equal(alone.codes[0], first.codes[row]) and torch.equal(alone.x_t[0], first.x_t[row])
        torch.testing.assert_close(alone.step_log_probs[0], first.step_log_probs[row])
    assert torch.isfinite(first.step_log_probs).all() and (first.step_log_probs <= 0).all()
    assert (first.posterior_log_probs <= 0).all() and (first.step_log_probs[:, -1] == 0).all()
    assert (first.step_log_probs[:, :-1] < 0).any()


def test_an_euler_step_has_the_kinetic_optimal_law(embedding):
    """Against a float64 rewrite of the formulas: jump probability 1 - exp(-dbeta Lambda), targets in proportion to w."""
    path = MetricPath(embedding)
    n = 1000
    x_t, x_1 = torch.full((n, 1), 12000), torch.full((n, 1), 10000)
    u = torch.rand(2, n, 1, generator=torch.Generator().manual_seed(11))
    x_next, log_prob = euler_step(path, x_t, x_1, 0.2, 0.4, u[0], u[1])
    unit = embedding.unit().detach().double()
    d = ((unit - unit[10000]) ** 2).sum(-1) ** 2
    p = torch.softmax(-beta(0.2) * d, dim=0)
    w = p * (d[12000] - d).clamp(min=0)
    lam = w.sum()
    p_jump = 1 - torch.exp(-(beta(0.4) - beta(0.2)) * lam)
    jumped = x_next[:, 0] != 12000
    assert abs(jumped.double().mean() - p_jump) < 4 * math.sqrt(p_jump * (1 - p_jump) / n)
    assert (d[x_next[jumped, 0]] < d[12000]).all()  # every jump lands closer to x_1
    expected = torch.where(jumped, torch.log(p_jump) + torch.log(w[x_next[:, 0]] / lam), torch.log(1 - p_jump))
    torch.testing.assert_close(log_prob[:, 0].double(), expected, atol=1e-4, rtol=1e-4)


def test_posterior_log_probs_keep_their_gradient(embedding):
    weights = torch.zeros(3, NUM_CODES, requires_grad=True)
    result = EulerSampler(MetricPath(embedding)).sample(lambda x_t, t: weights.expand(2, -1, -1) * (1 + t), 2, 3, 3,
                                                       gens(0, 1), temperature=0.7)
    assert not result.step_log_probs.requires_grad
    result.log_likelihood().sum().backward()
    assert weights.grad is not None and weights.grad.abs().sum() > 0


def test_bad_requests_and_bad_posteriors_are_named(embedding):
    sampler = EulerSampler(MetricPath(embedding))
    good = oracle(torch.zeros(1, 2, dtype=torch.int64))
    with pytest.raises(SamplerError, match="generators: expected 1"):
        sampler.sample(good, 1, 2, 2, gens(0, 1))
    with pytest.raises(SamplerError, match="steps: expected a positive int, got 0"):
        sampler.sample(good, 1, 2, 0, gens(0))
    with pytest.raises(SamplerError, match="temperature"):
        sampler.sample(good, 1, 2, 2, gens(0), temperature=-1.0)
    with pytest.raises(SamplerError, match=r"x_init: expected codes in \[0, 20001\)"):
        sampler.sample(good, 1, 2, 2, gens(0), x_init=torch.tensor([[0, NUM_CODES]]))
    with pytest.raises(SamplerError, match=r"posterior at t = 0: expected logits of shape \(1, 2, 20001\), got \(1, 2, 20007\)"):
        sampler.sample(lambda x_t, t: torch.zeros(1, 2, VOCAB_SIZE), 1, 2, 2, gens(0))
    with pytest.raises(SamplerError, match="NaN"):
        sampler.sample(lambda x_t, t: torch.full((1, 2, NUM_CODES), math.nan), 1, 2, 2, gens(0))
    with pytest.raises(SamplerError, match="no finite logit"):
        sampler.sample(lambda x_t, t: torch.full((1, 2, NUM_CODES), -math.inf), 1, 2, 2, gens(0))


def test_the_docstring_examples_run():
    import doctest

    from policies.wamflow import schedule, tokenizer

    for module in (tokenizer, schedule):
        assert doctest.testmod(module).failed == 0, module.__name__


# ---------------------------------------------------------------- sampler: codes only, last-step decoding


@pytest.mark.parametrize("temperature", [0.0, 1.0])
@pytest.mark.parametrize("how", ["argmax", "mean", "window", "cautious"])
def test_sample_codes_are_the_codes_of_sample(embedding, temperature, how):
    """The policies' fast path (no log-probabilities, the table read lazily) gives sample()'s codes bit for bit."""
    sampler = EulerSampler(MetricPath(embedding))
    posterior = random_posterior(6, seed=3)  # 6 positions: 3 (x, y) pairs, as the cautious decode needs
    for steps in (1, 2, 4):
        full = sampler.sample(posterior, 3, 6, steps, gens(4, 5, 6), temperature, decode=how, window=7)
        fast = sampler.sample_codes(posterior, 3, 6, steps, gens(4, 5, 6), temperature, decode=how, window=7,
                                    table=embedding.unit().detach())
        assert torch.equal(full.codes, fast), (steps, how)


def _two_bumps(length_codes):
    """Logits over one position: p(1000) = 0.5, p(1002) = 0.3, p(1100) = 0.2 (a main mode and a far one)."""
    logits = torch.full((1, 1, NUM_CODES), -math.inf)
    for code, p in length_codes.items():
        logits[0, 0, code] = math.log(p)
    return lambda x_t, t: logits


def test_mean_and_window_decodes_are_the_posterior_means(embedding):
    posterior = _two_bumps({1000: 0.5, 1002: 0.3, 1100: 0.2})
    sampler = EulerSampler(MetricPath(embedding))
    decoded = {d: int(sampler.sample_codes(posterior, 1, 1, 1, gens(0), decode=d, window=5)[0, 0])
               for d in ("argmax", "mean", "window")}
    # mean: 0.5 * 1000 + 0.3 * 1002 + 0.2 * 1100 = 1020.6; window of 5 around the mode 1000: (500 + 300.6) / 0.8
    assert decoded == {"argmax": 1000, "mean": 1021, "window": 1001}
    result = sampler.sample(posterior, 1, 1, 1, gens(0), decode="window", window=5)
    torch.testing.assert_close(result.posterior_log_probs[0, -1, 0], torch.tensor(-math.inf))  # p(1001) = 0: not a choice
    # a window at the end of the slice keeps only the codes inside it
    edge = _two_bumps({NUM_CODES - 1: 0.75, NUM_CODES - 3: 0.25})
    assert int(sampler.sample_codes(edge, 1, 1, 1, gens(0), decode="window", window=4)[0, 0]) == NUM_CODES - 2
    with pytest.raises(SamplerError, match="decode: expected one of argmax, mean, window, smooth, cautious, got 'median'"):
        sampler.sample_codes(posterior, 1, 1, 1, gens(0), decode="median")


def test_decoding_changes_only_the_last_step(embedding):
    """Earlier steps' x_1 draws and jumps, and so the random stream, are those of argmax decoding."""
    sampler = EulerSampler(MetricPath(embedding))
    posterior = random_posterior(5, seed=1)
    plain = sampler.sample(posterior, 2, 5, 3, gens(1, 2))
    window = sampler.sample(posterior, 2, 5, 3, gens(1, 2), decode="window", window=50)
    assert torch.equal(plain.x_t, window.x_t) and torch.equal(plain.x_1[:, :-1], window.x_1[:, :-1])
    assert torch.equal(window.codes, window.x_1[:, -1])


def test_the_fast_path_still_names_bad_logits(embedding):
    sampler = EulerSampler(MetricPath(embedding))
    nan = torch.zeros(1, 2, NUM_CODES)
    nan[0, 1, 7] = math.nan
    for logits, match in ((nan, "NaN"), (torch.full((1, 2, NUM_CODES), -math.inf), "no finite logit")):
        for how in ("argmax", "mean"):
            with pytest.raises(SamplerError, match=match):
                sampler.sample_codes(lambda x_t, t, logits=logits: logits, 1, 2, 2, gens(0), decode=how)


def test_smooth_decode_fits_a_cubic_to_x_and_keeps_the_argmax_of_y(embedding):
    """x modes on a cubic with +-6-code jitter, y modes anywhere: x comes back on a cubic (4th differences within
    rounding), y exactly at its argmax; a too-short answer is named."""
    t = torch.arange(1, 9, dtype=torch.float64)
    cubic = 10000 + 150 * t + 12 * t ** 2 - 0.5 * t ** 3
    jitter = torch.tensor([6.0, -6.0] * 4, dtype=torch.float64)
    x_modes = (cubic + jitter).round().long()
    y_modes = torch.tensor([10000, 10000, 10003, 10320, 10320, 10321, 10320, 10320])
    codes = torch.arange(NUM_CODES, dtype=torch.float64)
    centres = torch.stack([x_modes, y_modes], dim=1).reshape(-1)  # x1, y1, ..., x8, y8
    logits = (-0.5 * ((codes[None] - centres[:, None].double()) / 8.0) ** 2).float()[None]
    sampler = EulerSampler(MetricPath(embedding))
    out = sampler.sample_codes(lambda x_t, t_: logits, 1, 16, 1, gens(0), decode="smooth", window=50)[0]
    assert torch.equal(out[1::2], y_modes)
    x = out[0::2].double()
    assert (torch.diff(torch.cat([torch.tensor([10000.0], dtype=torch.float64), x]), n=4).abs() <= 8).all(), x
    assert (x - cubic).abs().max() <= 6  # the jitter is gone, not the cubic
    with pytest.raises(SamplerError, match="decode 'smooth': expected interleaved"):
        sampler.sample_codes(lambda x_t, t_: logits[:, :3], 1, 3, 1, gens(0), decode="smooth")


def test_cautious_decode_fits_the_cubic_to_each_x_posteriors_quantile_and_keeps_the_argmax_of_y(embedding):
    """x posteriors with a cruising mode (70 %) and a braking one (30 %) 300 codes (3 m) shorter, both on cubics: at
    quantile 0.2 the decode follows the braking cubic, at 0.5 the cruising one, where smooth (the window around the
    argmax) always cruises; y stays at its argmax. A quantile outside (0, 1) is named."""
    t = torch.arange(1, 9, dtype=torch.float64)
    cruise = (10000 + 150 * t + 12 * t ** 2 - 0.5 * t ** 3).round()
    brake = (10000 + 150 * t - 25 * t ** 2 + 2.0 * t ** 3).round()  # a slower profile: 300 codes short at t = 8
    y_modes = torch.tensor([10000, 10001, 10003, 10020, 10040, 10041, 10040, 10040])
    codes = torch.arange(NUM_CODES, dtype=torch.float64)
    rows = []
    for k in range(8):
        x = 0.7 * torch.exp(-0.5 * ((codes - cruise[k]) / 4.0) ** 2) + 0.3 * torch.exp(-0.5 * ((codes - brake[k]) / 4.0) ** 2)
        rows += [torch.log(x / x.sum()), -0.5 * ((codes - y_modes[k]) / 4.0) ** 2]
    logits = torch.stack(rows).float()[None]
    sampler = EulerSampler(MetricPath(embedding))

    def decoded(how, **kw):
        return sampler.sample_codes(lambda x_t, t_: logits, 1, 16, 1, gens(0), decode=how, window=50, **kw)[0]

    slow, fast, smooth = decoded("cautious", quantile=0.2), decoded("cautious", quantile=0.5), decoded("smooth")
    for out in (slow, fast, smooth):
        assert torch.equal(out[1::2], y_modes)
    far = t >= 3  # where the two modes lie more than a window (50 codes) apart
    assert ((slow[0::2].double() - brake).abs()[far] <= 12).all(), slow[0::2]
    assert ((fast[0::2].double() - cruise).abs()[far] <= 12).all() and ((smooth[0::2].double() - cruise).abs() <= 4).all()
    for bad in (0.0, 1.0, True):
        with pytest.raises(SamplerError, match="quantile: expected a number in \\(0, 1\\)"):
            decoded("cautious", quantile=bad)
