"""What PPO and A2C share: their transitions collected over rotating streams and rotation-correct GAE.

Data arrive as rows of many streams (one per env copy × agent slot), only for the episodes this member
plays.  The learner keeps its own buffer of transitions in insertion order with their stream ids and,
once it holds ``n_steps`` transitions in total, updates on exactly the first ``n_steps`` of them (the paper's
rollout size for every method): a member that plays a varying number of streams per loop step (RPT's) would
otherwise overshoot by up to one step's rows.  The rows past the cut stay held, with their act-time values
and log-probabilities as any held row, and open the next rollout: a stream's chain is its rows in insertion
order, so the rows before the cut are a prefix of each stream's chain (its last there is its last in the
rollout) and the rows after it continue the chain in the next rollout.  GAE(λ) then runs per
stream along that stream's transitions in the rollout; a segment ends

* at termination — next value 0;
* at truncation — bootstrapped from V(final observation), folded into the reward as
  ``r + γ·V(final)`` at record time and then treated as an episode end (SB3's own arithmetic, so one
  contiguous stream reproduces SB3's advantages bit for bit);
* at the update cut — the stream's last transition is bootstrapped from V(next observation) computed with
  the pre-update value net.

Streams never leak into each other.  The update (:mod:`ppo`, :mod:`a2c`) takes the rollout and its GAE, and its
minibatches as SB3's ``train()`` would (an SB3 ``RolloutBuffer``, ``n_envs=1``, one row per transition, insertion
order, where it runs through SB3's own code).
"""

from __future__ import annotations

import abc
from collections.abc import Callable
from typing import Any, NamedTuple, cast

import numpy as np
import numpy.typing as npt
import torch
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.utils import explained_variance

from rpt_cli.errors import RptError
from rpt_cli.learners.backend import densegrad, kernels
from rpt_cli.learners.backend.acting import categorical_actions, categorical_forward
from rpt_cli.learners.backend.adam import direct_optimizer_steps
from rpt_cli.learners.backend.ppo_steps import _actor_critic_chains
from rpt_cli.learners.base import (
    ActionRows,
    Learner,
    LearnerState,
    StreamIds,
    UpdateRecord,
    UpdateStats,
    build_sb3_algorithm,
    captured_grad_norms,
)
from rpt_cli.learners.hparams import A2CConfig, PPOConfig, adam_kwargs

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


class OnPolicyLearner(Learner):
    """A PPO or A2C member over rotating, multi-stream data: acting, recording, the rollout cut at ``n_steps`` and
    its GAE. The subclasses (:class:`rpt_cli.learners.ppo.PPOLearner`, :class:`rpt_cli.learners.a2c.A2CLearner`)
    train on it (:meth:`_train_on`)."""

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

    def _build_model(self) -> BaseAlgorithm:
        cfg = self._config
        arch = list(cfg.net_arch)
        policy_kwargs: dict[str, Any] = {"net_arch": {"pi": arch, "vf": list(arch)}}
        kernel = adam_kwargs(cfg.adam_impl)
        if kernel and not getattr(cfg, "use_rms_prop", False):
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
        algo_cls, extra = self._sb3_algorithm()
        return build_sb3_algorithm(algo_cls, self._observation_space, self._action_space, self._device, common | extra)

    @abc.abstractmethod
    def _sb3_algorithm(self) -> tuple[type[BaseAlgorithm], dict[str, Any]]:
        """The SB3 class this learner wraps and its hyperparameters beyond those PPO and A2C share."""

    @abc.abstractmethod
    def _train_on(self, batch: _Chunk, gae: GaeResult) -> UpdateStats:
        """One update on the rollout ``batch`` and its GAE; returns its figures."""

    @property
    def model(self) -> OnPolicyAlgorithm:
        """The wrapped SB3 PPO or A2C object."""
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
        batch, gae = self._take_rollout()
        n = batch.stream_ids.shape[0]
        stats = self._train_on(batch, gae)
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
        a stream's chain is its rows in insertion order, so each stream's rows before the cut are a prefix of it.
        Its last row there bootstraps from V(next obs) with the pre-update value net (:meth:`_advantages`), and its
        next row, held, opens its chain in the next rollout.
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

    def _through_sb3(self, train: Callable[[], UpdateStats]) -> UpdateStats:
        """``train()``, an update through SB3's own code, with this learner's generators swapped in, its optimiser's
        steps by ``optimizer_step`` (the same bits) and, with diagnostics, the gradient norms SB3 drops captured."""
        with (
            self._rng.active(torch_rng=True, numpy_rng=True),
            captured_grad_norms(self._diagnostics) as norms,
            direct_optimizer_steps(self._policy.optimizer),
        ):
            stats = train()
        if norms:
            stats.update(grad_norm=float(torch.stack(norms).mean()), n_gradient_steps=float(len(norms)))
        self._policy.set_training_mode(False)
        return stats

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
