"""Every learner's loss and TD target, written once, in plain torch: the place to change what a learner optimises.

Each training path computes its loss here: PPO's clipped surrogate, value loss and entropy bonus
(:func:`ppo_loss`, over a categorical policy's terms from :func:`categorical` or any SB3 distribution's), A2C's
(:func:`a2c_loss`), the DQN and double-DQN TD targets (:func:`dqn_target`, :func:`double_dqn_target`) and the
Q-regression loss (:func:`q_loss`). Callers look these functions up on this module at every update, so an edit
here, or a function put in their place (``losses.ppo_loss = my_loss``), is what trains.

The arithmetic is SB3's, op for op and in SB3's order (``PPO.train()``, ``A2C.train()``, ``DQN.train()`` and its
``Categorical``): autograd differentiates these ops, so the same ops recorded in the same order give SB3's bits.

rpt's C++ gradient steps (:mod:`rpt_cli.learners.backend.native`) do the PPO and DQN updates faster with these same
formulas written in C++. They run only while the functions here are the ones they were written for (the source
fingerprints in ``native.WRITTEN_FOR``); once a function differs, that algorithm trains through autograd on
the function as it is now, with one warning. ``docs/changing-a-learner.md`` works an example.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import torch
import torch.nn.functional as F

ADVANTAGE_STD_EPS = 1e-8
"""Added to the advantages' standard deviation before dividing (SB3's PPO and A2C, skrl's A2C)."""


class Categorical(NamedTuple):
    """A categorical policy's terms for the taken actions, as SB3's ``Categorical`` makes them."""

    lse: torch.Tensor
    """``logsumexp`` of the raw logits, (n, 1)."""
    logits: torch.Tensor
    """The normalised logits ``raw - lse``."""
    action_index: torch.Tensor
    """The taken actions as (n, 1) int64."""
    log_prob: torch.Tensor
    """The taken actions' log-probabilities."""
    clamped: torch.Tensor
    """The logits clamped at float32's minimum (the entropy's factor, as torch's distribution clamps them)."""
    probs: torch.Tensor
    """``softmax(logits)``."""
    entropy: torch.Tensor
    """Per row, ``-sum(clamped * probs)``."""


def categorical(raw: torch.Tensor, actions: torch.Tensor) -> Categorical:
    """The distribution terms of a discrete policy from its raw logits (the actor's output) and taken actions."""
    lse = raw.logsumexp(dim=-1, keepdim=True)
    logits = raw - lse
    index = actions.unsqueeze(-1)
    log_prob = logits.gather(-1, index).squeeze(-1)
    clamped = torch.clamp(logits, min=torch.finfo(torch.float32).min)
    probs = torch.softmax(logits, dim=-1)
    entropy = -(clamped * probs).sum(-1)
    return Categorical(lse, logits, index, log_prob, clamped, probs, entropy)


class PPOLoss(NamedTuple):
    """One minibatch's PPO loss and its parts (the parts are logged; only ``loss`` is differentiated)."""

    loss: torch.Tensor
    policy_loss: torch.Tensor
    value_loss: torch.Tensor
    entropy_loss: torch.Tensor
    advantages: torch.Tensor
    """The advantages as used (normalised over the minibatch where the config says so)."""
    log_ratio: torch.Tensor
    ratio: torch.Tensor
    unclipped: torch.Tensor
    clipped: torch.Tensor


def ppo_loss(
    log_prob: torch.Tensor,
    entropy: torch.Tensor | None,
    values: torch.Tensor,
    old_log_prob: torch.Tensor,
    advantages: torch.Tensor,
    returns: torch.Tensor,
    cfg: Any,
) -> PPOLoss:
    """PPO's clipped objective on one minibatch: ``-mean(min(A r, A clip(r, 1 - ε, 1 + ε)))`` plus
    ``ent_coef`` times the negative mean entropy plus ``vf_coef`` times the MSE of the values to the returns.

    ``values`` is the critic's output flattened to (n,); ``entropy`` None (a distribution without a closed
    form) uses ``-log_prob`` as its estimate; ``cfg`` a ``PPOConfig``."""
    clip = cfg.clip_range
    if cfg.normalize_advantage and len(advantages) > 1:
        advantages = (advantages - advantages.mean()) / (advantages.std() + ADVANTAGE_STD_EPS)
    log_ratio = log_prob - old_log_prob
    ratio = torch.exp(log_ratio)
    unclipped = advantages * ratio
    clipped = advantages * torch.clamp(ratio, 1 - clip, 1 + clip)
    policy_loss = -torch.min(unclipped, clipped).mean()
    value_loss = F.mse_loss(returns, values)
    entropy_loss = -torch.mean(-log_prob if entropy is None else entropy)
    loss = policy_loss + cfg.ent_coef * entropy_loss + cfg.vf_coef * value_loss
    return PPOLoss(loss, policy_loss, value_loss, entropy_loss, advantages, log_ratio, ratio, unclipped, clipped)


class A2CLoss(NamedTuple):
    """One A2C step's loss and its logged parts."""

    loss: torch.Tensor
    policy_loss: torch.Tensor
    value_loss: torch.Tensor
    entropy_loss: torch.Tensor


def a2c_loss(
    log_prob: torch.Tensor,
    entropy: torch.Tensor | None,
    values: torch.Tensor,
    advantages: torch.Tensor,
    returns: torch.Tensor,
    cfg: Any,
    *,
    normalize_advantage: bool,
) -> A2CLoss:
    """A2C's loss on one batch: ``-mean(A log π(a|s))`` plus ``ent_coef`` times the negative mean entropy plus
    ``vf_coef`` times the MSE of the values (flattened, (n,)) to the returns; the advantages standardised over
    the batch where ``normalize_advantage``. ``cfg`` an ``A2CConfig``."""
    if normalize_advantage:
        advantages = (advantages - advantages.mean()) / (advantages.std() + ADVANTAGE_STD_EPS)
    policy_loss = -(advantages * log_prob).mean()
    value_loss = F.mse_loss(returns, values)
    entropy_loss = -torch.mean(-log_prob if entropy is None else entropy)
    loss = policy_loss + cfg.ent_coef * entropy_loss + cfg.vf_coef * value_loss
    return A2CLoss(loss, policy_loss, value_loss, entropy_loss)


def dqn_target(
    next_q_target: torch.Tensor, rewards: torch.Tensor, dones: torch.Tensor, discounts: torch.Tensor | float
) -> torch.Tensor:
    """DQN's one-step TD target ``r + (1 - done) γ max_a Q_target(s', a)``, (n, 1), from the target net's Q values
    of the next observations (n, A)."""
    next_q = next_q_target.max(dim=1).values.reshape(-1, 1)
    return rewards + (1 - dones) * discounts * next_q


def double_dqn_target(
    next_q_online: torch.Tensor,
    next_q_target: torch.Tensor,
    rewards: torch.Tensor,
    dones: torch.Tensor,
    discounts: torch.Tensor | float,
) -> torch.Tensor:
    """Double DQN's TD target: the next action picked by the online net, scored by the target net,
    ``r + (1 - done) γ Q_target(s', argmax_a Q_online(s', a))``, (n, 1)."""
    greedy = next_q_online.argmax(dim=1, keepdim=True)
    next_q = next_q_target.gather(1, greedy)
    return rewards + (1 - dones) * discounts * next_q


def q_loss(current: torch.Tensor, target: torch.Tensor, kind: str) -> torch.Tensor:
    """The regression of the replayed actions' Q values on their TD targets: Huber (SB3's DQN) or MSE."""
    return F.smooth_l1_loss(current, target) if kind == "huber" else F.mse_loss(current, target)
