"""Rotation-correct GAE: hand oracle, bit-equality with SB3 on contiguous data, and the learner's buffer."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3.common.buffers import RolloutBuffer

from rpt_cli.learners import OnPolicyLearner, PPOConfig, compute_rotation_gae, make_learner, stream_successors


def _sb3_gae(
    rewards: np.ndarray,
    values: np.ndarray,
    dones: np.ndarray,
    last_value: float,
    gamma: float,
    gae_lambda: float,
) -> tuple[np.ndarray, np.ndarray]:
    """SB3's own computation for one contiguous stream (n_envs=1): episode_starts[t+1] = dones[t]."""
    n = len(rewards)
    obs_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    buf = RolloutBuffer(n, obs_space, gym.spaces.Discrete(2), device="cpu", gae_lambda=gae_lambda, gamma=gamma)
    starts = np.concatenate([[1.0], dones[:-1].astype(np.float32)])
    for t in range(n):
        buf.add(
            np.zeros((1, 1), np.float32),
            np.zeros((1, 1)),
            np.array([rewards[t]], np.float32),
            np.array([starts[t]], np.float32),
            torch.tensor([values[t]], dtype=torch.float32),
            torch.zeros(1),
        )
    buf.compute_returns_and_advantage(torch.tensor([last_value], dtype=torch.float32), np.array([dones[-1]]))
    return buf.advantages.flatten().copy(), buf.returns.flatten().copy()


def test_stream_successors_follow_insertion_order_per_stream() -> None:
    ids = np.array([7, 3, 7, 11, 3, 7, 11])
    assert stream_successors(ids).tolist() == [2, 4, 5, 6, -1, -1, -1]


def test_hand_computed_gae_over_three_interleaved_streams() -> None:
    """γ = λ = 0.5 (γλ = 0.25) so every number below is exact in float32.

    Insertion order (stream, reward, value, episode end, bootstrap):
      0 A r=1 V=2 -          1 B r=1 V=1 -          2 A r=2 V=4 terminated
      3 C r=1 V=0 -          4 B r=1+γ·2=2 V=1 truncated (V(final obs)=2 folded into r)
      5 A r=1 V=2 cut, V(next)=4 (new episode of A, last in buffer)
      6 C r=0 V=2 cut, V(next)=2
    Bootstrap entries of rows that are not a cut are 99 and must be ignored.

    A: δ5 = 1 + .5·4 − 2 = 1 → A5 = 1;  δ2 = 2 − 4 = −2 → A2 = −2 (termination: no next value);
       δ0 = 1 + .5·V2(4) − 2 = 1 → A0 = 1 + .25·(−2) = 0.5
    B: δ4 = 2 − 1 = 1 → A4 = 1;  δ1 = 1 + .5·V4(1) − 1 = 0.5 → A1 = 0.5 + .25·1 = 0.75
    C: δ6 = 0 + .5·2 − 2 = −1 → A6 = −1;  δ3 = 1 + .5·V6(2) − 0 = 2 → A3 = 2 + .25·(−1) = 1.75
    """
    a, b, c = 7, 3, 11
    ids = [a, b, a, c, b, a, c]
    gamma = 0.5
    rewards = [1.0, 1.0, 2.0, 1.0, 1.0 + gamma * 2.0, 1.0, 0.0]
    values = [2.0, 1.0, 4.0, 0.0, 1.0, 2.0, 2.0]
    ends = [False, False, True, False, True, False, False]
    bootstrap = [99.0, 99.0, 99.0, 99.0, 99.0, 4.0, 2.0]
    result = compute_rotation_gae(ids, rewards, values, ends, bootstrap, gamma=gamma, gae_lambda=0.5)
    expected = np.array([0.5, 0.75, -2.0, 1.75, 1.0, 1.0, -1.0], np.float32)
    np.testing.assert_array_equal(result.advantages, expected)
    np.testing.assert_array_equal(result.returns, expected + np.array(values, np.float32))
    assert result.advantages.dtype == np.float32


def test_streams_do_not_leak_into_each_other() -> None:
    """Changing one stream's data leaves the other streams' advantages untouched."""
    rng = np.random.default_rng(0)
    ids = rng.integers(0, 3, size=40)
    rewards = rng.normal(size=40).astype(np.float32)
    values = rng.normal(size=40).astype(np.float32)
    ends = rng.random(40) < 0.1
    boot = rng.normal(size=40).astype(np.float32)
    base = compute_rotation_gae(ids, rewards, values, ends, boot, 0.99, 0.95).advantages
    changed = rewards.copy()
    changed[ids == 1] += 10.0
    other = compute_rotation_gae(ids, changed, values, ends, boot, 0.99, 0.95).advantages
    np.testing.assert_array_equal(base[ids != 1], other[ids != 1])
    assert not np.array_equal(base[ids == 1], other[ids == 1])


@pytest.mark.parametrize("last_done", [False, True])
def test_contiguous_single_stream_equals_sb3_bit_for_bit(last_done: bool) -> None:
    rng = np.random.default_rng(1)
    n = 64
    rewards = rng.normal(size=n).astype(np.float32)
    values = rng.normal(size=n).astype(np.float32)
    dones = rng.random(n) < 0.15
    dones[-1] = last_done
    last_value = float(rng.normal())
    gamma, lam = 0.99, 0.95
    sb3_adv, sb3_ret = _sb3_gae(rewards, values, dones, last_value, gamma, lam)
    boot = np.zeros(n, np.float32)
    boot[-1] = last_value
    ours = compute_rotation_gae(np.zeros(n, np.int64), rewards, values, dones, boot, gamma, lam)
    np.testing.assert_array_equal(ours.advantages, sb3_adv)
    np.testing.assert_array_equal(ours.returns, sb3_ret)


