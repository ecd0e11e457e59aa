"""PPO's epochs by the C++ steps (:mod:`native`): the actor and critic read as dense chains, the epochs in one call,
the logged figures of all minibatches in a few passes. :func:`epochs` hands the call out where it applies;
:func:`proof.choose` decides whether it runs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple, cast

import numpy as np
import numpy.typing as npt
import torch
from stable_baselines3.common.policies import ActorCriticPolicy

from rpt_cli.learners.backend import densegrad, native
from rpt_cli.learners.backend.adam import FusedAdamState, fused_adam_state
from rpt_cli.learners.hparams import PPOConfig


class _ActorCriticChains(NamedTuple):
    actor: densegrad.DenseChain
    """The policy MLP and ``action_net``: observation to raw logits."""
    critic: densegrad.DenseChain
    """The value MLP and ``value_net``: observation to value."""
    params: list[torch.Tensor]
    """``policy.parameters()``: the optimiser's order, and the order the gradient norm is taken in."""
    slots: list[tuple[int, int]]
    """Per entry of ``params``: (0 actor / 1 critic, index among that chain's parameters)."""
    modules: tuple[torch.nn.Module, ...]
    """All of the policy's modules, watched for hooks (``densegrad.observed``)."""
    actor_codes: list[int]
    """The actor's activations as the C++ steps' codes (:mod:`native`)."""
    critic_codes: list[int]
    """The critic's."""
    actor_params: list[torch.Tensor]
    """``actor.parameters()``, for the C++ steps."""
    critic_params: list[torch.Tensor]
    """``critic.parameters()``."""
    slot_chains: list[int]
    """``slots``' first members, for the C++ steps."""
    slot_indices: list[int]
    """``slots``' second members."""


def _actor_critic_chains(policy: ActorCriticPolicy) -> _ActorCriticChains | None:
    """The actor and critic as dense chains (:mod:`densegrad`), or None where autograd must run (another
    extractor or layer type, a Box action's ``log_std``, an optimiser over other parameters)."""
    return densegrad.cached_chains(policy, lambda: _build_actor_critic_chains(policy))


def _build_actor_critic_chains(policy: ActorCriticPolicy) -> _ActorCriticChains | None:
    extractors = [policy.features_extractor, policy.pi_features_extractor, policy.vf_features_extractor]
    if not all(densegrad.flat_features(e, policy.observation_space) for e in extractors):
        return None
    mlp = policy.mlp_extractor
    actor = densegrad.dense_chain(mlp.policy_net, policy.action_net)
    critic = densegrad.dense_chain(mlp.value_net, policy.value_net)
    params: list[torch.Tensor] = list(policy.parameters())
    groups = policy.optimizer.param_groups
    if actor is None or critic is None or len(groups) != 1:
        return None
    if [id(p) for p in groups[0]["params"]] != [id(p) for p in params]:
        return None
    where = {id(p): (0, i) for i, p in enumerate(actor.parameters())}
    where.update({id(p): (1, i) for i, p in enumerate(critic.parameters())})
    if len(where) != len(params) or not all(id(p) in where for p in params):
        return None
    slots = [where[id(p)] for p in params]
    return _ActorCriticChains(
        actor,
        critic,
        params,
        slots,
        tuple(policy.modules()),
        native.activation_codes(actor.activations),
        native.activation_codes(critic.activations),
        actor.parameters(),
        critic.parameters(),
        [chain for chain, _ in slots],
        [index for _, index in slots],
    )


def _fits_kernels(*floats: torch.Tensor, actions: torch.Tensor) -> bool:
    """Whether the compiled loops (the C++ steps) take these: contiguous CPU tensors, float32
    ones and int64 actions."""
    return all(
        x.device.type == "cpu" and x.is_contiguous() and x.dtype == dtype
        for x, dtype in [*((f, torch.float32) for f in floats), (actions, torch.int64)]
    )


