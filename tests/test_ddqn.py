"""DQN/DDQN: hand-computed TD targets, SB3-exact gradient step, ε schedule and own-step accounting."""

from __future__ import annotations

import copy
import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import DQN
from stable_baselines3.common.logger import Logger

from rpt_cli.learners import (
    DoubleDQN,
    DQNConfig,
    DQNLearner,
    dqn,
    dqn_gradient_step,
    epsilon_at,
    make_learner,
)
from rpt_cli.learners.dqn import due_counts, mean_of, sample_batches, update_segments


def _linear(weight: list[list[float]], bias: list[float]) -> torch.nn.Linear:
    layer = torch.nn.Linear(2, 3)
    with torch.no_grad():
        layer.weight.copy_(torch.tensor(weight))
        layer.bias.copy_(torch.tensor(bias))
    return layer


def test_double_target_on_hand_computed_batch() -> None:
    """Online Q(s') = W_on s', target Q(s') = W_t s' + b_t, γ = 0.5.

    s'1 = [1, 0]: online [1, 0, .5] → argmax 0;  target [.5, 1, 2] → max 2, at online argmax .5
    s'2 = [0, 1]: online [0, 1, .5] → argmax 1;  target [1.5, 0, 2] → max 2, at online argmax 0
    s'3 = [0, 0]: online [0, 0, 0] → argmax 0;   target [.5, 0, 0] → max .5, at online argmax .5
    rewards [1, -1, 0], dones [0, 1, 0]:
      DDQN y = [1 + .5·.5, −1, 0 + .5·.5] = [1.25, −1, .25]
      DQN  y = [1 + .5·2,  −1, 0 + .5·.5] = [2, −1, .25]  (differs only where the argmaxes differ)
    """
    online = _linear([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]], [0.0, 0.0, 0.0])
    target = _linear([[0.0, 1.0], [1.0, 0.0], [2.0, 2.0]], [0.5, 0.0, 0.0])
    next_obs = torch.tensor([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    rewards = torch.tensor([[1.0], [-1.0], [0.0]])
    dones = torch.tensor([[0.0], [1.0], [0.0]])
    with torch.no_grad():
        q_online, q_target = online(next_obs), target(next_obs)
    double = dqn.double_dqn_target(q_online, q_target, rewards, dones, 0.5)
    vanilla = dqn.dqn_target(q_target, rewards, dones, 0.5)
    torch.testing.assert_close(double, torch.tensor([[1.25], [-1.0], [0.25]]), rtol=0, atol=0)
    torch.testing.assert_close(vanilla, torch.tensor([[2.0], [-1.0], [0.25]]), rtol=0, atol=0)


def _sb3_dqn_with_data(seed: int, algo: type[DQN] = DQN) -> DQN:
    model = algo(
        "MlpPolicy",
        "CartPole-v1",
        learning_rate=1e-3,
        buffer_size=200,
        batch_size=16,
        policy_kwargs={"net_arch": [16]},
        seed=seed,
        device="cpu",
    )
    model.set_logger(Logger(folder=None, output_formats=[]))
    rng = np.random.default_rng(seed)
    assert model.replay_buffer is not None
    for _ in range(100):
        done = rng.random() < 0.2
        model.replay_buffer.add(
            rng.normal(size=(1, 4)).astype(np.float32),
            rng.normal(size=(1, 4)).astype(np.float32),
            rng.integers(0, 2, size=(1,)),
            rng.normal(size=(1,)).astype(np.float32),
            np.array([done]),
            [{"TimeLimit.truncated": bool(done and rng.random() < 0.5)}],
        )
    # Make the target net differ from the online net so both targets are exercised.
    with torch.no_grad():
        for p in model.q_net_target.parameters():
            p.add_(0.1)
    return model


def _state(model: DQN) -> dict[str, torch.Tensor]:
    return model.policy.state_dict()


def test_gradient_step_reproduces_sb3_dqn_train_exactly() -> None:
    sb3 = _sb3_dqn_with_data(0)
    ours = copy.deepcopy(sb3)
    np.random.seed(11)  # noqa: NPY002 - SB3 samples from numpy's global generator
    sb3.train(gradient_steps=3, batch_size=16)
    np.random.seed(11)  # noqa: NPY002
    assert ours.replay_buffer is not None
    for _ in range(3):
        batch = ours.replay_buffer.sample(16)
        dqn_gradient_step(ours.policy, batch, gamma=ours.gamma, double=False, loss="huber", max_grad_norm=10.0)
    for key, value in _state(sb3).items():
        assert torch.equal(value, _state(ours)[key]), key


def test_double_dqn_subclass_trains_with_the_double_target() -> None:
    sb3 = _sb3_dqn_with_data(1, DoubleDQN)
    ours = copy.deepcopy(sb3)
    vanilla = copy.deepcopy(sb3)
    np.random.seed(3)  # noqa: NPY002
    sb3.train(gradient_steps=2, batch_size=16)
    np.random.seed(3)  # noqa: NPY002
    assert ours.replay_buffer is not None
    for _ in range(2):
        batch = ours.replay_buffer.sample(16)
        dqn_gradient_step(ours.policy, batch, gamma=ours.gamma, double=True, loss="huber", max_grad_norm=10.0)
    np.random.seed(3)  # noqa: NPY002
    DQN.train(vanilla, gradient_steps=2, batch_size=16)
    for key, value in _state(sb3).items():
        assert torch.equal(value, _state(ours)[key]), key
    assert any(not torch.equal(v, _state(vanilla)[k]) for k, v in _state(sb3).items())


@pytest.mark.parametrize("full", [False, True])
def test_sample_batches_are_successive_sb3_samples(full: bool) -> None:
    """One indexing pass gives the same tensors, and leaves numpy's generator where, as n successive
    ``ReplayBuffer.sample`` calls would (a full buffer samples all of it, a partial one up to ``pos``)."""
    model = _sb3_dqn_with_data(4)
    buffer = model.replay_buffer
    assert buffer is not None
    if full:
        for _ in range(150):
            buffer.add(np.ones((1, 4), np.float32), np.ones((1, 4), np.float32), np.array([1]), np.array([0.5]),
                       np.array([False]), [{}])  # fmt: skip
        assert buffer.full
    np.random.seed(21)  # noqa: NPY002
    expected = [buffer.sample(16) for _ in range(5)]
    after = np.random.rand()  # noqa: NPY002
    np.random.seed(21)  # noqa: NPY002
    got = list(sample_batches(buffer, 5, 16))
    assert np.random.rand() == after  # noqa: NPY002
    assert len(got) == 5
    for mine, theirs in zip(got, expected, strict=True):
        for field in ("observations", "actions", "next_observations", "dones", "rewards"):
            a, b = getattr(mine, field), getattr(theirs, field)
            assert a.dtype == b.dtype and a.shape == b.shape and torch.equal(a, b), field
    assert list(sample_batches(buffer, 0, 16)) == []


def test_many_rows_per_update_train_as_one_sample_call_per_step() -> None:
    """k = 6 rows per record -> 6 gradient steps per maybe_update from one batched sample; the same learner
    stepped by hand with one ``buffer.sample`` per gradient step ends with identical weights."""
    cfg = DQNConfig(net_arch=(16,), random_steps=0, learning_starts=30, batch_size=8, buffer_size=100,
                    target_update_interval=4, normalize_obs=False, double=True)  # fmt: skip
    space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    fast = make_learner("ddqn", space, gym.spaces.Discrete(4), seed=5, config=cfg)
    slow = make_learner("ddqn", space, gym.spaces.Discrete(4), seed=5, config=cfg)
    rng = np.random.default_rng(0)
    ids = list(range(6))
    for _ in range(12):
        obs, nxt = rng.normal(size=(6, 3)).astype(np.float32), rng.normal(size=(6, 3)).astype(np.float32)
        rew, term = rng.normal(size=6), rng.random(6) < 0.2
        for learner in (fast, slow):
            learner.act(obs, ids)
            learner.record(rew, nxt, term, np.zeros(6, bool))
        fast.maybe_update()
        assert isinstance(slow, DQNLearner)
        # By hand, what maybe_update did before batched sampling: blends and steps interleaved by count.
        low = max(slow._steps_processed, cfg.learning_starts)
        now = slow.agent_steps
        slow._steps_processed = now
        with slow._rng.active(torch_rng=True, numpy_rng=True):
            for count in range(low + 1, now + 1):
                if count % cfg.target_update_interval == 0:
                    slow._blend_target()
                batch = slow.replay_buffer.sample(cfg.batch_size)
                dqn_gradient_step(slow.model.policy, batch, gamma=cfg.gamma, double=True, loss="mse",
                                  max_grad_norm=None)  # fmt: skip
    assert fast.n_gradient_steps == 72 - 30
    ours, theirs = fast.model.policy.state_dict(), slow.model.policy.state_dict()
    for key, value in theirs.items():
        assert torch.equal(value, ours[key]), key


def test_epsilon_schedules() -> None:
    # Paper / skrl: 0.05 + (0.7 - 0.05) * exp(-t / 600000)
    paper = DQNConfig()
    kw = {
        "initial": paper.epsilon_initial,
        "final": paper.epsilon_final,
        "timesteps": paper.epsilon_timesteps,
        "schedule": paper.epsilon_schedule,
    }
    assert epsilon_at(0, **kw) == pytest.approx(0.7)
    assert epsilon_at(1_024, **kw) == pytest.approx(0.05 + 0.65 * math.exp(-1_024 / 600_000))
    assert epsilon_at(600_000, **kw) == pytest.approx(0.05 + 0.65 / math.e)
    assert epsilon_at(1_200_000, **kw) == pytest.approx(0.05 + 0.65 / math.e**2)
    assert epsilon_at(60_000_000, **kw) == pytest.approx(0.05, abs=1e-12)
    lin = {"initial": 1.0, "final": 0.05, "timesteps": 300, "schedule": "linear"}
    assert [epsilon_at(t, **lin) for t in (0, 150, 300, 1_000)] == pytest.approx([1.0, 0.525, 0.05, 0.05])


def _greedy_one_learner(random_steps: int, learning_starts: int, **extra: object) -> DQNLearner:
    cfg = DQNConfig(
        random_steps=random_steps,
        learning_starts=learning_starts,
        epsilon_initial=0.0,
        epsilon_final=0.0,
        learning_rate=1e-9,
        batch_size=4,
        buffer_size=64,
        net_arch=(),
        normalize_obs=False,
        **extra,  # type: ignore[arg-type]
    )
    learner = make_learner(
        "dqn", gym.spaces.Box(-1.0, 1.0, (2,), np.float32), gym.spaces.Discrete(3), seed=4, config=cfg
    )
    assert isinstance(learner, DQNLearner)
    # net_arch=() makes the Q-network one Linear layer: bias it so the greedy action is always 1.
    layer = learner.model.policy.q_net.q_net[0]
    with torch.no_grad():
        layer.weight.zero_()
        layer.bias.copy_(torch.tensor([0.0, 10.0, 0.0]))
    return learner


def test_random_phase_counts_own_steps_only() -> None:
    learner = _greedy_one_learner(random_steps=6, learning_starts=1_000)
    obs = np.zeros((2, 2), np.float32)
    phases = []
    for _ in range(6):
        # Other members play in between (rotation); nothing reaches this learner then.
        actions = learner.act(obs, [0, 1])
        learner.record([0.0, 0.0], obs, [False, False], [False, False])
        assert learner.maybe_update() is None
        phases.append(actions.tolist())
    random_part = np.array(phases[:3]).ravel()  # own steps 0..5 are random
    assert set(random_part.tolist()) != {1}
    assert phases[3:] == [[1, 1]] * 3  # own steps 6.. are greedy (ε = 0)
    assert learner.agent_steps == 12


def test_learning_starts_update_and_target_intervals_count_own_steps() -> None:
    """k = 3 rows per record: counts 3, 6, 9, 12, 15, 18.  learning_starts 10, update every 2, target
    blend every 4: rounds at counts 12, 14, 16, 18; blends at 12, 16."""
    learner = _greedy_one_learner(random_steps=0, learning_starts=10, update_interval=2, target_update_interval=4)
    obs = np.zeros((3, 2), np.float32)
    seen = []
    for _ in range(6):
        learner.act(obs, [5, 6, 7])
        learner.record([1.0, 0.0, 0.0], obs, [False, True, False], [False, False, False])
        stats = learner.maybe_update()
        seen.append((learner.agent_steps, learner.n_updates, learner.n_gradient_steps, learner.n_target_updates))
        assert (stats is None) == (learner.agent_steps < 12)
    assert seen == [(3, 0, 0, 0), (6, 0, 0, 0), (9, 0, 0, 0), (12, 1, 1, 1), (15, 2, 2, 1), (18, 4, 4, 2)]


def test_dqn_family_refuses_box_actions() -> None:
    from rpt_cli.errors import RptError

    box = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    with pytest.raises(RptError, match=r"Discrete action space; slot 'drone_0' has Box"):
        make_learner("ddqn", box, box, seed=0, slot="drone_0")


def test_due_counts_and_update_segments_by_hand() -> None:
    # Multiples of the interval in (low, now].
    assert due_counts(0, 10, 4) == [4, 8]
    assert due_counts(4, 8, 4) == [8]
    assert due_counts(5, 7, 4) == []
    assert due_counts(3, 3, 1) == []
    # Rounds every 4 own steps (2 gradient steps each), blends every 6, over (0, 12]: counts 4 (round),
    # 6 (blend), 8 (round), 12 (blend, then round). The blend of a count comes before its round.
    blends, rounds = due_counts(0, 12, 6), due_counts(0, 12, 4)
    assert update_segments(blends, rounds, 2) == [(False, 2), (True, 2), (True, 2)]
    # Two blends with no round between leave an empty run; no rounds at all leave only blends.
    assert update_segments([2, 3], [4], 1) == [(False, 0), (True, 0), (True, 1)]
    assert update_segments([5], [], 3) == [(False, 0), (True, 0)]
    assert update_segments([], [1, 2, 3], 1) == [(False, 3)]


def test_mean_of_is_np_mean_bit_for_bit() -> None:
    """The update's logged loss: ``mean_of`` against ``np.mean``, at the lengths where numpy's summation changes
    its order (below 8, pairwise blocks of 8 up to 128, halves above) and values of many magnitudes."""
    rng = np.random.default_rng(0)
    for n in [*range(1, 40), 63, 64, 65, 127, 128, 129, 255, 256, 257, 1000, 4096]:
        for _ in range(20):
            values = (rng.standard_normal(n) * 10.0 ** rng.integers(-8, 9, size=n)).tolist()
            assert mean_of(values) == float(np.mean(values))
    assert mean_of([0.1, 0.2, 0.3]) == float(np.mean([0.1, 0.2, 0.3]))
