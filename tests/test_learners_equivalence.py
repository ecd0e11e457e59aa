"""Acceptance check: rpt learners driven by act/record/maybe_update over one env end with exactly the
parameters SB3's own ``learn()`` reaches with the same seed and hyperparameters.

Why the two runs coincide, step by step:

* SB3 seeds torch/numpy with ``set_random_seed(seed)`` before building the policy; the learner builds its
  policy inside its own RNG context whose states are exactly those seeds, so the initial weights match.
* ``learn()`` resets the (Monitor/DummyVecEnv-wrapped) env with ``seed``; the loop below resets the raw env
  with ``seed`` once and without a seed after each episode, as DummyVecEnv does.
* Actions are sampled from torch's global generator (learner: its swapped-in state); PPO/A2C minibatch
  permutations and DQN replay sampling draw from numpy's global generator (learner: its swapped-in state).
* Truncations (Pendulum's 200-step limit) are bootstrapped as SB3 does: ``r += γ·V(final obs)``.
* Adam's kernel: rpt's default is torch's fused kernel (``adam_impl="fused"``); the SB3 side gets the same
  kernel through ``policy_kwargs["optimizer_kwargs"]``, and ``adam_impl="for-loop"`` matches a plain SB3 model.
* DQN uses ``exploration_mode="sb3"``: SB3's warm-up samples ``action_space.sample()`` (space seeded with
  ``seed``) while fewer than ``learning_starts`` steps were taken, then one ``np.random.rand()`` per step
  against a linear ε; train rounds after every ``train_freq`` steps beyond ``learning_starts``; hard target
  copies every ``target_update_interval`` steps (those before learning starts are no-ops in SB3, and rpt
  skips them).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import A2C, DQN, PPO
from stable_baselines3.common.base_class import BaseAlgorithm

from rpt_cli.learners import A2CConfig, DoubleDQN, DQNConfig, Learner, PPOConfig, make_learner

SEED = 3
ARCH = (32, 32)
# rpt's adam_impl -> the optimizer_kwargs an SB3 model needs for the same Adam kernel (None: SB3's default).
ADAM_KERNELS = {"fused": {"fused": True}, "foreach": {"foreach": True}, "for-loop": None}


def _policy_kwargs(net_arch: Any, adam_impl: str, *, actor_critic: bool) -> dict[str, Any]:
    kwargs: dict[str, Any] = {"net_arch": net_arch}
    kernel = ADAM_KERNELS[adam_impl]
    if kernel is not None:
        # SB3's actor-critic Adam has eps=1e-5 when it builds the kwargs itself.
        kwargs["optimizer_kwargs"] = {"eps": 1e-5, **kernel} if actor_critic else kernel
    return kwargs


def _drive(learner: Learner, env_id: str, steps: int, seed: int) -> None:
    env = gym.make(env_id)
    obs, _ = env.reset(seed=seed)
    for _ in range(steps):
        action = learner.act(obs[None], [0])
        next_obs, reward, terminated, truncated, _ = env.step(action[0])
        learner.record([reward], next_obs[None], [terminated], [truncated])
        learner.maybe_update()
        obs = env.reset()[0] if terminated or truncated else next_obs


def _assert_same_parameters(sb3: BaseAlgorithm, learner: Learner, initial: dict[str, torch.Tensor]) -> None:
    ours, theirs = learner.model.policy.state_dict(), sb3.policy.state_dict()
    assert ours.keys() == theirs.keys()
    for key, value in theirs.items():
        assert torch.equal(value, ours[key]), f"parameter {key} differs from SB3's learn()"
    assert any(not torch.equal(initial[k], v) for k, v in ours.items()), "training did not move the parameters"


def _snapshot(learner: Learner) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in learner.model.policy.state_dict().items()}


@pytest.mark.parametrize("adam_impl", ["fused", "for-loop"])
@pytest.mark.parametrize(("env_id", "steps"), [("CartPole-v1", 192), ("Pendulum-v1", 256)])
def test_ppo_matches_sb3_learn_exactly(env_id: str, steps: int, adam_impl: str) -> None:
    """Three (CartPole) / four (Pendulum, Box actions, one truncation) rollouts of 64 steps."""
    sb3 = PPO(
        "MlpPolicy",
        env_id,
        n_steps=64,
        batch_size=32,
        n_epochs=3,
        learning_rate=1e-3,
        gamma=0.99,
        gae_lambda=0.95,
        clip_range=0.2,
        ent_coef=0.015,
        max_grad_norm=0.4,
        policy_kwargs=_policy_kwargs({"pi": list(ARCH), "vf": list(ARCH)}, adam_impl, actor_critic=True),
        seed=SEED,
        device="cpu",
    )
    sb3.learn(steps)
    env = gym.make(env_id)
    cfg = PPOConfig(
        n_steps=64, batch_size=32, n_epochs=3, learning_rate=1e-3, net_arch=ARCH, normalize_obs=False,
        adam_impl=adam_impl,
    )  # fmt: skip
    learner = make_learner("ppo", env.observation_space, env.action_space, seed=SEED, config=cfg)
    initial = _snapshot(learner)
    _drive(learner, env_id, steps, SEED)
    assert learner.n_updates == steps // 64
    _assert_same_parameters(sb3, learner, initial)
    probe = np.stack([env.observation_space.sample() for _ in range(5)])
    np.testing.assert_array_equal(learner.predict(probe), sb3.predict(probe, deterministic=True)[0])


@pytest.mark.parametrize(
    ("sb3_kwargs", "rpt_kwargs"),
    [
        # The paper's framework (rpt's defaults): Adam, advantages standardised over the rollout.  With one
        # full-batch step per rollout SB3's normalize_advantage standardises exactly that rollout.
        ({"use_rms_prop": False, "normalize_advantage": True}, {"adam_impl": "fused"}),
        ({"use_rms_prop": False, "normalize_advantage": True}, {"adam_impl": "for-loop"}),
        # SB3's own A2C defaults: RMSprop, raw advantages.
        ({}, {"use_rms_prop": True, "normalize_advantage_over_rollout": False}),
    ],
    ids=["adam-fused-rollout-normalised", "adam-for-loop-rollout-normalised", "sb3-default-rmsprop"],
)
def test_a2c_matches_sb3_learn_exactly(sb3_kwargs: dict[str, Any], rpt_kwargs: dict[str, Any]) -> None:
    """Twelve rollouts of 8 steps; ``minibatch_size=None`` is SB3's single full-batch step."""
    sb3 = A2C(
        "MlpPolicy",
        "CartPole-v1",
        n_steps=8,
        policy_kwargs=_policy_kwargs(
            {"pi": list(ARCH), "vf": list(ARCH)},
            "for-loop" if sb3_kwargs.get("use_rms_prop", True) else rpt_kwargs["adam_impl"],
            actor_critic=True,
        ),
        seed=SEED,
        device="cpu",
        **sb3_kwargs,
    )
    sb3.learn(96)
    env = gym.make("CartPole-v1")
    # SB3 A2C defaults where the paper sets its own values (lr, lambda, entropy, clip).
    cfg = A2CConfig(
        n_steps=8, minibatch_size=None, net_arch=ARCH, normalize_obs=False,
        learning_rate=7e-4, gae_lambda=1.0, ent_coef=0.0, max_grad_norm=0.5, **rpt_kwargs,
    )  # fmt: skip
    learner = make_learner("a2c", env.observation_space, env.action_space, seed=SEED, config=cfg)
    assert type(learner.model.policy.optimizer) is type(sb3.policy.optimizer)
    initial = _snapshot(learner)
    _drive(learner, "CartPole-v1", 96, SEED)
    assert learner.n_updates == 12
    _assert_same_parameters(sb3, learner, initial)