def epochs(
    policy: ActorCriticPolicy, fields: Sequence[torch.Tensor], orders: list[npt.NDArray[np.int64]], cfg: PPOConfig
) -> Callable[[], tuple[list[torch.Tensor], list[torch.Tensor]]] | None:
    """PPO's epochs (``PPOLearner._ppo_epochs``) by the C++ steps, as a call to make, or None where they cannot take
    them: no C++ steps, a policy that is not plain MLPs on a flat observation, tensors of other types, an Adam that
    is not a plain fused one with its state (a fresh optimiser has none before its first step)."""
    obs, actions, old_log_prob, advantages, returns = fields
    chains = _actor_critic_chains(policy)
    if chains is None or not _fits_kernels(obs, old_log_prob, advantages, returns, actions=actions):
        return None
    ext = native.module()
    adam = fused_adam_state(policy.optimizer) if ext is not None else None
    if ext is None or adam is None:
        return None

    def run() -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        # Each epoch's rows gathered once, its minibatches taken as slices where every slice starts 64-byte
        # aligned, as a fresh tensor does (minibatches of a multiple of 16 rows of 4- or 8-byte numbers).
        by_epoch = cfg.batch_size % 16 == 0
        perms = [torch.as_tensor(order, device=obs.device) for order in orders]
        terms, norms = cpp_epochs(ext, chains, cfg, adam, fields, perms, by_epoch)
        with torch.no_grad():
            return _metric_rows(terms, cfg.clip_range), norms

    return run


def cpp_epochs(
    ext: Any,
    chains: _ActorCriticChains,
    cfg: PPOConfig,
    adam: FusedAdamState,
    fields: Sequence[torch.Tensor],
    orders: Sequence[torch.Tensor],
    by_epoch: bool,
) -> tuple[list[_PPOTerms], list[torch.Tensor]]:
    """A dense PPO update's epochs in one call into the C++ steps (:mod:`native`): per order (an int64 permutation
    of the rows of ``fields``: observations, actions, old log-probabilities, advantages, returns) its minibatches,
    sliced from the epoch's rows gathered once (``by_epoch``) or gathered one by one, each as
    autograd on ``ppo.ppo_loss`` would make it. Returns each minibatch's terms and gradient norm, in order."""
    obs = fields[0]
    per_minibatch, norms = ext.ppo_update(
        chains.actor_params, chains.actor_codes, chains.critic_params, chains.critic_codes, list(fields), list(orders),
        cfg.batch_size, by_epoch, cfg.normalize_advantage, cfg.clip_range, cfg.ent_coef,
        densegrad.constant(cfg.vf_coef, obs), chains.slot_chains, chains.slot_indices, chains.params,
        cfg.max_grad_norm, adam.exp_avgs, adam.exp_avg_sqs, adam.steps, densegrad.constant(1.0, obs), adam.lr,
        adam.beta1, adam.beta2, adam.eps,
    )  # fmt: skip
    return list(map(_PPOTerms._make, per_minibatch)), norms


class _PPOTerms(NamedTuple):
    """A minibatch's forward terms of PPO's clipped loss, as the C++ steps return them."""

    lse: torch.Tensor
    logits: torch.Tensor
    action_index: torch.Tensor
    log_prob: torch.Tensor
    clamped: torch.Tensor
    probs: torch.Tensor
    values: torch.Tensor
    returns: torch.Tensor
    advantages: torch.Tensor
    log_ratio: torch.Tensor
    ratio: torch.Tensor
    unclipped: torch.Tensor
    clipped: torch.Tensor


_Losses = tuple[torch.Tensor, torch.Tensor, torch.Tensor]
"""A minibatch's policy, value and entropy losses."""


def _logged_losses(t: _PPOTerms) -> _Losses:
    """The policy, value and entropy losses of a C++ minibatch's terms, for the log (the C++ steps return the terms,
    not the losses): ``ppo.ppo_loss``'s parts, from the same terms, with the same kernels."""
    entropy = -(t.clamped * t.probs).sum(-1)
    policy_loss = -torch.min(t.unclipped, t.clipped).mean()
    value_loss = torch._C._nn.mse_loss(t.returns, t.values, densegrad.MEAN)  # type: ignore[arg-type]
    return policy_loss, value_loss, -torch.mean(entropy)


def _ppo_metrics(t: _PPOTerms, clip: float, losses: _Losses | None = None) -> torch.Tensor:
    """The five per-minibatch figures ``PPO.train()`` logs, in one tensor: the three losses (``losses`` where the
    caller has them), approximate KL, clip fraction. Call under ``torch.no_grad()``."""
    approx_kl = torch.mean((torch.exp(t.log_ratio) - 1) - t.log_ratio)
    clip_fraction = torch.mean((torch.abs(t.ratio - 1) > clip).float())
    return torch.stack([*(losses or _logged_losses(t)), approx_kl, clip_fraction])


MAX_METRIC_BLOCKS = 64
"""The most minibatches whose metrics :func:`_metric_rows` takes in one pass."""


_METRIC_ROWS: dict[tuple[Any, ...], bool] = {}


