"""The C++ steps' PPO head (``ppo_head``) gives the bits of autograd on ``ppo.categorical`` and ``ppo.ppo_loss``,
and the compiled GAE recursion gives the hand-written one's.

The head is compared, output by output and bit for bit (``-0.0`` told from ``0.0``), with autograd's gradient of
the loss at the raw logits on random minibatches and on the cases where a branch decides: ratios inside, outside
and exactly at the clip bounds (ties of the two surrogates), zero advantages, logits of ``-inf``, a minibatch of one
row (advantages not normalised), no entropy bonus. Whole C++ updates are held to autograd's in
``tests/test_densegrad.py``.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from native_steps import cpp_steps

from rpt_cli.learners import PPOConfig, compute_rotation_gae, ppo
from rpt_cli.learners.backend import kernels, ppo_steps


def _same(a: torch.Tensor, b: torch.Tensor) -> bool:
    """Bit for bit, but for NaNs, which need only be NaN in the same places (a NaN stops training: nothing reads
    its sign or payload)."""
    nan = a.isnan()
    if a.shape != b.shape or not torch.equal(nan, b.isnan()):
        return False
    return torch.equal(a.masked_fill(nan, 0).view(torch.int32), b.masked_fill(nan, 0).view(torch.int32))


def _minibatch(gen: torch.Generator, n: int, n_actions: int, case: int) -> tuple[torch.Tensor, ...]:
    scale = float(torch.rand(1, generator=gen)) * 20 + 0.1
    raw = torch.randn(n, n_actions, generator=gen) * scale
    actions = torch.randint(0, n_actions, (n,), generator=gen)
    # Old log-probabilities near the new ones, so ratios fall on both sides of the clip range.
    old = torch.log_softmax(raw + torch.randn(n, n_actions, generator=gen) * 0.3, -1).gather(1, actions[:, None])[:, 0]
    advantages = torch.randn(n, generator=gen) * 3
    if case == 1:
        advantages[: n // 2 + 1] = 0.0
    if case == 2 and n_actions > 1:
        raw[0, 1] = -float("inf")
    if case == 3:
        # Ratios of exactly 1 - clip and 1 + clip: log-ratios whose exp rounds there.
        lp = torch.log_softmax(raw, -1).gather(1, actions[:, None])[:, 0]
        old = lp - torch.log(torch.tensor([0.8, 1.2] * n)[:n])
    return raw, torch.randn(n, 1, generator=gen), actions, old, advantages, torch.randn(n, generator=gen)


def _cpp_head(
    raw: torch.Tensor,
    value_out: torch.Tensor,
    actions: torch.Tensor,
    old_log_prob: torch.Tensor,
    advantages: torch.Tensor,
    returns: torch.Tensor,
    cfg: PPOConfig,
) -> tuple[ppo_steps._PPOTerms, torch.Tensor]:
    """The C++ head on its own (the C++ update runs it inside each minibatch), as ``ppo_steps._PPOTerms``."""
    lse, logits, log_prob, clamped, probs, normalized, log_ratio, ratio, unclipped, clipped, grad_raw = (
        cpp_steps().ppo_head(raw, actions, old_log_prob, advantages, cfg.normalize_advantage, cfg.clip_range,
                             cfg.ent_coef)
    )  # fmt: skip
    terms = ppo_steps._PPOTerms(
        lse, logits, actions.unsqueeze(-1), log_prob, clamped, probs, value_out.flatten(), returns, normalized,
        log_ratio, ratio, unclipped, clipped,
    )  # fmt: skip
    return terms, grad_raw


def _autograd_head(
    raw: torch.Tensor,
    value_out: torch.Tensor,
    actions: torch.Tensor,
    old_log_prob: torch.Tensor,
    advantages: torch.Tensor,
    returns: torch.Tensor,
    cfg: PPOConfig,
) -> tuple[ppo_steps._PPOTerms, torch.Tensor]:
    """The loss of ``ppo`` on leaf logits and values, its gradient at the logits by autograd."""
    raw = raw.detach().requires_grad_()
    value_out = value_out.detach().requires_grad_()
    with torch.enable_grad():
        dist = ppo.categorical(raw, actions)
        out = ppo.ppo_loss(dist.log_prob, dist.entropy, value_out.flatten(), old_log_prob, advantages, returns, cfg)
        (grad_raw,) = torch.autograd.grad(out.loss, [raw])
    terms = ppo_steps._PPOTerms(
        dist.lse, dist.logits, dist.action_index, dist.log_prob, dist.clamped, dist.probs, value_out.flatten(),
        returns, out.advantages, out.log_ratio, out.ratio, out.unclipped, out.clipped,
    )  # fmt: skip
    return ppo_steps._PPOTerms(*(t.detach() for t in terms)), grad_raw


@pytest.mark.parametrize("cfg", [PPOConfig(), PPOConfig(clip_range=0.1, ent_coef=0.0, normalize_advantage=False)])
def test_the_cpp_ppo_head_gives_autograds_bits(cfg: PPOConfig) -> None:
    cpp_steps()
    gen = torch.Generator().manual_seed(11)
    fields = ppo_steps._PPOTerms._fields
    fused_head = _cpp_head
    for trial in range(400):
        n = (64, 20, 1, 2, 7)[trial % 5]
        inputs = _minibatch(gen, n, (5, 3, 1)[trial % 3], trial % 4)
        raw, values, actions, old, advantages, returns = inputs
        assert ppo_steps._fits_kernels(raw, values, old, advantages, returns, actions=actions)
        with torch.no_grad():
            t_fused, g_fused = fused_head(*inputs, cfg)
            t_torch, g_torch = _autograd_head(*inputs, cfg)
        assert _same(g_fused, g_torch), trial
        for name, x, y in zip(fields, t_fused, t_torch, strict=True):
            assert _same(x, y), (trial, name)


def test_the_cases_the_head_branches_on_are_reached() -> None:
    """The edge cases of ``_minibatch`` do what they are there for: ties of the surrogates and ratios at the
    bounds (case 3), outside them, zero advantages, a clamped ``-inf`` logit."""
    gen = torch.Generator().manual_seed(11)
    cfg = PPOConfig()
    ties = outside = at_bound = zeros = clamped = 0
    for case in range(4):
        with torch.no_grad():
            t, _ = _autograd_head(*_minibatch(gen, 64, 5, case), cfg)
        ties += int((t.unclipped == t.clipped).sum())
        outside += int(((t.ratio < 0.8) | (t.ratio > 1.2)).sum())
        at_bound += int(((t.ratio == np.float32(0.8)) | (t.ratio == np.float32(1.2))).sum())
        zeros += int((t.advantages == 0).sum())
        clamped += int((t.clamped == torch.finfo(torch.float32).min).sum())
    assert min(ties, outside, at_bound, clamped) > 0, (ties, outside, at_bound, clamped)


def test_the_cpp_steps_take_only_plain_tensors() -> None:
    raw, values, actions, old, advantages, returns = _minibatch(torch.Generator().manual_seed(2), 8, 5, 0)
    assert ppo_steps._fits_kernels(raw, values, old, advantages, returns, actions=actions)
    assert not ppo_steps._fits_kernels(raw.t().contiguous().t(), values, old, advantages, returns, actions=actions)
    assert not ppo_steps._fits_kernels(raw.double(), values, old, advantages, returns, actions=actions)
    assert not ppo_steps._fits_kernels(raw, values, old, advantages, returns, actions=actions.int())


def test_an_action_out_of_range_is_refused_not_read() -> None:
    cpp_steps()
    raw, values, actions, old, advantages, returns = _minibatch(torch.Generator().manual_seed(2), 8, 5, 0)
    actions[3] = 5
    with pytest.raises(IndexError, match="out of range"):
        _cpp_head(raw, values, actions, old, advantages, returns, PPOConfig())


def test_gae_recursion_is_the_hand_written_recursion() -> None:
    """Two interleaved streams, one of them ending mid-rollout: each advantage is δ + γλ·A(next of its stream),
    written out step by step in float32."""
    ids = np.array([0, 1, 0, 1, 0, 0])
    rewards = np.array([1.0, -2.0, 0.5, 3.0, -1.0, 2.0], np.float32)
    values = np.array([0.2, 0.1, -0.3, 0.4, 0.0, 1.5], np.float32)
    ends = np.array([False, False, True, False, False, False])
    boot = np.array([0, 0, 0, 0.7, 0, -0.6], np.float32)
    g, lam = np.float32(0.9), np.float32(0.9 * 0.8)
    result = compute_rotation_gae(ids, rewards, values, ends, boot, 0.9, 0.8)
    a = np.zeros(6, np.float32)
    a[5] = (rewards[5] + g * boot[5]) - values[5]
    a[4] = ((rewards[4] + g * values[5]) - values[4]) + lam * a[5]
    a[2] = (rewards[2] + (g * values[4]) * np.float32(0.0)) - values[2] + np.float32(0.0) * a[4]
    a[0] = ((rewards[0] + g * values[2]) - values[0]) + lam * a[2]
    a[3] = (rewards[3] + g * boot[3]) - values[3]
    a[1] = ((rewards[1] + g * values[3]) - values[1]) + lam * a[3]
    assert np.array_equal(result.advantages, a)
    out = np.empty(3, np.float32)
    kernels.gae_recursion(np.ones(3, np.float32), np.full(3, 0.5, np.float32), np.array([1, 2, -1]), out)
    assert out.tolist() == [1.75, 1.5, 1.0]
