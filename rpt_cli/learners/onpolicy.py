"""PPO and A2C members with rotation-correct GAE, trained on the losses of :mod:`losses`.

Data arrive as rows of many streams (one per env copy × agent slot), only for the episodes this member
plays.  The learner keeps its own buffer of transitions in insertion order with their stream ids and,
once it holds ``n_steps`` transitions in total, updates on exactly the first ``n_steps`` of them (the paper's
rollout size for every method): a member that plays a varying number of streams per loop step (RPT's) would
otherwise overshoot by up to one step's rows.  The rows past the cut stay held, with their act-time values
and log-probabilities as any held row, and open the next rollout: one record's rows are of distinct streams,
so a record split by the cut leaves each of its streams either before the cut (that row is its stream's last
in the rollout) or after it (the row opens its stream's chain in the next rollout).  GAE(λ) then runs per
stream along that stream's transitions in the rollout; a segment ends

* at termination — next value 0;
* at truncation — bootstrapped from V(final observation), folded into the reward as
  ``r + γ·V(final)`` at record time and then treated as an episode end (SB3's own arithmetic, so one
  contiguous stream reproduces SB3's advantages bit for bit);
* at the update cut — the stream's last transition is bootstrapped from V(next observation) computed with
  the pre-update value net.

Streams never leak into each other.  The result fills an SB3 ``RolloutBuffer`` (``n_envs=1``, one row per
transition, insertion order); the update takes its minibatches as SB3's ``train()`` would and optimises
:func:`losses.ppo_loss` or :func:`losses.a2c_loss` (SB3's arithmetic, op for op).

A2C follows the paper's framework (skrl's A2C) by default: Adam, and the advantages standardised once over
the whole rollout (:func:`standardize_over_rollout`) before it is cut into minibatches — see
``OnPolicyLearner``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, ClassVar, NamedTuple, cast

import numpy as np
import numpy.typing as npt
import torch
from gymnasium import spaces
from stable_baselines3 import A2C, PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.policies import ActorCriticPolicy, BaseModel
from stable_baselines3.common.utils import explained_variance

from rpt_cli.errors import RptError
from rpt_cli.learners import losses
from rpt_cli.learners.backend import densegrad, kernels, native, proof
from rpt_cli.learners.base import (
    ActionRows,
    AlgoName,
    FusedAdamState,
    Learner,
    LearnerState,
    StreamIds,
    UpdateRecord,
    UpdateStats,
    build_sb3_algorithm,
    captured_grad_norms,
    clear_grads,
    direct_optimizer_steps,
    fused_adam_state,
    optimizer_step,
    read_logger,
    register_learner,
)
from rpt_cli.learners.hparams import A2CConfig, PPOConfig, adam_kwargs, config_from_dict

Float32Array = npt.NDArray[np.float32]


class GaeResult(NamedTuple):
    """Per-transition GAE advantages and λ-returns (``advantages + values``), float32."""

    advantages: Float32Array
    returns: Float32Array


def stream_successors(stream_ids: npt.ArrayLike) -> npt.NDArray[np.int64]:
    """Index of the next transition of the same stream (insertion order), ``-1`` for each stream's last."""
    ids = np.asarray(stream_ids, dtype=np.int64)
    n = ids.shape[0]
    succ = np.full(n, -1, dtype=np.int64)
    if n > 1:
        order = np.argsort(ids, kind="stable")  # stable: chronological order inside each stream
        same = ids[order[1:]] == ids[order[:-1]]
        succ[order[:-1][same]] = order[1:][same]
    return succ