def _ppo_metrics_stacked(terms: list[_PPOTerms], clip: float) -> torch.Tensor:
    """:func:`_ppo_metrics` of minibatches of one size as the rows of one (len(terms), 5) tensor: each figure's
    elementwise ops over all of them at once, then a row mean (for the entropy first a row sum) per minibatch."""
    clamped = torch.stack([t.clamped for t in terms])
    probs = torch.stack([t.probs for t in terms])
    unclipped = torch.stack([t.unclipped for t in terms])
    clipped = torch.stack([t.clipped for t in terms])
    returns = torch.stack([t.returns for t in terms])
    values = torch.stack([t.values for t in terms])
    log_ratio = torch.stack([t.log_ratio for t in terms])
    ratio = torch.stack([t.ratio for t in terms])
    entropy = -(clamped * probs).sum(-1)
    policy_loss = -torch.min(unclipped, clipped).mean(1)
    value_loss = torch._C._nn.mse_loss(returns, values, densegrad.NONE).mean(1)  # type: ignore[arg-type]
    entropy_loss = -entropy.mean(1)
    approx_kl = ((torch.exp(log_ratio) - 1) - log_ratio).mean(1)
    clip_fraction = (torch.abs(ratio - 1) > clip).float().mean(1)
    return torch.stack([policy_loss, value_loss, entropy_loss, approx_kl, clip_fraction], dim=1)


def _metric_rows(terms: list[_PPOTerms], clip: float) -> list[torch.Tensor]:
    """:func:`_ppo_metrics` of each minibatch, in order: those of one size with the same bits in passes over up
    to :data:`MAX_METRIC_BLOCKS` of them (:func:`_ppo_metrics_stacked`) where :func:`_stacked_metrics_exact`
    finds that it gives them, the others one by one. The metrics are logged, never differentiated, so an update
    takes them after its last minibatch."""
    out: list[torch.Tensor | None] = [None] * len(terms)
    by_size: dict[tuple[int, ...], list[int]] = {}
    for i, t in enumerate(terms):
        by_size.setdefault(tuple(t.probs.shape), []).append(i)
    for shape, where in by_size.items():
        first = terms[where[0]].probs
        if len(where) > 1 and len(shape) == 2 and _stacked_metrics_exact(*shape, first.dtype, first.device, clip):
            for start in range(0, len(where), MAX_METRIC_BLOCKS):
                chunk = where[start : start + MAX_METRIC_BLOCKS]
                for i, row in zip(chunk, _ppo_metrics_stacked([terms[i] for i in chunk], clip).unbind(0), strict=True):
                    out[i] = row
        else:
            for i in where:
                out[i] = _ppo_metrics(terms[i], clip)
    return cast(list[torch.Tensor], out)


def _stacked_metrics_exact(rows: int, n_actions: int, dtype: torch.dtype, device: torch.device, clip: float) -> bool:
    """Whether :func:`_ppo_metrics_stacked` gives every one of 1 to :data:`MAX_METRIC_BLOCKS` minibatches of
    ``rows`` rows the bits :func:`_ppo_metrics` gives it alone. A row's reductions need not be ordered as a whole
    tensor's; the order depends on the sizes, not on the values, so this is measured once per size, dtype, device,
    clip range and thread count, on random terms, one minibatch of zeros among them
    (:func:`densegrad.measured_once`)."""

    def check(gen: torch.Generator) -> bool:
        def draw(*shape: int) -> torch.Tensor:
            return torch.randn((MAX_METRIC_BLOCKS, *shape), generator=gen, dtype=dtype, device=device)

        logits = torch.log_softmax(draw(rows, n_actions) * 3, dim=-1)
        log_ratio = draw(rows) * clip
        advantages = draw(rows)
        ratio = torch.exp(log_ratio)
        fields = {
            "clamped": logits, "probs": logits.exp(), "unclipped": advantages * ratio,
            "clipped": advantages * torch.clamp(ratio, 1 - clip, 1 + clip), "returns": draw(rows),
            "values": draw(rows), "log_ratio": log_ratio, "ratio": ratio,
        }  # fmt: skip
        for tensor in fields.values():
            tensor[-1] = 0.0
        blank = torch.zeros(0, dtype=dtype, device=device)
        terms = [
            _PPOTerms(**{f: fields[f][j] if f in fields else blank for f in _PPOTerms._fields})
            for j in range(MAX_METRIC_BLOCKS)
        ]
        alone = torch.stack([_ppo_metrics(t, clip) for t in terms])
        return all(
            densegrad.same_bits(_ppo_metrics_stacked(terms[:blocks], clip), alone[:blocks])
            for blocks in range(1, MAX_METRIC_BLOCKS + 1)
        )

    return densegrad.measured_once(_METRIC_ROWS, (rows, n_actions, dtype, device, clip), device, check)
