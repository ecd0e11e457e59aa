"""RunningStandardScaler: hand-computed oracle, parallel merge, clipping, and how learners use it."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from rpt_cli.errors import RptError
from rpt_cli.learners import (
    DQNConfig,
    DQNLearner,
    OnPolicyLearner,
    PPOConfig,
    RunningStandardScaler,
    make_learner,
)


def test_hand_computed_running_statistics_and_output() -> None:
    """Rows [1,10],[3,10] then [5,16]: after the first batch mean [2,10], var [1,0]; after the second
    count 3, mean [3,12], var [(4+0+4)/3, (4+4+16)/3] = [8/3, 8]."""
    scaler = RunningStandardScaler((2,))
    scaler.update(np.array([[1.0, 10.0], [3.0, 10.0]]))
    np.testing.assert_allclose(scaler.mean, [2.0, 10.0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(scaler.var, [1.0, 0.0], rtol=0, atol=1e-12)
    scaler.update(np.array([[5.0, 16.0]]))
    assert scaler.count == 3.0
    np.testing.assert_allclose(scaler.mean, [3.0, 12.0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(scaler.var, [8.0 / 3.0, 8.0], rtol=0, atol=1e-12)
    out = scaler.normalize(np.array([[5.0, 16.0], [3.0, 12.0]]))
    assert out.dtype == np.float32
    expected = [[2.0 / math.sqrt(8.0 / 3.0 + 1e-8), 4.0 / math.sqrt(8.0 + 1e-8)], [0.0, 0.0]]
    np.testing.assert_allclose(out, expected, rtol=1e-6)


def test_initial_statistics_and_clipping() -> None:
    scaler = RunningStandardScaler((1,))
    # Before any update: mean 0, var 1.
    np.testing.assert_allclose(scaler.normalize(np.array([[2.0]])), [[2.0 / math.sqrt(1.0 + 1e-8)]], rtol=1e-6)
    scaler.update(np.array([[1.0]]))  # one row: variance 0
    assert scaler.var[0] == 0.0
    # (x - 1) / sqrt(1e-8) is huge: clipped to ±5; the row itself maps to 0.
    np.testing.assert_array_equal(scaler.normalize(np.array([[1.5], [0.5], [1.0]])), [[5.0], [-5.0], [0.0]])


def test_parallel_merge_equals_statistics_of_all_rows() -> None:
    rng = np.random.default_rng(0)
    scaler = RunningStandardScaler((3,))
    batches = [rng.normal(loc=2.0, scale=3.0, size=(k, 3)) for k in (1, 7, 2, 30, 1, 5)]
    for batch in batches:
        scaler.update(batch)
    everything = np.concatenate(batches)
    np.testing.assert_allclose(scaler.mean, everything.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(scaler.var, everything.var(axis=0), rtol=1e-12)
    assert scaler.count == len(everything)


def test_state_round_trip_and_shape_check() -> None:
    scaler = RunningStandardScaler((2,))
    scaler.update(np.array([[1.0, 2.0], [3.0, 5.0]]))
    other = RunningStandardScaler((2,))
    other.set_state(scaler.get_state())
    np.testing.assert_array_equal(other.mean, scaler.mean)
    np.testing.assert_array_equal(other.var, scaler.var)
    assert other.count == scaler.count
    with pytest.raises(RptError, match="shape"):
        RunningStandardScaler((3,)).set_state(scaler.get_state())


def test_on_policy_buffer_stores_normalised_obs_and_predict_freezes_stats(monkeypatch: pytest.MonkeyPatch) -> None:
    space = gym.spaces.Box(-10.0, 10.0, (2,), np.float32)
    # fast_update=False: the check reads the RolloutBuffer handed to SB3's own train().
    cfg = PPOConfig(n_steps=4, batch_size=2, n_epochs=1, net_arch=(8,), fast_update=False)
    learner = make_learner("ppo", space, gym.spaces.Discrete(2), seed=0, config=cfg)
    scaler = learner.normalizer
    assert scaler is not None
    reference = RunningStandardScaler((2,))
    rows = [np.array([[1.0, 2.0], [3.0, -4.0]], np.float32), np.array([[0.5, 0.0], [7.0, 1.0]], np.float32)]
    expected = []
    for obs in rows:
        learner.act(obs, [0, 1])
        expected.append(reference.update_and_normalize(obs))
        learner.record([0.0, 0.0], obs, [False, False], [False, False])
    np.testing.assert_array_equal(scaler.mean, reference.mean)
    before = scaler.get_state()
    learner.predict(np.array([[100.0, -100.0]], np.float32))
    after = scaler.get_state()
    np.testing.assert_array_equal(before.mean, after.mean)
    assert before.n_samples == after.n_samples == 4.0
    assert isinstance(learner, OnPolicyLearner)
    captured: dict[str, np.ndarray] = {}

    def capture() -> None:
        captured["obs"] = learner.model.rollout_buffer.observations.copy()

    monkeypatch.setattr(learner.model, "train", capture)
    assert learner.maybe_update() is not None
    np.testing.assert_array_equal(captured["obs"].reshape(4, 2), np.concatenate(expected))


def test_replay_buffer_stores_normalised_obs_and_next_obs() -> None:
    space = gym.spaces.Box(-10.0, 10.0, (2,), np.float32)
    cfg = DQNConfig(buffer_size=16, batch_size=2, net_arch=(8,), random_steps=0, learning_starts=100)
    learner = make_learner("dqn", space, gym.spaces.Discrete(3), seed=0, config=cfg)
    assert isinstance(learner, DQNLearner)
    reference = RunningStandardScaler((2,))
    obs = np.array([[1.0, 2.0], [3.0, -4.0], [2.0, 2.0]], np.float32)
    nxt = np.array([[0.0, 1.0], [9.0, 9.0], [2.0, 3.0]], np.float32)
    learner.act(obs, [0, 1, 2])
    stored_obs = reference.update_and_normalize(obs)
    learner.record([1.0, 0.0, 0.0], nxt, [False, True, False], [False, False, True])
    buf = learner.replay_buffer
    np.testing.assert_array_equal(buf.observations[:3, 0], stored_obs)
    np.testing.assert_array_equal(buf.next_observations[:3, 0], reference.normalize(nxt))
    np.testing.assert_array_equal(buf.dones[:3, 0], [0.0, 1.0, 0.0])  # done = terminated only
    np.testing.assert_array_equal(buf.timeouts[:3, 0], [0.0, 0.0, 1.0])