def _sb3_dqn(algo: type[DQN], adam_impl: str) -> DQN:
    return algo(
        "MlpPolicy",
        "CartPole-v1",
        learning_rate=1e-3,
        buffer_size=1_000,
        learning_starts=100,
        batch_size=32,
        tau=1.0,
        gamma=0.99,
        train_freq=4,
        gradient_steps=1,
        target_update_interval=50,
        exploration_fraction=0.5,
        exploration_initial_eps=1.0,
        exploration_final_eps=0.05,
        max_grad_norm=10,
        policy_kwargs=_policy_kwargs(list(ARCH), adam_impl, actor_critic=False),
        seed=SEED,
        device="cpu",
    )


# SB3's linear ε over exploration_fraction·total_timesteps = 0.5·600 = 300 steps.
SB3_LIKE_DQN = DQNConfig(
    learning_rate=1e-3,
    buffer_size=1_000,
    random_steps=100,
    learning_starts=100,
    batch_size=32,
    tau=1.0,
    gamma=0.99,
    update_interval=4,
    gradient_steps=1,
    target_update_interval=50,
    epsilon_initial=1.0,
    epsilon_final=0.05,
    epsilon_timesteps=300,
    epsilon_schedule="linear",
    loss="huber",
    max_grad_norm=10.0,
    exploration_mode="sb3",
    normalize_obs=False,
    net_arch=ARCH,
)


@pytest.mark.parametrize("adam_impl", ["fused", "for-loop"])
@pytest.mark.parametrize(("algo", "sb3_class"), [("dqn", DQN), ("ddqn", DoubleDQN)])
def test_dqn_matches_sb3_learn_exactly(algo: str, sb3_class: type[DQN], adam_impl: str) -> None:
    """600 steps, learning from step 100, train every 4, target copy every 50.  For DDQN the reference
    is rpt's DoubleDQN subclass trained by SB3's own learn() loop."""
    sb3 = _sb3_dqn(sb3_class, adam_impl)
    sb3.learn(600)
    env = gym.make("CartPole-v1")
    cfg = DQNConfig(**{**SB3_LIKE_DQN.__dict__, "double": algo == "ddqn", "adam_impl": adam_impl})
    learner = make_learner(algo, env.observation_space, env.action_space, seed=SEED, config=cfg)
    initial = _snapshot(learner)
    _drive(learner, "CartPole-v1", 600, SEED)
    assert learner.model._n_updates == sb3._n_updates == (600 - 100) // 4
    _assert_same_parameters(sb3, learner, initial)
