"""DQN (Mnih et al., 2015) and double DQN (van Hasselt et al., 2016): SB3's Q-networks, replay buffer and optimiser,
rpt's own update.

Read in order: the TD targets (:func:`dqn_target`, :func:`double_dqn_target`) and the loss (:func:`q_loss`), one
gradient step on them (:func:`dqn_gradient_step`), then :class:`DQNLearner`, whose update
(:meth:`~DQNLearner.maybe_update`) runs the gradient steps and target blends that fall due
(:meth:`~DQNLearner._stepwise_update`, :meth:`~DQNLearner._blend_target`). That is the whole of what trains: edit
it here, or put a function in place of one, and it is what trains; the C++ steps (``backend/``) run the same update
faster only where they prove, on this code as it is, to give its bits (:mod:`rpt_cli.learners.backend.proof`).

The loss (MSE/Huber), gradient clipping and the double-Q target are options; with ``double=False, loss="huber",
max_grad_norm=10`` it performs exactly the operations of SB3's ``DQN.train()``.  :class:`DoubleDQN` is an SB3
``DQN`` subclass whose ``train()`` uses the double-Q target, so a DDQN checkpoint is an ordinary SB3 DQN zip
(``stable_baselines3.DQN.load``).

Episode ends: the replay buffer stores ``done = terminated`` only, so truncated transitions are
bootstrapped.  SB3 stores ``done = terminated or truncated`` together with a ``timeouts`` flag
(``truncated and not terminated``) and samples ``done * (1 - timeout)``; rpt fills ``timeouts`` the same
way, so the sampled value is ``terminated`` either way.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterator
from typing import Any, ClassVar, NamedTuple, cast

import numpy as np
import numpy.typing as npt
import torch
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3 import DQN
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.utils import polyak_update
from stable_baselines3.dqn.policies import DQNPolicy

from rpt_cli.errors import RptError
from rpt_cli.learners.backend import densegrad, dqn_steps, proof
from rpt_cli.learners.backend.adam import clear_grads, optimizer_step
from rpt_cli.learners.backend.dqn_steps import _q_chains
from rpt_cli.learners.base import (
    ActionRows,
    AlgoName,
    Learner,
    LearnerState,
    UpdateRecord,
    UpdateStats,
    build_sb3_algorithm,
    derived_seed,
    register_learner,
)
from rpt_cli.learners.hparams import DQNConfig, EpsilonSchedule, LossName, adam_kwargs, config_from_dict

_REPLAY_FIELDS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def epsilon_at(
    step: int, *, initial: float, final: float, timesteps: int, schedule: EpsilonSchedule = "exponential"
) -> float:
    """ε for the action after ``step`` own transitions.

    ``"exponential"`` (skrl's shape): ``final + (initial - final) * exp(-step / timesteps)``.
    ``"linear"``: from ``initial`` at step 0 to ``final`` at ``timesteps``, constant afterwards.
    """
    if schedule == "exponential":
        return final + (initial - final) * math.exp(-step / timesteps)
    return initial + min(step / timesteps, 1.0) * (final - initial)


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


def dqn_gradient_step(
    policy: DQNPolicy,
    batch: ReplayBufferSamples,
    *,
    gamma: float,
    double: bool,
    loss: LossName,
    max_grad_norm: float | None,
    diagnostics: list[StepProbe] | None = None,
    measure_norm: bool = False,
) -> float:
    """One optimiser step of the online Q-network on ``batch``; returns the loss value.

    With a ``diagnostics`` list, appends this step's :class:`StepProbe`: references to detached values the step
    computed (:func:`probe_means` reduces them later), so the step itself is unchanged. Its gradient norm is the
    one ``clip_grad_norm_`` returns, or without clipping, if ``measure_norm``, the same norm computed for it.
    """
    discounts: torch.Tensor | float = batch.discounts if batch.discounts is not None else gamma
    with torch.no_grad():
        next_q_target = policy.q_net_target(batch.next_observations)
        if double:
            next_q_online = policy.q_net(batch.next_observations)
            target = double_dqn_target(next_q_online, next_q_target, batch.rewards, batch.dones, discounts)
        else:
            target = dqn_target(next_q_target, batch.rewards, batch.dones, discounts)
    current = torch.gather(policy.q_net(batch.observations), dim=1, index=batch.actions.long())
    value = q_loss(current, target, loss)
    clear_grads(policy.optimizer)
    value.backward()
    norm: torch.Tensor | None = None
    if max_grad_norm is not None:
        norm = torch.nn.utils.clip_grad_norm_(policy.parameters(), max_grad_norm)
    if diagnostics is not None:
        if norm is None and measure_norm:
            # What clip_grad_norm_ computes (torch.nn.utils.get_total_norm on one device and dtype: the 2-norm of
            # the per-tensor 2-norms), bit for bit, without its grouping of the tensors by device and dtype; the
            # optimiser's parameters are those with gradients.
            grads = [q.grad for q in policy.optimizer.param_groups[0]["params"]]
            norm = torch.linalg.vector_norm(torch.stack(torch._foreach_norm(grads)))
        diagnostics.append(StepProbe(current.detach(), target, norm))
    optimizer_step(policy.optimizer)
    return float(value.item())


class StepProbe(NamedTuple):
    """What one DQN gradient step leaves for the diagnostics: no copies, references to tensors it made anyway."""

    current: torch.Tensor
    """Q(s, a) of the replayed actions, detached, (batch, 1)."""
    target: torch.Tensor
    """TD targets, (batch, 1)."""
    norm: torch.Tensor | None
    """The gradient norm before clipping, where it was taken (every step when clipping, else when measured)."""


def probe_means(probes: list[StepProbe], update_of: list[int], n_updates: int) -> npt.NDArray[np.float64]:
    """Per update, ``(mean Q of the replayed actions, mean TD target, mean gradient norm)`` over its gradient steps
    (the norm over those that took one): ``probes`` are the steps of several updates, ``update_of[i]`` the update
    of step ``i``; shape (n_updates, 3).

    Batched over many updates, a handful of torch ops in all rather than a handful per update. Every step's
    minibatch has the same size, so the mean of its steps' means is the update's mean.
    """
    n = len(probes)
    index = np.asarray(update_of, np.int64)
    steps = np.bincount(index, minlength=n_updates).astype(np.float64)
    with torch.no_grad():
        currents = torch.cat([p.current for p in probes]).view(n, -1).mean(dim=1)
        targets = torch.cat([p.target for p in probes]).view(n, -1).mean(dim=1)
        per_step = torch.stack([currents, targets]).cpu().numpy().astype(np.float64)
        measured = [(i, p.norm) for i, p in enumerate(probes) if p.norm is not None]
        norms = torch.stack([norm for _, norm in measured]).cpu().numpy().astype(np.float64)
    q = np.bincount(index, per_step[0], n_updates) / steps
    target = np.bincount(index, per_step[1], n_updates) / steps
    measured_of = index[[i for i, _ in measured]]
    norm = np.bincount(measured_of, norms, n_updates) / np.bincount(measured_of, minlength=n_updates)
    return np.stack([q, target, norm], axis=1)


def due_counts(low: int, now: int, interval: int) -> list[int]:
    """The multiples of ``interval`` in ``(low, now]``: the own-step counts at which something falls due."""
    return list(range((low // interval + 1) * interval, now + 1, interval))


def update_segments(blends: list[int], rounds: list[int], gradient_steps: int) -> list[tuple[bool, int]]:
    """An update's runs of gradient steps that share one target net, as ``(blend first?, steps)``: at each due
    count in order, the target blend (if due) comes before that count's round of ``gradient_steps`` steps (if
    due). The first run has no blend before it; a run may have no steps (two blends with no round between)."""
    segments = [(False, 0)]
    blend_at, round_at = set(blends), set(rounds)
    for count in sorted(blend_at | round_at):
        if count in blend_at:
            segments.append((True, 0))
        if count in round_at:
            blend, steps = segments[-1]
            segments[-1] = (blend, steps + gradient_steps)
    return segments


def mean_of(values: list[float]) -> float:
    """``float(np.mean(values))`` without ``np.mean``'s Python layers: the same float64 sum (``np.add.reduce``, the
    reduction ``np.mean`` makes) divided by the count, so the same bits (``tests/test_ddqn.py``)."""
    if len(values) == 1:  # a sum of one value is that value, and x / 1 is x
        return float(values[0])
    return float(np.add.reduce(values)) / len(values)


def flat_replay(buffer: ReplayBuffer) -> bool:
    """Whether the buffer has the layout :func:`sample_block` draws from: one env column, next observations kept."""
    return buffer.n_envs == 1 and not buffer.optimize_memory_usage


def sample_block(
    buffer: ReplayBuffer, n_batches: int, batch_size: int, random_state: np.random.RandomState | None = None
) -> ReplayBufferSamples | None:
    """The rows of :func:`sample_batches`' minibatches as one block (minibatch ``i`` is rows
    ``i * batch_size`` to ``(i + 1) * batch_size``), or None for a layout it leaves to SB3's sampler.

    The rows are drawn from ``random_state`` where given (a learner's own, ``GlobalRngStream.own_numpy``),
    else from numpy's global generator as SB3 draws them; the same state gives the same rows either way."""
    if n_batches == 0 or not flat_replay(buffer):
        return None
    upper = buffer.buffer_size if buffer.full else buffer.pos
    generator = np.random if random_state is None else random_state
    rows = generator.randint(0, upper, size=n_batches * batch_size)
    done = buffer.dones[rows, 0] * (1 - buffer.timeouts[rows, 0])
    fields = (
        buffer.observations[rows, 0],
        buffer.actions[rows, 0],
        buffer.next_observations[rows, 0],
        done.reshape(-1, 1),
        buffer.rewards[rows, 0].reshape(-1, 1),
    )
    return ReplayBufferSamples(*(torch.as_tensor(field, device=buffer.device) for field in fields))


def sample_batches(buffer: ReplayBuffer, n_batches: int, batch_size: int) -> Iterator[ReplayBufferSamples]:
    """``n_batches`` minibatches, exactly those ``n_batches`` successive ``buffer.sample(batch_size)`` calls
    would return (same draws from numpy's global generator, same tensors), gathered in one indexing pass.

    Valid while nothing is added in between, which holds within one ``maybe_update``.  SB3 draws the
    row indices with one ``np.random.randint(0, upper, size=batch_size)`` per call; successive calls of
    the legacy generator continue one stream, so one call of ``n_batches * batch_size`` draws the same
    indices.  Its per-call draw of environment indices, ``randint(0, n_envs)`` with ``n_envs == 1``,
    consumes nothing from the stream (``tests/test_ddqn.py`` holds both facts).
    """
    if n_batches == 0:
        return iter(())
    block = sample_block(buffer, n_batches, batch_size)
    if block is None:
        # Not a layout this learner builds; fall back to SB3's own sampler, call by call.
        return (buffer.sample(batch_size) for _ in range(n_batches))
    fields = block[:5]  # all but discounts (None: no n-step returns)
    return (ReplayBufferSamples(*(t[i * batch_size : (i + 1) * batch_size] for t in fields)) for i in range(n_batches))


class DoubleDQN(DQN):
    """SB3 DQN whose TD target picks the next action with the online net and scores it with the target net.

    Usable on its own with SB3's ``learn()``; saved files load with ``stable_baselines3.DQN.load``.
    Loss and clipping follow SB3's DQN (Huber, ``max_grad_norm``).
    """

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        self.policy.set_training_mode(True)
        # Protected SB3 method (see SB3_PRIVATE_FIELDS): keeps SB3's learning-rate schedule semantics.
        self._update_learning_rate(self.policy.optimizer)
        buffer = cast(ReplayBuffer, self.replay_buffer)
        step_losses = [
            dqn_gradient_step(
                self.policy,
                # Protected SB3 field (see SB3_PRIVATE_FIELDS): observation normaliser of a VecNormalize env.
                buffer.sample(batch_size, env=self._vec_normalize_env),
                gamma=self.gamma,
                double=True,
                loss="huber",
                max_grad_norm=self.max_grad_norm,
            )
            for _ in range(gradient_steps)
        ]
        # Protected SB3 counter (see SB3_PRIVATE_FIELDS), as DQN.train() keeps it.
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/loss", float(np.mean(step_losses)))


class _PendingAct(NamedTuple):
    obs: npt.NDArray[np.float32]  # normalised rows as fed to the net
    actions: npt.NDArray[np.int64]


@register_learner("dqn", "ddqn")
class DQNLearner(Learner):
    """DQN/DDQN member.  Exploration, learning starts, update and target intervals count own steps."""

    config_types: ClassVar[tuple[type, ...]] = (DQNConfig,)
    _model: DQN
    _config: DQNConfig

    def __init__(
        self,
        observation_space: spaces.Space[Any],
        action_space: spaces.Space[Any],
        *,
        seed: int,
        device: str | torch.device = "cpu",
        config: DQNConfig,
        slot: str = "",
    ) -> None:
        if not isinstance(action_space, spaces.Discrete):
            where = f"slot {slot!r}" if slot else "this slot"
            raise RptError(
                f"DQN-family learners need a Discrete action space; {where} has {action_space}. "
                "Continuous actions need a PPO or A2C learner."
            )
        if int(action_space.start) != 0:
            raise RptError(
                f"DQN learner{f' for slot {slot!r}' if slot else ''}: Discrete action spaces must start at 0; "
                f"got {action_space} (shift the actions in the env wrapper)"
            )
        super().__init__(observation_space, action_space, seed=seed, device=device, config=config, slot=slot)
        self._policy: DQNPolicy = self._model.policy
        self._policy.set_training_mode(False)
        self._buffer = cast(ReplayBuffer, self._model.replay_buffer)
        self._n_actions = int(action_space.n)
        self._pending: _PendingAct | None = None
        # 'rpt' exploration: per-row ε draws and random actions from this learner-owned Generator.
        self._explore_rng = np.random.default_rng(derived_seed(self._seed, 2))
        self._eval_explore_rng = np.random.default_rng(derived_seed(self._seed, 3))
        # 'sb3' exploration: random actions from a private action-space copy seeded like SB3 seeds its own.
        self._sb3_space = copy.deepcopy(action_space)
        self._sb3_space.seed(self._seed)
        # Updates' records whose Q, target and norm means take_update_records() has yet to reduce, with the probes.
        self._probed: list[tuple[UpdateRecord, list[StepProbe]]] = []
        self._steps_processed = 0  # agent_steps already handled by maybe_update()
        self._n_gradient_steps = 0
        self._n_target_updates = 0
        self._native_plan: dqn_steps._NativePlan | None = None

    @classmethod
    def _algo_for(cls, config: Any) -> AlgoName:
        return "ddqn" if config.double else "dqn"

    @classmethod
    def _config_from_dict(cls, algo: str, data: dict[str, Any]) -> Any:
        # Learners saved before adam_impl existed trained with torch's default kernel: keep their rounding.
        return config_from_dict(DQNConfig, {"adam_impl": "for-loop", **data})

    def _build_model(self) -> BaseAlgorithm:
        cfg = self._config
        hyper: dict[str, Any] = {
            "learning_rate": cfg.learning_rate,
            "buffer_size": cfg.buffer_size,
            "learning_starts": cfg.learning_starts,
            "batch_size": cfg.batch_size,
            "tau": cfg.tau,
            "gamma": cfg.gamma,
            "train_freq": cfg.update_interval,
            "gradient_steps": cfg.gradient_steps,
            "target_update_interval": cfg.target_update_interval,
            "exploration_initial_eps": cfg.epsilon_initial,
            "exploration_final_eps": cfg.epsilon_final,
            # SB3 wants a number; infinity never clips (only matters if the zip is trained further by SB3).
            "max_grad_norm": math.inf if cfg.max_grad_norm is None else cfg.max_grad_norm,
            "policy_kwargs": {"net_arch": list(cfg.net_arch)},
        }
        kernel = adam_kwargs(cfg.adam_impl)
        if kernel:
            hyper["policy_kwargs"]["optimizer_kwargs"] = kernel
        algo_cls = DoubleDQN if cfg.double else DQN
        return build_sb3_algorithm(algo_cls, self._observation_space, self._action_space, self._device, hyper)

    # ------------------------------------------------------------------ loop interface

    @property
    def model(self) -> DQN:
        """The wrapped SB3 DQN (or DoubleDQN) object."""
        return self._model

    @property
    def epsilon(self) -> float:
        """ε the next ε-greedy action would use (1.0 while the random phase lasts)."""
        if self._agent_steps < self._config.random_steps:
            return 1.0
        return self._epsilon(self._agent_steps)

    @property
    def n_gradient_steps(self) -> int:
        return self._n_gradient_steps

    @property
    def n_target_updates(self) -> int:
        return self._n_target_updates

    @property
    def replay_buffer(self) -> ReplayBuffer:
        """SB3 replay buffer (normalised observations, ``done = terminated``)."""
        return self._buffer

    def act(self, obs_rows: npt.ArrayLike, stream_ids: npt.ArrayLike) -> ActionRows:
        if self._pending is not None:
            raise RptError(f"{self._describe()}: act() called twice without record() in between")
        obs = self._check_obs_rows(obs_rows, "act() observations")
        k = obs.shape[0]
        # Replay transitions are independent of streams; the ids are only checked for the shared contract.
        self._check_stream_ids(stream_ids, k)
        obs_n = self._normalize_for_training(obs)
        cfg = self._config
        step = self._agent_steps
        if step < cfg.random_steps:
            actions = self._random_actions(k)
        elif cfg.exploration_mode == "rpt":
            explore = self._explore_rng.random(size=(k,)) < self._epsilon(step)
            actions = self._greedy(obs_n) if not explore.all() else np.empty(k, dtype=np.int64)
            n_explore = int(explore.sum())
            if n_explore:
                actions[explore] = self._explore_rng.integers(self._n_actions, size=n_explore)
        else:
            # SB3-compatible: DQN.predict() draws one np.random.rand() for the whole batch.
            with self._rng.active(torch_rng=False, numpy_rng=True):
                draw = float(np.random.rand())  # noqa: NPY002
            actions = self._random_actions(k) if draw < self._epsilon(step) else self._greedy(obs_n)
        self._pending = _PendingAct(obs_n, actions)
        return actions.copy()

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
        k = pending.actions.shape[0]
        rew, nxt, term, trunc = self._check_transitions(k, rewards, next_obs, terminated, truncated)
        self._store(
            pending.obs,
            self._normalize_frozen(nxt),
            pending.actions,
            rew,
            term.astype(np.float32),
            (trunc & ~term).astype(np.float32),
        )
        self._pending = None
        self._agent_steps += k

    def maybe_update(self, env_steps: int | None = None) -> UpdateStats | None:
        if self._pending is not None:
            raise RptError(f"{self._describe()}: maybe_update() called between act() and record()")
        cfg = self._config
        previous, now = self._steps_processed, self._agent_steps
        self._steps_processed = now
        low = max(previous, cfg.learning_starts)
        if now <= low:
            return None
        # Own-step counts in (low, now] at which a target blend / an update round is due.
        blends = due_counts(low, now, cfg.target_update_interval)
        rounds = due_counts(low, now, cfg.update_interval)
        if not blends and not rounds:
            return None
        probes: list[StepProbe] | None = [] if self._diagnostics else None
        chains = _q_chains(self._policy)
        n_steps_due = len(rounds) * cfg.gradient_steps
        segments = update_segments(blends, rounds, cfg.gradient_steps)
        step_losses = proof.choose(
            self._fast_path,
            self,
            dqn_steps.update(self, chains, n_steps_due, segments, probes) if chains is not None else None,
            lambda: self._stepwise_update(segments, probes=probes),
            lambda: self._training_state(probes),
            lambda saved: self._restore_training_state(saved, probes),
        )
        n_rounds = len(rounds)
        n_steps = len(step_losses)
        self._n_gradient_steps += n_steps
        self._n_updates += n_rounds
        # Protected SB3 counter (see SB3_PRIVATE_FIELDS): keep the saved zip's update count truthful.
        self._model._n_updates += n_steps
        epsilon = self.epsilon
        # Public SB3 attribute, so a plain SB3 user of the zip sees the ε in force.
        self._model.exploration_rate = epsilon
        stats: UpdateStats = {
            "epsilon": epsilon,
            "n_gradient_steps": float(n_steps),
            "n_target_updates": float(self._n_target_updates),
            "n_updates": float(self._n_updates),
            "agent_steps": float(now),
        }
        if step_losses:
            stats["loss"] = mean_of(step_losses)
            # The dense chains list the online weights (_weights_to_check's) once.
            self._check_finite(stats, chains.params if chains is not None else None)
            if probes:
                buf = self._buffer
                record = UpdateRecord(
                    env_steps=env_steps,
                    own_steps=now,
                    update=self._n_updates,
                    gradient_steps=n_steps,
                    learning_rate=float(self._policy.optimizer.param_groups[0]["lr"]),
                    grad_norm=None,
                    loss=stats["loss"],
                    epsilon=stats["epsilon"],
                    replay_size=buf.buffer_size if buf.full else buf.pos,
                )
                # Q, target and norm means are filled in when the records are taken, for many updates at once.
                self._probed.append((record, probes))
        return stats

    def take_update_records(self) -> list[UpdateRecord]:
        if self._probed:
            probes = [p for _, update in self._probed for p in update]
            update_of = [i for i, (_, update) in enumerate(self._probed) for _ in update]
            means = probe_means(probes, update_of, len(self._probed))
            for (record, _), (q_mean, target_mean, grad_norm) in zip(self._probed, means.tolist(), strict=True):
                self._records.append(record._replace(q_mean=q_mean, target_mean=target_mean, grad_norm=grad_norm))
            self._probed = []
        return super().take_update_records()

    def seed_eval(self, seed: int) -> None:
        super().seed_eval(seed)
        self._eval_explore_rng = np.random.default_rng([self._seed, int(seed), 3])

    def predict(self, obs: npt.ArrayLike, deterministic: bool = True) -> ActionRows:
        rows, single = self._as_eval_obs(obs)
        actions = self._greedy(self._normalize_frozen(rows))
        if not deterministic:
            # ε-greedy at the current ε, from a generator used for evaluation only.
            explore = self._eval_explore_rng.random(size=actions.shape) < self._epsilon(self._agent_steps)
            actions[explore] = self._eval_explore_rng.integers(self._n_actions, size=int(explore.sum()))
        return actions[0] if single else actions

    # ------------------------------------------------------------------ internals

    def _epsilon(self, step: int) -> float:
        cfg = self._config
        return epsilon_at(
            step,
            initial=cfg.epsilon_initial,
            final=cfg.epsilon_final,
            timesteps=cfg.epsilon_timesteps,
            schedule=cfg.epsilon_schedule,
        )

    def _greedy(self, obs_n: npt.NDArray[np.float32]) -> npt.NDArray[np.int64]:
        chains = _q_chains(self._policy)
        with torch.no_grad():
            obs = self._to_tensor(obs_n)
            # The dense chain runs the q_net's own kernels (addmm, relu) without module calls.
            q_values = densegrad.output(chains.online, obs) if chains is not None else self._policy.q_net(obs)
        return q_values.argmax(dim=1).cpu().numpy()

    def _random_actions(self, k: int) -> npt.NDArray[np.int64]:
        if self._config.exploration_mode == "rpt":
            return self._explore_rng.integers(self._n_actions, size=k)
        # SB3-compatible: one action_space.sample() per row, as SB3's warm-up and ε-branch do.
        return np.array([self._sb3_space.sample() for _ in range(k)], dtype=np.int64)

    def _stepwise_update(self, segments: list[tuple[bool, int]], *, probes: list[StepProbe] | None) -> list[float]:
        """The update's target blends and gradient steps (``segments``, see :func:`update_segments`), one
        :func:`dqn_gradient_step` at a time through SB3's modules and autograd, in training mode, on SB3's replay
        sampling (``sample_batches``), with this learner's generators swapped in."""
        cfg = self._config
        last_step = sum(steps for _, steps in segments)
        step_losses: list[float] = []
        self._policy.set_training_mode(True)
        with self._rng.active(torch_rng=True, numpy_rng=True):
            batches = sample_batches(self._buffer, last_step, cfg.batch_size)
            for blend, steps in segments:
                if blend:
                    self._blend_target()
                for _ in range(steps):
                    step_losses.append(
                        dqn_gradient_step(
                            self._policy,
                            next(batches),
                            gamma=cfg.gamma,
                            double=cfg.double,
                            loss=cfg.loss,
                            max_grad_norm=cfg.max_grad_norm,
                            diagnostics=probes,
                            # Unclipped, the norm costs a pass over the gradients: the update's last step's.
                            measure_norm=len(step_losses) + 1 == last_step,
                        )
                    )
        self._policy.set_training_mode(False)
        return step_losses

    def _training_state(self, probes: list[StepProbe] | None) -> proof.State:
        """What an update changes (:func:`proof.choose` saves, restores and compares it): the Q-networks and the
        optimiser, the generators' states, the blend counter and the probes the update appended."""
        state = proof.module_state(self._policy, self._policy.optimizer)
        state["generators"] = self._rng.get_state()
        state["target updates"] = self._n_target_updates
        state["probes"] = list(probes) if probes is not None else None
        return state

    def _restore_training_state(self, saved: proof.State, probes: list[StepProbe] | None) -> None:
        proof.restore_module_state(self._policy, self._policy.optimizer, saved)
        self._rng.set_state(saved["generators"])
        self._n_target_updates = int(saved["target updates"])
        if probes is not None:
            probes[:] = saved["probes"]

    def _weights_to_check(self) -> list[torch.Tensor]:
        # The online net's: the target net only ever takes blends of online weights that passed this check
        # (and of its own earlier, checked values), so it is finite whenever they are.
        return list(self._policy.q_net.parameters())

    def _blend_target(self) -> None:
        online: list[torch.Tensor] = list(self._policy.q_net.parameters())
        target: list[torch.Tensor] = list(self._policy.q_net_target.parameters())
        if len(online) == len(target) and all(
            p.shape == q.shape and p.dtype == q.dtype for p, q in zip(online, target, strict=True)
        ):
            # SB3's polyak_update (``target.mul_(1 - tau)``, then ``target + tau * online``) as two foreach calls:
            # on the CPU each runs the same per-tensor kernel, so the same bits, without a Python loop.
            with torch.no_grad():
                torch._foreach_mul_(target, 1 - self._config.tau)
                torch._foreach_add_(target, online, alpha=self._config.tau)
        else:
            polyak_update(online, target, self._config.tau)
        # Running statistics (batch norm) are copied, not blended, as SB3 does; empty for MLPs.
        polyak_update(self._model.batch_norm_stats, self._model.batch_norm_stats_target, 1.0)
        self._n_target_updates += 1

    def _store(
        self,
        obs: npt.NDArray[np.float32],
        next_obs: npt.NDArray[np.float32],
        actions: npt.NDArray[np.int64],
        rewards: npt.NDArray[np.float32],
        dones: npt.NDArray[np.float32],
        timeouts: npt.NDArray[np.float32],
    ) -> None:
        """Write k rows into the SB3 replay buffer as k successive ``ReplayBuffer.add`` calls would."""
        buf = self._buffer
        size = buf.buffer_size
        k = obs.shape[0]
        skip = max(0, k - size)  # more rows than capacity: only the last `size` survive, as with add()
        idx = (buf.pos + skip + np.arange(k - skip)) % size
        rows = slice(skip, None)
        buf.observations[idx, 0] = obs[rows]
        buf.next_observations[idx, 0] = next_obs[rows]
        buf.actions[idx, 0] = actions[rows].reshape(-1, buf.action_dim)
        buf.rewards[idx, 0] = rewards[rows]
        buf.dones[idx, 0] = dones[rows]
        buf.timeouts[idx, 0] = timeouts[rows] if buf.handle_timeout_termination else 0.0
        end = buf.pos + k
        if end >= size:
            buf.full = True
        buf.pos = end % size

    # ------------------------------------------------------------------ state

    def _has_pending_act(self) -> bool:
        return self._pending is not None

    def _extra_state(self) -> dict[str, Any]:
        buf = self._buffer
        replay = {name: getattr(buf, name).copy() for name in _REPLAY_FIELDS}
        replay.update(pos=int(buf.pos), full=bool(buf.full))
        return {
            "replay": replay,
            "explore_rng": copy.deepcopy(self._explore_rng.bit_generator.state),
            "eval_explore_rng": copy.deepcopy(self._eval_explore_rng.bit_generator.state),
            "sb3_space_rng": copy.deepcopy(self._sb3_space.np_random.bit_generator.state),
            "offpolicy_counters": {
                "steps_processed": self._steps_processed,
                "n_gradient_steps": self._n_gradient_steps,
                "n_target_updates": self._n_target_updates,
            },
        }

    def _restore_extra_state(self, state: LearnerState) -> None:
        buf = self._buffer
        replay = state["replay"]
        # A policy-only zip kept no replay buffer: the fresh learner's empty one stays.
        if replay is not None:
            for name in _REPLAY_FIELDS:
                saved = np.asarray(replay[name])
                if saved.shape != getattr(buf, name).shape:
                    raise RptError(
                        f"{self._describe()}: saved replay field {name!r} has shape {saved.shape}, this learner's "
                        f"buffer has {getattr(buf, name).shape} (different buffer_size or spaces)"
                    )
                getattr(buf, name)[...] = saved
            buf.pos = int(replay["pos"])
            buf.full = bool(replay["full"])
        self._explore_rng.bit_generator.state = copy.deepcopy(state["explore_rng"])
        self._eval_explore_rng.bit_generator.state = copy.deepcopy(state["eval_explore_rng"])
        self._sb3_space.np_random.bit_generator.state = copy.deepcopy(state["sb3_space_rng"])
        counters = state["offpolicy_counters"]
        self._steps_processed = int(counters["steps_processed"])
        self._n_gradient_steps = int(counters["n_gradient_steps"])
        self._n_target_updates = int(counters["n_target_updates"])