def test_interleaved_streams_equal_sb3_run_per_stream() -> None:
    """Three streams of different lengths interleaved at random = SB3 on each stream alone, exactly."""
    rng = np.random.default_rng(2)
    lengths = {4: 30, 9: 17, 2: 41}
    ids = np.concatenate([np.full(m, s) for s, m in lengths.items()])
    ids = ids[rng.permutation(ids.size)]
    n = ids.size
    rewards = rng.normal(size=n).astype(np.float32)
    values = rng.normal(size=n).astype(np.float32)
    ends = rng.random(n) < 0.12
    boot = rng.normal(size=n).astype(np.float32)
    ours = compute_rotation_gae(ids, rewards, values, ends, boot, 0.97, 0.9)
    for stream in lengths:
        rows = np.flatnonzero(ids == stream)
        adv, ret = _sb3_gae(rewards[rows], values[rows], ends[rows], float(boot[rows[-1]]), 0.97, 0.9)
        np.testing.assert_array_equal(ours.advantages[rows], adv)
        np.testing.assert_array_equal(ours.returns[rows], ret)


def test_learner_buffer_holds_rotation_correct_gae(monkeypatch: pytest.MonkeyPatch) -> None:
    """Drive a PPO learner with 3 streams that act only on some steps (rotation), with a termination,
    a truncation and the update cut, and check the RolloutBuffer handed to SB3's train() against an
    independent per-stream reference: rewards folded with γ·V(final obs) by the test itself, SB3's own
    GAE per stream, cut streams bootstrapped from V(next obs) of the pre-update net."""
    obs_space = gym.spaces.Box(-2.0, 2.0, (3,), np.float32)
    # fast_update=False: this test inspects the RolloutBuffer handed to SB3's own train().
    cfg = PPOConfig(n_steps=24, batch_size=8, n_epochs=1, net_arch=(16,), normalize_obs=False, fast_update=False)
    learner = make_learner("ppo", obs_space, gym.spaces.Discrete(2), seed=5, config=cfg)
    assert isinstance(learner, OnPolicyLearner)
    rng = np.random.default_rng(3)
    policy = learner.model.policy

    def value(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return policy.predict_values(torch.as_tensor(obs[None], dtype=torch.float32)).flatten().numpy()

    fed: list[dict[str, object]] = []
    captured: dict[str, np.ndarray] = {}
    current = {s: rng.uniform(-1, 1, 3).astype(np.float32) for s in (10, 20, 30)}

    def capture_train() -> None:
        buf = learner.model.rollout_buffer
        captured["adv"] = buf.advantages.flatten().copy()
        captured["values"] = buf.values.flatten().copy()
        captured["ref_cut"] = np.array([value(r["next_obs"])[0] for r in fed])  # pre-update net

    monkeypatch.setattr(learner.model, "train", capture_train)
    # Per step: which streams this member plays (rotation) and episode ends per stream.
    schedule = [
        (10, 20, 30),
        (10, 30),
        (10, 20),
        (20, 30),
        (10, 20, 30),
        (30,),
        (10, 20, 30),
        (10, 20),
        (10, 20, 30),
        (20, 10, 30),
    ]
    terminate_at = {(2, 10)}  # (step, stream)
    truncate_at = {(4, 20)}
    for step, streams in enumerate(schedule):
        obs = np.stack([current[s] for s in streams])
        learner.act(obs, list(streams))
        nxt = rng.uniform(-1, 1, (len(streams), 3)).astype(np.float32)
        rew = rng.normal(size=len(streams)).astype(np.float32)
        term = np.array([(step, s) in terminate_at for s in streams])
        trunc = np.array([(step, s) in truncate_at for s in streams])
        for i, s in enumerate(streams):
            fed.append({"stream": s, "reward": rew[i], "term": term[i], "trunc": trunc[i], "next_obs": nxt[i]})
            current[s] = rng.uniform(-1, 1, 3).astype(np.float32) if term[i] or trunc[i] else nxt[i]
        learner.record(rew, nxt, term, trunc)
        stats = learner.maybe_update()
        if step < len(schedule) - 1:
            assert stats is None
    assert learner.n_updates == 1 and len(fed) == 24
    gamma, lam = cfg.gamma, cfg.gae_lambda
    ids = np.array([r["stream"] for r in fed])
    for stream in (10, 20, 30):
        rows = np.flatnonzero(ids == stream)
        rewards = np.array([fed[i]["reward"] for i in rows], np.float32)
        dones = np.array([bool(fed[i]["term"]) or bool(fed[i]["trunc"]) for i in rows])
        for j, i in enumerate(rows):
            if fed[i]["trunc"] and not fed[i]["term"]:
                rewards[j] += np.float32(gamma) * value(fed[i]["next_obs"])[0]  # type: ignore[arg-type]
        last_value = 0.0 if dones[-1] else float(captured["ref_cut"][rows[-1]])
        adv, _ = _sb3_gae(rewards, captured["values"][rows], dones, last_value, gamma, lam)
        np.testing.assert_allclose(captured["adv"][rows], adv, rtol=1e-5, atol=1e-6)
