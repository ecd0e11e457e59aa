"""rpt's own PPO minibatch loop (``PPOConfig.fast_update``) is bit-equal to SB3's ``PPO.train()``.

Two learners with one seed get the same rotating multi-stream data (with terminations, truncations and update
cuts, normalised observations on); one trains with the fast loop, the other with SB3's ``train()``. After
several rollouts every policy tensor and every Adam state tensor must be equal.
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
import torch

from rpt_cli.learners import PPOConfig, make_learner

BOX_ACTIONS = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
DISCRETE_ACTIONS = gym.spaces.Discrete(4)


def drive(fast: bool, normalize_advantage: bool, action_space: gym.Space = DISCRETE_ACTIONS) -> torch.nn.Module:
    cfg = PPOConfig(n_steps=48, batch_size=16, n_epochs=3, net_arch=(32, 32), normalize_advantage=normalize_advantage)
    cfg = dataclasses.replace(cfg, fast_update=fast)
    obs_space = gym.spaces.Box(-10.0, 10.0, (5,), np.float32)
    learner = make_learner("ppo", obs_space, action_space, seed=11, config=cfg)
    rng = np.random.default_rng(0)
    updates = 0
    for _ in range(200):
        streams = np.flatnonzero(rng.random(6) < 0.6)
        if streams.size == 0:
            continue
        obs = rng.normal(size=(streams.size, 5)).astype(np.float32) * 3
        learner.act(obs, streams)
        term = rng.random(streams.size) < 0.05
        trunc = ~term & (rng.random(streams.size) < 0.05)
        learner.record(rng.normal(size=streams.size), rng.normal(size=(streams.size, 5)), term, trunc)
        if learner.maybe_update() is not None:
            updates += 1
    assert updates >= 4
    return learner.model.policy  # type: ignore[no-any-return]


@pytest.mark.parametrize("box", [False, True], ids=["discrete", "box"])
@pytest.mark.parametrize("normalize_advantage", [True, False])
def test_fast_update_is_bit_equal_to_sb3_train(normalize_advantage: bool, box: bool) -> None:
    # Box actions take the autograd path through SB3's Gaussian (raw, unclipped actions in the loss).
    space = BOX_ACTIONS if box else DISCRETE_ACTIONS
    fast = drive(True, normalize_advantage, space)
    slow = drive(False, normalize_advantage, space)
    for (name, a), (_, b) in zip(fast.state_dict().items(), slow.state_dict().items(), strict=True):
        assert torch.equal(a, b), name
    sa, sb = fast.optimizer.state_dict()["state"], slow.optimizer.state_dict()["state"]
    assert sa.keys() == sb.keys()
    for k in sa:
        for field in ("exp_avg", "exp_avg_sq", "step"):
            assert torch.equal(sa[k][field], sb[k][field]), (k, field)


def test_fast_update_changes_the_policy() -> None:
    # Guard against a loop that silently does nothing: the trained net differs from a fresh one.
    cfg = PPOConfig(n_steps=48, batch_size=16, net_arch=(32, 32))
    fresh = make_learner(
        "ppo", gym.spaces.Box(-10.0, 10.0, (5,), np.float32), gym.spaces.Discrete(4), seed=11, config=cfg
    )
    trained = drive(True, True)
    assert any(
        not torch.equal(a, b)
        for a, b in zip(fresh.model.policy.state_dict().values(), trained.state_dict().values(), strict=True)
    )


@pytest.mark.parametrize("share", [False, True])
def test_categorical_forward_is_bit_equal_to_the_policys_forward(share: bool) -> None:
    """rpt's acting path (PPO and A2C members share ActorCriticPolicy) gives SB3's ``policy(obs)`` exactly
    (actions, values, log-probs) and leaves torch's generator in the same state, whatever the row count."""
    from stable_baselines3.common.policies import ActorCriticPolicy

    from rpt_cli.learners.backend.acting import categorical_forward

    torch.manual_seed(0)
    space = gym.spaces.Box(-10.0, 10.0, (5,), np.float32)
    policy = ActorCriticPolicy(space, gym.spaces.Discrete(4), lambda _: 1e-3, net_arch=[32, 32],
                               share_features_extractor=share)  # fmt: skip
    gen = torch.Generator().manual_seed(1)
    for rows in (1, 2, 7, 64, 3):
        obs = torch.randn(rows, 5, generator=gen) * 4
        torch.manual_seed(rows)
        with torch.no_grad():
            theirs = policy(obs)
        after = torch.get_rng_state()
        torch.manual_seed(rows)
        with torch.no_grad():
            ours = categorical_forward(policy, obs)
        assert torch.equal(torch.get_rng_state(), after)
        for name, a, b in zip(("actions", "values", "log_probs"), ours, theirs, strict=True):
            assert a.dtype == b.dtype and a.shape == b.shape and torch.equal(a, b), (name, rows)


@pytest.mark.parametrize("deterministic", [False, True])
@pytest.mark.parametrize("share", [False, True])
def test_categorical_actions_are_bit_equal_to_get_distribution(share: bool, deterministic: bool) -> None:
    """rpt's evaluation path gives ``policy.get_distribution(obs).get_actions(deterministic)`` exactly and draws
    from torch's generator as it does."""
    from stable_baselines3.common.policies import ActorCriticPolicy

    from rpt_cli.learners.backend.acting import categorical_actions

    torch.manual_seed(0)
    space = gym.spaces.Box(-10.0, 10.0, (5,), np.float32)
    policy = ActorCriticPolicy(space, gym.spaces.Discrete(4), lambda _: 1e-3, net_arch=[32, 32],
                               share_features_extractor=share)  # fmt: skip
    gen = torch.Generator().manual_seed(2)
    for rows in (1, 3, 64):
        obs = torch.randn(rows, 5, generator=gen) * 4
        torch.manual_seed(rows)
        with torch.no_grad():
            theirs = policy.get_distribution(obs).get_actions(deterministic=deterministic)
        after = torch.get_rng_state()
        torch.manual_seed(rows)
        with torch.no_grad():
            ours = categorical_actions(policy, obs, deterministic)
        assert torch.equal(torch.get_rng_state(), after)
        assert ours.dtype == theirs.dtype and ours.shape == theirs.shape and torch.equal(ours, theirs), rows
