"""PPO (Schulman et al., 2017) as SB3's ``PPO.train()`` computes it, op for op, on the rollouts of :mod:`onpolicy`.

Read in order: the loss of one minibatch (:func:`categorical`, the terms of a discrete policy; :func:`ppo_loss`, the
clipped surrogate, value loss and entropy bonus), then :class:`PPOLearner`, whose update draws the epochs' minibatch
orders (:meth:`~PPOLearner._train_on`) and runs the epochs (:meth:`~PPOLearner._ppo_epochs`: per minibatch the loss,
its gradient, the norm clip, the optimiser's step). That is the whole of what trains: edit it here, or put a function
in place of one (``rpt_cli.learners.ppo.ppo_loss = my_loss``), and it is what trains.

The C++ steps (``backend/``) run the same epochs faster, only where they prove, on this code as it is, to give the
bits it gives (:mod:`rpt_cli.learners.backend.proof`); ``docs/changing-a-learner.md`` works an example.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar, NamedTuple

import numpy as np
import numpy.typing as npt
import torch
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm

from rpt_cli.learners.backend import ppo_steps, proof
from rpt_cli.learners.backend.adam import clear_grads, optimizer_step
from rpt_cli.learners.base import AlgoName, UpdateStats, read_logger, register_learner
from rpt_cli.learners.hparams import PPOConfig, config_from_dict
from rpt_cli.learners.onpolicy import GaeResult, OnPolicyLearner, _Chunk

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


@register_learner("ppo")
class PPOLearner(OnPolicyLearner):
    """A PPO member: SB3's actor-critic policy and Adam, rpt's rollouts (:class:`OnPolicyLearner`) and update."""

    config_types: ClassVar[tuple[type, ...]] = (PPOConfig,)
    _config: PPOConfig

    @classmethod
    def _algo_for(cls, config: Any) -> AlgoName:
        return "ppo"

    @classmethod
    def _config_from_dict(cls, algo: str, data: dict[str, Any]) -> Any:
        # Learners saved before adam_impl existed trained with torch's default kernel: keep their rounding.
        return config_from_dict(PPOConfig, {"adam_impl": "for-loop", **data})

    def _sb3_algorithm(self) -> tuple[type[BaseAlgorithm], dict[str, Any]]:
        cfg = self._config
        return PPO, {"batch_size": cfg.batch_size, "n_epochs": cfg.n_epochs, "clip_range": cfg.clip_range}

    def _train_on(self, batch: _Chunk, gae: GaeResult) -> UpdateStats:
        """The update: the epochs' minibatch orders, then :meth:`_ppo_update`; with ``fast_update`` off, SB3's own
        ``PPO.train()`` instead, the reference that update is tested against."""
        cfg = self._config
        if not cfg.fast_update:
            return self._through_sb3(lambda: self._sb3_train(batch, gae))
        # The same draws RolloutBuffer.get makes in PPO.train(), one permutation per epoch, from the learner's
        # numpy state without swapping it into numpy's global generator (``own_numpy``).
        numpy_rng = self._rng.own_numpy()
        orders = [numpy_rng.permutation(batch.stream_ids.shape[0]) for _ in range(cfg.n_epochs)]
        return self._ppo_update(batch, gae, cfg, orders)

    def _ppo_update(
        self, batch: _Chunk, gae: GaeResult, cfg: PPOConfig, orders: list[npt.NDArray[np.int64]]
    ) -> UpdateStats:
        """PPO's clipped update with the loss of :func:`ppo_loss` (SB3's arithmetic, op for op) and SB3's
        minibatching, without SB3's per-minibatch overhead (buffer sample conversion, per-step logging syncs).

        Mirrors ``PPO.train()`` for constant schedules, no value clipping and no target KL: the minibatch orders
        are the per-epoch permutations ``RolloutBuffer.get`` would draw (drawn beforehand, in ``orders``), the
        loss, its gradient by autograd, the gradient-norm clip and the policy's Adam step (:meth:`_ppo_epochs`). A
        discrete policy of plain MLPs takes the C++ steps (``backend/ppo_steps.py``) where :func:`proof.choose` finds
        they give those bits; ``tests/test_learner_fast_update.py`` holds both bit-equal to ``PPO.train()``.
        """
        policy = self._policy
        dev = self._device
        n = batch.stream_ids.shape[0]
        discrete = isinstance(self._action_space, spaces.Discrete)
        obs = torch.as_tensor(batch.obs, device=dev)
        # RolloutBuffer stores actions as float32; PPO.train() casts discrete ones back with .long().
        flat_actions = batch.actions.reshape(n, *(self._action_space.shape or ())).astype(np.float32)
        actions = torch.as_tensor(flat_actions, device=dev)
        if discrete:
            actions = actions.long()
        old_log_prob = torch.as_tensor(batch.log_probs.reshape(n), device=dev)
        advantages_all = torch.as_tensor(gae.advantages.reshape(n), device=dev)
        returns_all = torch.as_tensor(gae.returns.reshape(n), device=dev)
        diagnostics = self._diagnostics
        sums = torch.zeros(6 if diagnostics else 5, device=dev)
        fields = (obs, actions, old_log_prob, advantages_all, returns_all)
        metric_rows, norms = proof.choose(
            self._fast_path,
            self,
            ppo_steps.epochs(policy, fields, orders, cfg) if discrete else None,
            lambda: self._ppo_epochs(fields, orders, cfg, discrete),
            lambda: proof.module_state(policy, policy.optimizer),
            lambda saved: proof.restore_module_state(policy, policy.optimizer, saved),
        )
        with torch.no_grad():
            # Summed minibatch by minibatch, as PPO.train()'s figures are gathered.
            for metrics, grad_norm in zip(metric_rows, norms, strict=True):
                sums += torch.cat([metrics, grad_norm.view(1)]) if diagnostics else metrics
        steps = len(metric_rows)
        # Private SB3 field (see SB3_PRIVATE_FIELDS): PPO.train() counts epochs here.
        self._model._n_updates += cfg.n_epochs
        means = (sums / steps).tolist()
        stats = {
            "policy_gradient_loss": means[0],
            "value_loss": means[1],
            "entropy_loss": means[2],
            "approx_kl": means[3],
            "clip_fraction": means[4],
            "n_gradient_steps": float(steps),
        }
        if diagnostics:
            stats["grad_norm"] = means[5]
        return stats

    def _ppo_epochs(
        self, fields: Sequence[torch.Tensor], orders: list[npt.NDArray[np.int64]], cfg: PPOConfig, discrete: bool
    ) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        """PPO's epochs through autograd: per epoch, per minibatch of its order, the loss
        (:meth:`_minibatch_loss`), its gradient, the gradient-norm clip and the optimiser's step. Returns each
        minibatch's logged figures (policy, value and entropy losses, approximate KL, clip fraction) and gradient
        norm before clipping, in order. The C++ steps stand in for this method and all it calls
        (:mod:`backend.proof` decides when)."""
        policy = self._policy
        obs, actions, old_log_prob, advantages, returns = fields
        n = obs.shape[0]
        metric_rows: list[torch.Tensor] = []
        norms: list[torch.Tensor] = []
        # SB3's modules run in training mode, as PPO.train() runs them (and back to evaluation mode after).
        policy.set_training_mode(True)
        for order in orders:
            for start in range(0, n, cfg.batch_size):
                idx = torch.as_tensor(order[start : start + cfg.batch_size], device=obs.device)
                out = self._minibatch_loss(obs[idx], actions[idx], old_log_prob[idx], advantages[idx], returns[idx],
                                           cfg, discrete)  # fmt: skip
                clear_grads(policy.optimizer)
                out.loss.backward()
                # The norm before clipping: kept (in the diagnostics) rather than dropped, as PPO.train() does.
                grad_norm = torch.nn.utils.clip_grad_norm_(policy.parameters(), cfg.max_grad_norm)
                optimizer_step(policy.optimizer)
                with torch.no_grad():
                    parts = (out.policy_loss, out.value_loss, out.entropy_loss)
                    approx_kl = torch.mean((torch.exp(out.log_ratio) - 1) - out.log_ratio)
                    clip_fraction = torch.mean((torch.abs(out.ratio - 1) > cfg.clip_range).float())
                    metric_rows.append(torch.stack([*parts, approx_kl, clip_fraction]))
                norms.append(grad_norm.detach())
        policy.set_training_mode(False)
        return metric_rows, norms

    def _minibatch_loss(
        self,
        obs: torch.Tensor,
        actions: torch.Tensor,
        old_log_prob: torch.Tensor,
        advantages: torch.Tensor,
        returns: torch.Tensor,
        cfg: PPOConfig,
        discrete: bool,
    ) -> PPOLoss:
        """One minibatch's loss (:func:`ppo_loss`) through SB3's modules, recorded for autograd: a discrete
        policy's terms by :func:`categorical` from its raw logits, any other by SB3's distribution
        (``evaluate_actions``)."""
        policy = self._policy
        if not discrete:
            values, log_prob, entropy = policy.evaluate_actions(obs, actions)
            return ppo_loss(log_prob, entropy, values.flatten(), old_log_prob, advantages, returns, cfg)
        features = policy.extract_features(obs)
        # As ActorCriticPolicy.evaluate_actions: one shared extractor, or one per network.
        pi_features, vf_features = features if isinstance(features, tuple) else (features, features)
        latent_pi = policy.mlp_extractor.forward_actor(pi_features)
        latent_vf = policy.mlp_extractor.forward_critic(vf_features)
        raw, values = policy.action_net(latent_pi), policy.value_net(latent_vf)
        dist = categorical(raw, actions)
        return ppo_loss(dist.log_prob, dist.entropy, values.flatten(), old_log_prob, advantages, returns, cfg)

    def _sb3_train(self, batch: _Chunk, gae: GaeResult) -> UpdateStats:
        """SB3's own ``PPO.train()`` on the rollout."""
        model = self._model
        # Private SB3 field (see SB3_PRIVATE_FIELDS): constant schedules are evaluated at progress 1.0.
        model._current_progress_remaining = 1.0
        model.rollout_buffer = self._rollout_buffer(batch, gae, None)
        model.train()
        return read_logger(model)