def compute_rotation_gae(
    stream_ids: npt.ArrayLike,
    rewards: npt.ArrayLike,
    values: npt.ArrayLike,
    episode_ends: npt.ArrayLike,
    bootstrap_values: npt.ArrayLike,
    gamma: float,
    gae_lambda: float,
) -> GaeResult:
    """GAE(λ) over interleaved, possibly non-contiguous transitions of several streams.

    Arguments are aligned per transition, in insertion order:

    * ``rewards`` — with any truncation bootstrap already folded in (``r + γ·V(final obs)``);
    * ``values`` — V(s) from act time;
    * ``episode_ends`` — terminated or truncated (no bootstrap through it);
    * ``bootstrap_values`` — read only for a stream's last transition that is not an episode end (the
      update cut): V(next obs) from the pre-update net.  Ignored elsewhere.

    Arithmetic is float32 in the same operation order as SB3's
    ``RolloutBuffer.compute_returns_and_advantage``, so a single contiguous stream gives identical bits.
    The recursion runs backwards along each stream's chain (``kernels.gae_recursion``).
    """
    ids = np.asarray(stream_ids, dtype=np.int64)
    rew = np.asarray(rewards, dtype=np.float32)
    val = np.asarray(values, dtype=np.float32)
    ends = np.asarray(episode_ends, dtype=bool)
    boot = np.asarray(bootstrap_values, dtype=np.float32)
    n = ids.shape[0]
    if not rew.shape == val.shape == ends.shape == boot.shape == (n,):
        raise RptError(
            "compute_rotation_gae needs equal-length 1-D arrays; got shapes "
            f"ids {ids.shape}, rewards {rew.shape}, values {val.shape}, ends {ends.shape}, bootstrap {boot.shape}"
        )
    succ = stream_successors(ids)
    has_succ = succ >= 0
    next_values = np.where(has_succ, val[np.where(has_succ, succ, 0)], boot).astype(np.float32)
    next_non_terminal = (~ends).astype(np.float32)
    gamma32 = np.float32(gamma)
    # SB3 multiplies the Python product gamma*lambda (float64) into float32 arrays: same rounding here.
    gamma_lambda32 = np.float32(gamma * gae_lambda)
    delta = (rew + (gamma32 * next_values) * next_non_terminal) - val
    carry = gamma_lambda32 * next_non_terminal

    advantages = np.empty(n, dtype=np.float32)
    kernels.gae_recursion(delta, carry, succ, advantages)
    return GaeResult(advantages, advantages + val)


ADVANTAGE_STD_EPS = losses.ADVANTAGE_STD_EPS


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


def standardize_over_rollout(advantages: npt.ArrayLike) -> Float32Array:
    """Advantages standardised over the whole rollout as skrl's A2C does: ``(A - mean(A)) / (std(A) + 1e-8)``.

    ``std`` is torch's default, the unbiased (n-1) estimate, as in skrl's A2C and in SB3's per-step
    normalisation; float32 torch arithmetic on the CPU.  The returns (value targets) are not touched: skrl
    takes them from the raw advantages.  Needs at least two advantages.
    """
    adv = torch.as_tensor(np.asarray(advantages, dtype=np.float32))
    if adv.ndim != 1 or adv.shape[0] < 2:
        raise RptError(f"standardize_over_rollout needs a 1-D array of at least 2 advantages; got shape {adv.shape}")
    return ((adv - adv.mean()) / (adv.std() + ADVANTAGE_STD_EPS)).numpy()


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
    autograd on :func:`losses.ppo_loss` would make it. Returns each minibatch's terms and gradient norm, in order."""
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
    not the losses): :func:`losses.ppo_loss`'s parts, from the same terms, with the same kernels."""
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


class _PendingAct(NamedTuple):
    stream_ids: StreamIds
    obs: Float32Array  # normalised rows as fed to the net
    actions: npt.NDArray[Any]  # raw policy samples (before clipping to the Box bounds)
    values: Float32Array
    log_probs: Float32Array


class _Chunk(NamedTuple):
    """The transitions of one act/record pair."""

    stream_ids: StreamIds
    obs: Float32Array
    actions: npt.NDArray[Any]
    values: Float32Array
    log_probs: Float32Array
    rewards: Float32Array  # truncation bootstrap folded in
    episode_ends: npt.NDArray[np.bool_]  # terminated | truncated
    next_obs: Float32Array  # raw true next observation (for the update-cut bootstrap)


_CHUNK_FIELDS = _Chunk._fields


