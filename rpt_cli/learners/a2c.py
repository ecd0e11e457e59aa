"""A2C (Mnih et al., 2016) on the rollouts of :mod:`onpolicy`, each gradient step SB3's ``A2C.train()``'s.

Read in order: the loss (:func:`a2c_loss`), then :class:`A2CLearner`: the update (:meth:`~A2CLearner._a2c_train`)
takes one step on the rollout or one per minibatch (:meth:`~A2CLearner._a2c_step`). A2C has no C++ steps: what is
here is what trains.

A2C follows the paper's framework (skrl's A2C) by default: Adam, and the advantages standardised once over the whole
rollout (:func:`standardize_over_rollout`) before it is cut into minibatches.
"""

from __future__ import annotations

from typing import Any, ClassVar, NamedTuple, cast

import numpy as np
import numpy.typing as npt
import torch
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3 import A2C
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.utils import explained_variance

from rpt_cli.errors import RptError
from rpt_cli.learners.base import AlgoName, UpdateStats, register_learner
from rpt_cli.learners.hparams import A2CConfig, config_from_dict
from rpt_cli.learners.onpolicy import Float32Array, GaeResult, OnPolicyLearner, _Chunk

ADVANTAGE_STD_EPS = 1e-8
"""Added to the advantages' standard deviation before dividing (SB3's A2C, skrl's A2C)."""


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


@register_learner("a2c")
class A2CLearner(OnPolicyLearner):
    """An A2C member: SB3's actor-critic policy and optimiser, rpt's rollouts (:class:`OnPolicyLearner`).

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

    config_types: ClassVar[tuple[type, ...]] = (A2CConfig,)
    _config: A2CConfig

    @classmethod
    def _algo_for(cls, config: Any) -> AlgoName:
        return "a2c"

    @classmethod
    def _config_from_dict(cls, algo: str, data: dict[str, Any]) -> Any:
        # Learners saved before adam_impl existed trained with torch's default kernel, and before
        # normalize_advantage_over_rollout existed without it: keep their behaviour.
        return config_from_dict(A2CConfig, {"adam_impl": "for-loop", "normalize_advantage_over_rollout": False, **data})

    def _sb3_algorithm(self) -> tuple[type[BaseAlgorithm], dict[str, Any]]:
        cfg = self._config
        return A2C, {
            "use_rms_prop": cfg.use_rms_prop,
            "rms_prop_eps": cfg.rms_prop_eps,
            # Full batch: SB3's per-step normalisation is over the rollout.  Minibatches: _a2c_train standardises.
            "normalize_advantage": cfg.normalize_advantage
            or (cfg.normalize_advantage_over_rollout and cfg.minibatch_size is None),
        }

    def _train_on(self, batch: _Chunk, gae: GaeResult) -> UpdateStats:
        return self._through_sb3(lambda: self._a2c_train(batch, gae))

    def _a2c_train(self, batch: _Chunk, gae: GaeResult) -> UpdateStats:
        """The update through SB3's rollout buffer: one step on the whole rollout, or one per minibatch of a
        shuffled order (:meth:`_a2c_step`)."""
        model = self._model
        # Private SB3 field (see SB3_PRIVATE_FIELDS): constant schedules are evaluated at progress 1.0.
        model._current_progress_remaining = 1.0
        cfg = self._config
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
        :func:`a2c_loss`: the buffer's one full batch (``get`` draws its order from numpy's global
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
            out = a2c_loss(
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
