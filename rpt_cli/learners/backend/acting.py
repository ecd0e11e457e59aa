"""Acting without SB3's per-call objects: a discrete actor-critic's forward pass and its actions, op for op what
SB3's ``policy(obs)`` and ``get_distribution(obs).get_actions(...)`` compute, torch's generator included
(``tests/test_learner_fast_update.py``), without a ``torch.distributions.Categorical`` per call, and on dense
chains without module calls.
"""

from __future__ import annotations

import torch
from stable_baselines3.common.policies import ActorCriticPolicy, BaseModel

from rpt_cli.learners.backend import densegrad
from rpt_cli.learners.backend.ppo_steps import _actor_critic_chains


def categorical_forward(
    policy: ActorCriticPolicy, obs: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``policy(obs)`` (sampled actions, values, log-probabilities) for a Discrete action space, op for op.

    SB3's forward builds a ``torch.distributions.Categorical`` per call, validating its arguments; this runs
    the same arithmetic without the objects: logits normalised by ``logsumexp``, probabilities by softmax, one
    ``torch.multinomial`` draw per row from torch's global generator (as ``Categorical.sample``), log-probs
    gathered from the normalised logits.  ``tests/test_learner_fast_update.py`` holds it bit-equal, RNG included.
    """
    chains = _actor_critic_chains(policy)
    if chains is not None:
        # The same layers' kernels (nn.Linear on a 2-D batch is addmm; nn.Tanh is tanh), without module calls.
        values = densegrad.output(chains.critic, obs)
        raw = densegrad.output(chains.actor, obs)
    else:
        features = policy.extract_features(obs)
        pi_features, vf_features = features if isinstance(features, tuple) else (features, features)
        latent_pi = policy.mlp_extractor.forward_actor(pi_features)
        latent_vf = policy.mlp_extractor.forward_critic(vf_features)
        values = policy.value_net(latent_vf)
        raw = policy.action_net(latent_pi)
    logits = raw - raw.logsumexp(dim=-1, keepdim=True)
    probs = torch.softmax(logits, dim=-1)
    actions = torch.multinomial(probs, 1, True).T.reshape(-1)
    log_prob = logits.gather(-1, actions.unsqueeze(-1)).squeeze(-1)
    return actions, values, log_prob


def categorical_actions(policy: ActorCriticPolicy, obs: torch.Tensor, deterministic: bool) -> torch.Tensor:
    """``policy.get_distribution(obs).get_actions(deterministic)`` for a Discrete action space, op for op: the
    actor alone (no value net), the mode as ``argmax`` of the probabilities, a sample as one ``torch.multinomial``
    draw per row.  Bit-equal, torch's generator included (``tests/test_learner_fast_update.py``)."""
    chains = _actor_critic_chains(policy)
    if chains is not None:
        raw = densegrad.output(chains.actor, obs)
    else:
        features = BaseModel.extract_features(policy, obs, policy.pi_features_extractor)
        raw = policy.action_net(policy.mlp_extractor.forward_actor(features))
    logits = raw - raw.logsumexp(dim=-1, keepdim=True)
    probs = torch.softmax(logits, dim=-1)
    if deterministic:
        return torch.argmax(probs, dim=1)
    return torch.multinomial(probs, 1, True).T.reshape(-1)