@register_learner("ppo", "a2c")
class OnPolicyLearner(Learner):
    """PPO or A2C member (picked by the config type) over rotating, multi-stream data.

    A2C with ``minibatch_size=m``: at each update the rollout is shuffled once (learner's numpy state) and
    one A2C step (:meth:`_a2c_step`, ``A2C.train()``'s single gradient step on whatever the rollout buffer
    holds) is taken per consecutive slice of ``m`` samples, each slice in a fresh ``RolloutBuffer``: one pass over the
    rollout in ``ceil(n/m)`` steps.  ``minibatch_size=None`` is SB3's single full-batch step.

    A2C's ``normalize_advantage_over_rollout`` (the default, skrl's A2C): with minibatches the advantages are
    standardised over the whole rollout here, before the slicing, and the slices reach SB3 with its own
    normalisation off (SB3's ``normalize_advantage`` would standardise each slice separately).  With
    ``minibatch_size=None`` the one step's batch *is* the rollout, so SB3's own normalisation is the same
    standardisation and is used (bit-equal to SB3's ``A2C.learn(normalize_advantage=True)``, tested).  The
    optimiser is Adam unless ``use_rms_prop``: the SB3 policy's default Adam (ε = 1e-5), as for PPO.
    """

    config_types: ClassVar[tuple[type, ...]] = (PPOConfig, A2CConfig)
    _model: OnPolicyAlgorithm
    _config: PPOConfig | A2CConfig

    def __init__(
        self,
        observation_space: spaces.Space[Any],
        action_space: spaces.Space[Any],
        *,
        seed: int,
        device: str | torch.device = "cpu",
        config: PPOConfig | A2CConfig,
        slot: str = "",
    ) -> None:
        _check_action_space(action_space, config, slot)
        super().__init__(observation_space, action_space, seed=seed, device=device, config=config, slot=slot)
        self._policy: ActorCriticPolicy = self._model.policy
        self._policy.set_training_mode(False)
        self._discrete = isinstance(self._action_space, spaces.Discrete)
        self._action_shape: tuple[int, ...] = tuple(self._action_space.shape or ())
        self._pending: _PendingAct | None = None
        self._chunks: list[_Chunk] = []  # held rows, one chunk per record (a restored rollout is one chunk)
        self._n_held = 0
        # Records with rows held (a record split by the last cut counts): the loop steps the next rollout spans
        # so far, the horizon of a stream played throughout.
        self._window = 0
        self._horizon_log: list[tuple[int, int, int]] = []  # per update: (window, distinct streams, transitions)
        self._fast_path = proof.FastPath("ppo")

    @classmethod
    def _algo_for(cls, config: Any) -> AlgoName:
        return "ppo" if isinstance(config, PPOConfig) else "a2c"

    @classmethod
    def _config_from_dict(cls, algo: str, data: dict[str, Any]) -> Any:
        # Learners saved before adam_impl existed trained with torch's default kernel: keep their rounding.
        data = {"adam_impl": "for-loop", **data}
        if algo == "ppo":
            return config_from_dict(PPOConfig, data)
        # A2C saved before normalize_advantage_over_rollout existed trained without it: keep its behaviour.
        return config_from_dict(A2CConfig, {"normalize_advantage_over_rollout": False, **data})

    def _build_model(self) -> BaseAlgorithm:
        cfg = self._config
        arch = list(cfg.net_arch)
        policy_kwargs: dict[str, Any] = {"net_arch": {"pi": arch, "vf": list(arch)}}
        kernel = adam_kwargs(cfg.adam_impl)
        if kernel and not (isinstance(cfg, A2CConfig) and cfg.use_rms_prop):
            # An ActorCriticPolicy gives its Adam eps=1e-5 only when no optimizer_kwargs are passed: keep it.
            policy_kwargs["optimizer_kwargs"] = {"eps": 1e-5, **kernel}
        common: dict[str, Any] = {
            "learning_rate": cfg.learning_rate,
            "n_steps": cfg.n_steps,
            "gamma": cfg.gamma,
            "gae_lambda": cfg.gae_lambda,
            "ent_coef": cfg.ent_coef,
            "vf_coef": cfg.vf_coef,
            "max_grad_norm": cfg.max_grad_norm,
            "normalize_advantage": cfg.normalize_advantage,
            # net_arch in dict form = separate policy and value MLPs of these widths
            "policy_kwargs": policy_kwargs,
        }
        if isinstance(cfg, PPOConfig):
            extra = {"batch_size": cfg.batch_size, "n_epochs": cfg.n_epochs, "clip_range": cfg.clip_range}
            return build_sb3_algorithm(PPO, self._observation_space, self._action_space, self._device, common | extra)
        extra = {
            "use_rms_prop": cfg.use_rms_prop,
            "rms_prop_eps": cfg.rms_prop_eps,
            # Full batch: SB3's per-step normalisation is over the rollout.  Minibatches: _train standardises.
            "normalize_advantage": cfg.normalize_advantage
            or (cfg.normalize_advantage_over_rollout and cfg.minibatch_size is None),
        }
        return build_sb3_algorithm(A2C, self._observation_space, self._action_space, self._device, common | extra)

    # ------------------------------------------------------------------ loop interface

    @property
    def model(self) -> OnPolicyAlgorithm:
        """The wrapped SB3 PPO/A2C object."""
        return self._model

    @property
    def n_buffered(self) -> int:
        """Transitions held for the next update."""
        return self._n_held

    def act(self, obs_rows: npt.ArrayLike, stream_ids: npt.ArrayLike) -> ActionRows:
        if self._pending is not None:
            raise RptError(f"{self._describe()}: act() called twice without record() in between")
        obs = self._check_obs_rows(obs_rows, "act() observations")
        ids = self._check_stream_ids(stream_ids, obs.shape[0])
        obs_n = self._normalize_for_training(obs)
        # One batched forward; SB3 samples the actions from torch's global generator -> learner's state.
        with self._rng.active(torch_rng=True, numpy_rng=False), torch.no_grad():
            if self._discrete:
                actions_t, values_t, log_probs_t = categorical_forward(self._policy, self._to_tensor(obs_n))
            else:
                actions_t, values_t, log_probs_t = self._policy(self._to_tensor(obs_n))
        actions = actions_t.cpu().numpy()
        self._pending = _PendingAct(ids, obs_n, actions, values_t.flatten().cpu().numpy(), log_probs_t.cpu().numpy())
        return self._env_actions(actions)

    def record(
        self,
        rewards: npt.ArrayLike,
        next_obs: npt.ArrayLike,
        terminated: npt.ArrayLike,
        truncated: npt.ArrayLike,
    ) -> None:
        pending = self._pending
        if pending is None:
            raise RptError(f"{self._describe()}: record() called without a preceding act()")
        k = pending.stream_ids.shape[0]
        rew, nxt, term, trunc = self._check_transitions(k, rewards, next_obs, terminated, truncated)
        nxt = nxt.copy()  # kept in the rollout chunk: must not alias the caller's array
        bootstrap = trunc & ~term
        if bootstrap.any():
            rows = np.flatnonzero(bootstrap)
            with torch.no_grad():
                final_values = self._policy.predict_values(self._to_tensor(self._normalize_frozen(nxt[rows])))
            # SB3's arithmetic: reward += gamma * V(final obs), in float32 (torch scalar multiply).
            rew[rows] = rew[rows] + (self._config.gamma * final_values.flatten()).cpu().numpy()
        self._chunks.append(
            _Chunk(
                pending.stream_ids,
                pending.obs,
                pending.actions,
                pending.values,
                pending.log_probs,
                rew,
                term | trunc,
                nxt,
            )
        )
        self._pending = None
        self._n_held += k
        self._agent_steps += k
        self._window += 1

    def maybe_update(self, env_steps: int | None = None) -> UpdateStats | None:
        if self._pending is not None:
            raise RptError(f"{self._describe()}: maybe_update() called between act() and record()")
        stats = None
        # One update per n_steps held: more than one only where a single record brings n_steps rows or more.
        while self._n_held >= self._config.n_steps:
            stats = self._update(env_steps)
        return stats

    def _update(self, env_steps: int | None) -> UpdateStats:
        """One update on the first ``n_steps`` held transitions (:meth:`_take_rollout`)."""
        cfg = self._config
        batch, gae = self._take_rollout()
        n = batch.stream_ids.shape[0]
        if isinstance(cfg, PPOConfig) and cfg.fast_update:
            # The same draws RolloutBuffer.get makes in PPO.train(), one permutation per epoch, from the learner's
            # numpy state without swapping it into numpy's global generator (``own_numpy``).
            numpy_rng = self._rng.own_numpy()
            orders = [numpy_rng.permutation(n) for _ in range(cfg.n_epochs)]
            stats = self._ppo_update(batch, gae, cfg, orders)
        else:
            with (
                self._rng.active(torch_rng=True, numpy_rng=True),
                captured_grad_norms(self._diagnostics) as norms,
                direct_optimizer_steps(self._policy.optimizer),
            ):
                stats = self._train(batch, gae)
            if norms:
                stats.update(grad_norm=float(torch.stack(norms).mean()), n_gradient_steps=float(len(norms)))
            self._policy.set_training_mode(False)
        self._n_updates += 1
        stats.update(n_samples=float(n), agent_steps=float(self._agent_steps), n_updates=float(self._n_updates))
        self._check_finite(stats)
        if self._diagnostics:
            self._records.append(self._record(env_steps, batch, gae, stats))
        return stats

    def _record(self, env_steps: int | None, batch: _Chunk, gae: GaeResult, stats: UpdateStats) -> UpdateRecord:
        """The update's row of updates.csv: SB3's own metrics (PPO.train() and A2C.train() name the policy loss
        differently), the explained variance of the rollout's act-time values against its λ-returns computed as
        SB3's train() computes it, and the horizon this rollout had."""
        window, streams, transitions = self._horizon_log[-1]
        policy_loss = stats.get("policy_gradient_loss", stats.get("policy_loss"))
        grad_norm = stats.get("grad_norm")
        return UpdateRecord(
            env_steps=env_steps,
            own_steps=self._agent_steps,
            update=self._n_updates,
            gradient_steps=int(stats.get("n_gradient_steps", 1)),
            learning_rate=float(self._policy.optimizer.param_groups[0]["lr"]),
            grad_norm=None if grad_norm is None else float(grad_norm),
            policy_loss=None if policy_loss is None else float(policy_loss),
            value_loss=float(stats["value_loss"]),
            entropy=-float(stats["entropy_loss"]),
            approx_kl=float(stats["approx_kl"]) if self._algo == "ppo" else None,
            clip_fraction=float(stats["clip_fraction"]) if self._algo == "ppo" else None,
            explained_variance=float(explained_variance(batch.values, gae.returns)),
            transitions=transitions,
            horizon=window,
            streams=streams,
            steps_per_stream=transitions / streams,
        )

    def _take_rollout(self) -> tuple[_Chunk, GaeResult]:
        """The first ``n_steps`` held transitions in insertion order and their GAE; the rest stay held.

        Rows past the cut keep their act-time values and log-probabilities, as any held row: those of the policy
        that acted, which for them is the one before this update (in the loop, which asks after every record,
        they are part of one record's rows, each its stream's first row of the next rollout; PPO's probability
        ratio for them starts away from 1 and is clipped as any other).  The cut needs no bookkeeping per stream:
        a record's rows are of distinct streams (``_check_stream_ids``), so each stream's rows before the cut are
        a prefix of its chain.  Its last row there bootstraps from V(next obs) with the pre-update value net
        (:meth:`_advantages`), and its next row, held, opens its chain in the next rollout.
        """
        n_steps = self._config.n_steps
        taken: list[_Chunk] = []
        need, split = n_steps, False
        while need:
            chunk = self._chunks[0]
            k = chunk.stream_ids.shape[0]
            if k <= need:
                taken.append(self._chunks.pop(0))
                need -= k
            else:
                taken.append(_Chunk._make(field[:need] for field in chunk))
                self._chunks[0] = _Chunk._make(field[need:] for field in chunk)
                need, split = 0, True
        # One concatenation per field (fresh arrays, as a whole-buffer rollout had them).
        batch = _Chunk._make(map(np.concatenate, zip(*taken, strict=True)))
        self._n_held -= n_steps
        # Loop steps this rollout spans: the records held less those wholly past the cut (a record split by the
        # cut counts in this rollout and in the next).
        beyond = len(self._chunks)
        streams = int(np.unique(batch.stream_ids).size)
        self._horizon_log.append((self._window - beyond + int(split), streams, n_steps))
        self._window = beyond
        return batch, self._advantages(batch)

    @property
    def horizon_stats(self) -> dict[str, float | int]:
        """The rollout horizon this learner actually had, over its updates so far.

        ``horizon_*``: loop steps whose transitions are in one rollout (a step split by an update cut counts in
        both rollouts), the consecutive own steps that a stream it played throughout contributes to one rollout
        (GAE's lookahead before the cut bootstraps); ``streams_mean``: distinct streams per rollout;
        ``steps_per_stream_*``: transitions per distinct stream per rollout (mean, and the least and most of one
        update); ``transitions_*``: rollout sizes (``n_steps`` at every update since rollouts are cut at exactly
        ``n_steps``; a learner restored from a checkpoint made before that may have logged larger ones),
        ``transitions_per_update`` the ``n_steps`` every rollout is cut at.
        """
        if not self._horizon_log:
            return {"updates": 0}
        log = np.asarray(self._horizon_log, dtype=np.float64)
        per_stream = log[:, 2] / log[:, 1]
        return {
            "updates": len(self._horizon_log),
            "horizon_mean": round(float(log[:, 0].mean()), 3),
            "horizon_min": int(log[:, 0].min()),
            "horizon_max": int(log[:, 0].max()),
            "streams_mean": round(float(log[:, 1].mean()), 3),
            "steps_per_stream_mean": round(float(per_stream.mean()), 3),
            "steps_per_stream_min": round(float(per_stream.min()), 3),
            "steps_per_stream_max": round(float(per_stream.max()), 3),
            "transitions_min": int(log[:, 2].min()),
            "transitions_max": int(log[:, 2].max()),
            "transitions_per_update": int(self._config.n_steps),
        }

    def predict(self, obs: npt.ArrayLike, deterministic: bool = True) -> ActionRows:
        rows, single = self._as_eval_obs(obs)
        obs_t = self._to_tensor(self._normalize_frozen(rows))
        with self._eval_rng.active(torch_rng=not deterministic, numpy_rng=False), torch.no_grad():
            if self._discrete:
                actions = categorical_actions(self._policy, obs_t, deterministic)
            else:
                actions = self._policy.get_distribution(obs_t).get_actions(deterministic=deterministic)
        out = self._env_actions(actions.reshape((-1, *self._action_shape)).cpu().numpy())
        return out[0] if single else out

    # ------------------------------------------------------------------ internals

    def _env_actions(self, actions: npt.NDArray[Any]) -> ActionRows:
        if self._discrete:
            return actions.copy()
        box = cast(spaces.Box, self._action_space)  # checked at construction
        if self._policy.squash_output:
            return self._policy.unscale_action(actions)
        # Gaussian samples are unbounded: the env gets them clipped, the buffer keeps the raw sample.
        return np.clip(actions, box.low, box.high)

    def _concat(self) -> _Chunk:
        # The chunks' fields side by side (zip of the named tuples), one concatenation per field.
        return _Chunk._make(map(np.concatenate, zip(*self._chunks, strict=True)))

    def _values_of(self, raw_obs: Float32Array) -> Float32Array:
        obs = self._to_tensor(self._normalize_frozen(raw_obs))
        chains = _actor_critic_chains(self._policy)
        with torch.no_grad():
            # predict_values' kernels (nn.Linear on a 2-D batch is addmm; nn.Tanh is tanh) without module calls,
            # where the critic is a dense chain, as categorical_forward runs them.
            values = densegrad.output(chains.critic, obs) if chains is not None else self._policy.predict_values(obs)
        return values.flatten().cpu().numpy()

    def _advantages(self, batch: _Chunk) -> GaeResult:
        succ = stream_successors(batch.stream_ids)
        cut = (succ < 0) & ~batch.episode_ends
        bootstrap = np.zeros(batch.stream_ids.shape[0], dtype=np.float32)
        if cut.any():
            # Pre-update value net: the update has not run yet.
            bootstrap[cut] = self._values_of(batch.next_obs[cut])
        return compute_rotation_gae(
            batch.stream_ids,
            batch.rewards,
            batch.values,
            batch.episode_ends,
            bootstrap,
            self._config.gamma,
            self._config.gae_lambda,
        )

    def _rollout_buffer(self, batch: _Chunk, gae: GaeResult, rows: npt.NDArray[np.int64] | None) -> RolloutBuffer:
        """An SB3 RolloutBuffer (n_envs=1) holding ``rows`` of the batch (all rows when None)."""
        sel = slice(None) if rows is None else rows
        n = batch.stream_ids.shape[0] if rows is None else rows.shape[0]
        buffer = RolloutBuffer(
            n,
            self._observation_space,
            self._action_space,
            device=self._device,
            gae_lambda=self._config.gae_lambda,
            gamma=self._config.gamma,
            n_envs=1,
        )
        starts = _episode_starts(batch.stream_ids, batch.episode_ends)
        # Shapes (n, n_envs=1, ...) as RolloutBuffer.add() would have written them, row by row.
        buffer.observations[:] = batch.obs[sel].reshape(buffer.observations.shape)
        buffer.actions[:] = batch.actions[sel].reshape(buffer.actions.shape)
        buffer.rewards[:] = batch.rewards[sel].reshape(n, 1)
        buffer.episode_starts[:] = starts[sel].reshape(n, 1)
        buffer.values[:] = batch.values[sel].reshape(n, 1)
        buffer.log_probs[:] = batch.log_probs[sel].reshape(n, 1)
        buffer.advantages[:] = gae.advantages[sel].reshape(n, 1)
        buffer.returns[:] = gae.returns[sel].reshape(n, 1)
        buffer.pos = n
        buffer.full = True
        return buffer

    def _train(self, batch: _Chunk, gae: GaeResult) -> UpdateStats:
        """An update through SB3's rollout buffer: A2C's steps (:meth:`_a2c_step`), or for PPO with
        ``fast_update`` off SB3's own ``PPO.train()``, the reference rpt's PPO update is tested against."""
        model = self._model
        # Private SB3 field (see SB3_PRIVATE_FIELDS): constant schedules are evaluated at progress 1.0.
        model._current_progress_remaining = 1.0
        cfg = self._config
        if isinstance(cfg, PPOConfig):
            model.rollout_buffer = self._rollout_buffer(batch, gae, None)
            model.train()
            return read_logger(model)
        if cfg.minibatch_size is None:
            # One full-batch step: SB3's own normalisation (normalize_advantage) is then over the rollout.
            model.rollout_buffer = self._rollout_buffer(batch, gae, None)
            return self._a2c_step(cfg, normalize=bool(cast(A2C, model).normalize_advantage))
        n = batch.stream_ids.shape[0]
        if cfg.normalize_advantage_over_rollout:
            gae = GaeResult(standardize_over_rollout(gae.advantages), gae.returns)
        # Numpy's global generator holds the learner's state here (inside its RNG context).
        order = np.random.permutation(n)  # noqa: NPY002
        collected: list[UpdateStats] = []
        for start in range(0, n, cfg.minibatch_size):
            model.rollout_buffer = self._rollout_buffer(batch, gae, order[start : start + cfg.minibatch_size])
            collected.append(self._a2c_step(cfg, normalize=cfg.normalize_advantage))
        stats = {key: float(np.mean([s[key] for s in collected])) for key in collected[0]}
        stats["n_gradient_steps"] = float(len(collected))
        return stats

    def _a2c_step(self, cfg: A2CConfig, *, normalize: bool) -> UpdateStats:
        """One A2C gradient step on the model's rollout buffer, as ``A2C.train()`` makes it, with the loss of
        :func:`losses.a2c_loss`: the buffer's one full batch (``get`` draws its order from numpy's global
        generator), SB3's distribution (``evaluate_actions``), autograd, the norm clip and the optimiser's step.
        Returns the figures ``A2C.train()`` logs."""
        model, policy = self._model, self._policy
        policy.set_training_mode(True)
        lr = float(policy.optimizer.param_groups[0]["lr"])
        for data in model.rollout_buffer.get(batch_size=None):
            actions = data.actions
            if isinstance(self._action_space, spaces.Discrete):
                actions = actions.long().flatten()
            values, log_prob, entropy = policy.evaluate_actions(data.observations, actions)
            out = losses.a2c_loss(
                log_prob, entropy, values.flatten(), data.advantages, data.returns, cfg, normalize_advantage=normalize
            )
            policy.optimizer.zero_grad()
            out.loss.backward()
            torch.nn.utils.clip_grad_norm_(policy.parameters(), cfg.max_grad_norm)
            policy.optimizer.step()
        buffer = model.rollout_buffer
        # Private SB3 field (see SB3_PRIVATE_FIELDS): A2C.train() counts its steps here.
        model._n_updates += 1
        stats = {
            "learning_rate": lr,
            "n_updates": float(model._n_updates),
            "explained_variance": float(explained_variance(buffer.values.flatten(), buffer.returns.flatten())),
            "entropy_loss": float(out.entropy_loss.item()),
            "policy_loss": float(out.policy_loss.item()),
            "value_loss": float(out.value_loss.item()),
        }
        log_std = getattr(policy, "log_std", None)
        if isinstance(log_std, torch.Tensor):
            stats["std"] = float(torch.exp(log_std).mean().item())
        return stats

    def _ppo_update(
        self, batch: _Chunk, gae: GaeResult, cfg: PPOConfig, orders: list[npt.NDArray[np.int64]]
    ) -> UpdateStats:
        """PPO's clipped update with the loss of :func:`losses.ppo_loss` (SB3's arithmetic, op for op) and SB3's
        minibatching, without SB3's per-minibatch overhead (buffer sample conversion, per-step logging syncs).

        Mirrors ``PPO.train()`` for constant schedules, no value clipping and no target KL: the minibatch orders
        are the per-epoch permutations ``RolloutBuffer.get`` would draw (drawn beforehand, in ``orders``), the
        loss, its gradient by autograd, the gradient-norm clip and the policy's Adam step (:meth:`_ppo_epochs`). A
        discrete policy of plain MLPs takes the C++ steps (:meth:`_cpp_epochs`) where :func:`proof.choose` finds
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
            self._cpp_epochs(fields, orders, cfg) if discrete else None,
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

    def _cpp_epochs(
        self, fields: Sequence[torch.Tensor], orders: list[npt.NDArray[np.int64]], cfg: PPOConfig
    ) -> Callable[[], tuple[list[torch.Tensor], list[torch.Tensor]]] | None:
        """:meth:`_ppo_epochs` by the C++ steps, as a call to make, or None where they cannot take it: no C++ steps,
        a policy that is not plain MLPs on a flat observation, tensors of other types, an Adam that is not a plain
        fused one with its state (a fresh optimiser has none before its first step)."""
        policy = self._policy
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

    def _minibatch_loss(
        self,
        obs: torch.Tensor,
        actions: torch.Tensor,
        old_log_prob: torch.Tensor,
        advantages: torch.Tensor,
        returns: torch.Tensor,
        cfg: PPOConfig,
        discrete: bool,
    ) -> losses.PPOLoss:
        """One minibatch's loss (:func:`losses.ppo_loss`) through SB3's modules, recorded for autograd: a discrete
        policy's terms by :func:`losses.categorical` from its raw logits, any other by SB3's distribution
        (``evaluate_actions``)."""
        policy = self._policy
        if not discrete:
            values, log_prob, entropy = policy.evaluate_actions(obs, actions)
            return losses.ppo_loss(log_prob, entropy, values.flatten(), old_log_prob, advantages, returns, cfg)
        features = policy.extract_features(obs)
        # As ActorCriticPolicy.evaluate_actions: one shared extractor, or one per network.
        pi_features, vf_features = features if isinstance(features, tuple) else (features, features)
        latent_pi = policy.mlp_extractor.forward_actor(pi_features)
        latent_vf = policy.mlp_extractor.forward_critic(vf_features)
        raw, values = policy.action_net(latent_pi), policy.value_net(latent_vf)
        dist = losses.categorical(raw, actions)
        return losses.ppo_loss(dist.log_prob, dist.entropy, values.flatten(), old_log_prob, advantages, returns, cfg)

    # ------------------------------------------------------------------ state

    def _has_pending_act(self) -> bool:
        return self._pending is not None

    def _extra_state(self) -> dict[str, Any]:
        if self._chunks:
            batch = self._concat()
            rollout = {f: getattr(batch, f).copy() for f in _CHUNK_FIELDS}
        else:
            rollout = None
        return {"rollout": rollout, "horizon": {"window": self._window, "log": list(self._horizon_log)}}

    def _restore_extra_state(self, state: LearnerState) -> None:
        horizon = state.get("horizon") or {"window": 0, "log": []}  # absent in checkpoints made before it
        self._window = int(horizon["window"])
        self._horizon_log = [(int(w), int(s), int(n)) for w, s, n in horizon["log"]]
        rollout = state.get("rollout")
        if rollout is None:
            self._chunks, self._n_held = [], 0
            return
        chunk = _Chunk._make(np.array(rollout[f]) for f in _CHUNK_FIELDS)
        if chunk.obs.shape[1:] != self._obs_shape:
            raise RptError(
                f"{self._describe()}: saved rollout observations have shape {chunk.obs.shape[1:]}, "
                f"this learner expects {self._obs_shape}"
            )
        # One chunk for the held records: the next cut falls past it (it holds fewer than n_steps rows), so the
        # records' boundaries inside it are not needed (``_window`` counts them).
        self._chunks = [chunk]
        self._n_held = int(chunk.stream_ids.shape[0])


def _episode_starts(stream_ids: StreamIds, episode_ends: npt.NDArray[np.bool_]) -> Float32Array:
    """1.0 where a transition opens a segment in this batch: first of its stream, or after an episode end."""
    n = stream_ids.shape[0]
    succ = stream_successors(stream_ids)
    starts = np.ones(n, dtype=np.float32)
    has_succ = succ >= 0
    starts[succ[has_succ]] = episode_ends[has_succ].astype(np.float32)
    return starts


def _check_action_space(action_space: spaces.Space[Any], config: Any, slot: str) -> None:
    algo = "PPO" if isinstance(config, PPOConfig) else "A2C"
    where = f" for slot {slot!r}" if slot else ""
    if isinstance(action_space, spaces.Discrete):
        if int(action_space.start) != 0:
            raise RptError(
                f"{algo} learner{where}: Discrete action spaces must start at 0; got {action_space} "
                "(shift the actions in the env wrapper)"
            )
        return
    if isinstance(action_space, spaces.Box):
        if not (np.all(np.isfinite(action_space.low)) and np.all(np.isfinite(action_space.high))):
            raise RptError(f"{algo} learner{where}: Box actions need finite bounds; got {action_space}")
        return
    raise RptError(f"{algo} learner{where}: action space must be Discrete or Box; got {action_space}")
