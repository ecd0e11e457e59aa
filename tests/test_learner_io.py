"""Learner I/O and contracts: SB3-loadable checkpoints, bit-exact resume, RNG isolation, one batched
forward per act, the SB3 private names rpt relies on, factory and input validation."""

from __future__ import annotations

import inspect
import json
import pickle
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import A2C, DQN, PPO

from rpt_cli.errors import RptError
from rpt_cli.learners import (
    SB3_PRIVATE_FIELDS,
    A2CConfig,
    DQNConfig,
    Learner,
    PPOConfig,
    make_learner,
)
from rpt_cli.learners.base import META_ENTRY, NORMALIZER_ENTRY, STATE_ENTRY

OBS = gym.spaces.Box(-3.0, 3.0, (4,), np.float32)
DISCRETE = gym.spaces.Discrete(3)
BOX = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)

SMALL: dict[str, Any] = {
    "ppo": PPOConfig(n_steps=12, batch_size=4, n_epochs=2, net_arch=(16,)),
    "a2c": A2CConfig(n_steps=12, minibatch_size=4, net_arch=(16,)),
    "dqn": DQNConfig(buffer_size=50, batch_size=4, random_steps=5, learning_starts=8, net_arch=(16,)),
    "ddqn": DQNConfig(buffer_size=50, batch_size=4, random_steps=5, learning_starts=8, net_arch=(16,), double=True),
}
SB3_CLASS = {"ppo": PPO, "a2c": A2C, "dqn": DQN, "ddqn": DQN}


class FakeEnv:
    """Deterministic multi-stream data source: k rows per step, occasional episode ends."""

    def __init__(self, seed: int, k: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.k = k
        self.obs = self.rng.normal(size=(k, 4)).astype(np.float32)

    def step(self, learner: Learner) -> Any:
        actions = learner.act(self.obs, np.arange(self.k))
        next_obs = self.rng.normal(size=(self.k, 4)).astype(np.float32)
        rewards = self.rng.normal(size=self.k)
        term = self.rng.random(self.k) < 0.1
        trunc = self.rng.random(self.k) < 0.05
        learner.record(rewards, next_obs, term, trunc)
        self.obs = next_obs
        learner.maybe_update()
        return actions


def _learner(algo: str, seed: int = 0, action_space: gym.Space[Any] = DISCRETE) -> Learner:
    return make_learner(algo, OBS, action_space, seed=seed, config=SMALL[algo], slot="drone_0")


def _params(learner: Learner) -> dict[str, torch.Tensor]:
    return learner.model.policy.state_dict()


@pytest.mark.parametrize("algo", ["ppo", "a2c", "dqn", "ddqn"])
def test_sb3_private_fields_still_exist(algo: str) -> None:
    """Fails loudly when an SB3 upgrade renames or removes a private name rpt touches."""
    model = _learner(algo).model
    names = {type(model).__name__, *(cls.__name__ for cls in type(model).__mro__)}
    for field in SB3_PRIVATE_FIELDS:
        if not names.intersection(field.algorithms):
            continue
        if field.kind == "init-arg":
            params = inspect.signature(type(model).__init__).parameters
            assert field.name in params, f"SB3 {type(model).__name__}.__init__ lost {field.name}: {field.why}"
        elif field.kind == "method":
            assert callable(getattr(model, field.name, None)), f"SB3 lost method {field.name}: {field.why}"
        else:
            assert field.name in vars(model), f"SB3 lost attribute {field.name}: {field.why}"


@pytest.mark.parametrize("algo", ["ppo", "a2c", "dqn", "ddqn"])
def test_saved_zip_loads_with_plain_sb3(algo: str, tmp_path: Path) -> None:
    learner = _learner(algo)
    env = FakeEnv(1, k=3)
    for _ in range(10):
        env.step(learner)
    assert learner.n_updates > 0
    path = learner.save(tmp_path / "member")
    assert path.name == "member.zip"
    with zipfile.ZipFile(path) as archive:
        names = set(archive.namelist())
    assert {META_ENTRY, NORMALIZER_ENTRY, STATE_ENTRY, "data", "policy.pth"} <= names
    model = SB3_CLASS[algo].load(path, device="cpu")
    for key, value in _params(learner).items():
        assert torch.equal(model.policy.state_dict()[key], value), key
    probe = np.zeros((2, 4), np.float32)
    assert model.predict(probe, deterministic=True)[0].shape == (2,)


@pytest.mark.parametrize("algo", ["ppo", "a2c", "dqn"])
def test_load_resumes_bit_exactly(algo: str, tmp_path: Path) -> None:
    """Saved mid-rollout (pending on-policy data / filled replay buffer): the loaded learner continues
    with the same actions, updates and parameters as the original."""
    original = _learner(algo, seed=7)
    env = FakeEnv(2, k=2)
    for _ in range(9):
        env.step(original)
    path = original.save(tmp_path / "ckpt.zip")
    loaded = Learner.load(path)
    assert loaded.algo == original.algo and loaded.agent_steps == original.agent_steps
    assert loaded.n_updates == original.n_updates and loaded.slot == "drone_0"
    norm_a, norm_b = original.normalizer, loaded.normalizer
    assert norm_a is not None and norm_b is not None
    np.testing.assert_array_equal(norm_a.var, norm_b.var)
    env_a, env_b = FakeEnv(3, k=2), FakeEnv(3, k=2)
    for _ in range(12):
        np.testing.assert_array_equal(env_a.step(original), env_b.step(loaded))
    assert original.n_updates == loaded.n_updates > 0
    for key, value in _params(original).items():
        assert torch.equal(_params(loaded)[key], value), key


def test_get_state_is_plain_and_set_state_transfers_it() -> None:
    source = _learner("dqn", seed=1)
    env = FakeEnv(4, k=3)
    for _ in range(5):
        env.step(source)
    state = pickle.loads(pickle.dumps(source.get_state()))
    assert state["counters"]["agent_steps"] == 15
    assert state["replay"]["pos"] == 15
    target = _learner("dqn", seed=99)
    target.model.policy.load_state_dict(source.model.policy.state_dict())
    target.set_state(state)
    probe = np.random.default_rng(0).normal(size=(3, 4)).astype(np.float32)
    np.testing.assert_array_equal(source.act(probe, [0, 1, 2]), target.act(probe, [0, 1, 2]))


def test_rng_isolation_between_learners_and_caller() -> None:
    """A learner's actions do not depend on other learners or on the caller's use of the global RNGs,
    and act() leaves the caller's global RNG states as they were."""
    obs = np.random.default_rng(5).normal(size=(4, 4)).astype(np.float32)
    alone = _learner("ppo", seed=11)
    reference = [alone.act(obs, [0, 1, 2, 3])]
    alone.record(np.zeros(4), obs, np.zeros(4, bool), np.zeros(4, bool))
    reference.append(alone.act(obs, [0, 1, 2, 3]))

    busy = _learner("ppo", seed=11)
    other = _learner("ppo", seed=11)
    torch.manual_seed(123)
    np.random.seed(123)  # noqa: NPY002
    before_torch, before_numpy = torch.get_rng_state(), np.random.get_state()[1].copy()  # noqa: NPY002
    first = busy.act(obs, [0, 1, 2, 3])
    assert torch.equal(torch.get_rng_state(), before_torch)
    np.testing.assert_array_equal(np.random.get_state()[1], before_numpy)  # noqa: NPY002
    other.act(obs, [0, 1, 2, 3])  # another learner draws from its own (identical) stream
    torch.rand(1000)  # the caller draws too
    busy.record(np.zeros(4), obs, np.zeros(4, bool), np.zeros(4, bool))
    second = busy.act(obs, [0, 1, 2, 3])
    np.testing.assert_array_equal(first, reference[0])
    np.testing.assert_array_equal(second, reference[1])


@pytest.mark.parametrize("algo", ["ppo", "dqn"])
def test_act_runs_one_batched_forward(algo: str) -> None:
    learner = _learner(algo)
    policy = learner.model.policy
    # PPO: the actor MLP (and the critic's, the same count) runs once over all rows.
    net = policy.mlp_extractor.policy_net if algo == "ppo" else policy.q_net
    calls: list[int] = []
    net.register_forward_hook(lambda module, args, out: calls.append(args[0].shape[0]))
    rows = np.zeros((16, 4), np.float32)
    if algo == "dqn":
        for _ in range(3):  # leave the random phase (5 own steps)
            learner.act(rows[:2], [0, 1])
            learner.record(np.zeros(2), rows[:2], [False] * 2, [False] * 2)
        calls.clear()
    learner.act(rows, np.arange(16))
    assert calls == [16]


def test_ppo_box_actions_clipped_for_env_raw_in_buffer(monkeypatch: pytest.MonkeyPatch) -> None:
    learner = make_learner("ppo", OBS, BOX, seed=0, config=PPOConfig(n_steps=4, batch_size=4, n_epochs=1))
    with torch.no_grad():
        learner.model.policy.log_std.fill_(2.0)  # wide Gaussian: samples leave [-1, 1]
    obs = np.zeros((4, 4), np.float32)
    actions = learner.act(obs, [0, 1, 2, 3])
    assert actions.shape == (4, 2) and np.all(np.abs(actions) <= 1.0)
    learner.record(np.zeros(4), obs, np.zeros(4, bool), np.zeros(4, bool))
    seen = []
    loss = learner._minibatch_loss
    monkeypatch.setattr(learner, "_minibatch_loss", lambda obs, a, *rest: seen.append(a) or loss(obs, a, *rest))
    learner.maybe_update()
    raw = torch.cat(seen).numpy()
    assert np.abs(raw).max() > 1.0
    np.testing.assert_array_equal(np.sort(np.clip(raw, -1, 1), axis=0), np.sort(actions, axis=0))


def test_a2c_minibatches_make_one_pass() -> None:
    cfg = A2CConfig(n_steps=24, minibatch_size=8, net_arch=(8,))
    learner = make_learner("a2c", OBS, DISCRETE, seed=0, config=cfg)
    env = FakeEnv(6, k=4)
    for _ in range(5):
        env.step(learner)
    learner.act(env.obs, np.arange(4))
    learner.record(np.zeros(4), env.obs, np.zeros(4, bool), np.zeros(4, bool))
    stats = learner.maybe_update()
    assert stats is not None and stats["n_gradient_steps"] == 3.0 and stats["n_samples"] == 24.0
    assert learner.model._n_updates == 3  # SB3's A2C counter: one per train() call


def test_factory_and_config_errors() -> None:
    with pytest.raises(RptError, match="did you mean 'ppo'"):
        make_learner("ppp", OBS, DISCRETE, seed=0)
    with pytest.raises(RptError, match="did you mean 'a2c'"):
        make_learner("A2D", OBS, DISCRETE, seed=0)
    with pytest.raises(RptError, match=r"slot 'pilot' has Box\("):
        make_learner("dqn", OBS, BOX, seed=0, slot="pilot")
    with pytest.raises(RptError, match=r"learning_rate=-0\.001"):
        PPOConfig(learning_rate=-1e-3)
    with pytest.raises(RptError, match=r"batch_size=1024.*n_steps=512"):
        PPOConfig(batch_size=1024)
    with pytest.raises(RptError, match=r"gamma=0\b"):
        DQNConfig(gamma=0)
    with pytest.raises(RptError, match=r"gamma=1\.5"):
        A2CConfig(gamma=1.5)
    with pytest.raises(RptError, match="epsilon_final"):
        DQNConfig(epsilon_initial=0.1, epsilon_final=0.2)
    with pytest.raises(RptError, match=r"minibatch_size=600"):
        A2CConfig(minibatch_size=600)
    with pytest.raises(RptError, match="takes a DQNConfig"):
        make_learner("dqn", OBS, DISCRETE, seed=0, config=PPOConfig())
    with pytest.raises(RptError, match="use algo 'ddqn'"):
        make_learner("dqn", OBS, DISCRETE, seed=0, config=DQNConfig(double=True))
    with pytest.raises(RptError, match="seed"):
        make_learner("ppo", OBS, DISCRETE, seed=-1)
    with pytest.raises(RptError, match="unknown torch device"):
        make_learner("ppo", OBS, DISCRETE, seed=0, device="tpu9")
    assert make_learner("DDQN", OBS, DISCRETE, seed=0).algo == "ddqn"
    expected = "cuda" if torch.cuda.is_available() else "cpu"
    assert make_learner("ppo", OBS, DISCRETE, seed=0, device="auto").device.type == expected


def test_loop_contract_errors(tmp_path: Path) -> None:
    learner = _learner("ppo")
    with pytest.raises(RptError, match="without a preceding act"):
        learner.record([0.0], np.zeros((1, 4)), [False], [False])
    with pytest.raises(RptError, match=r"expected \(k, 4\)"):
        learner.act(np.zeros((2, 5)), [0, 1])
    with pytest.raises(RptError, match=r"stream_ids must be 2 integers"):
        learner.act(np.zeros((2, 4)), [0.5, 1.5])
    # An id may repeat in one call (a stream's consecutive transitions, as shared-ppo:one-trajectory gives them).
    learner.act(np.zeros((2, 4)), [3, 3])
    learner.record([0.0, 0.0], np.zeros((2, 4)), [False, False], [False, False])
    learner.act(np.zeros((2, 4)), [0, 1])
    with pytest.raises(RptError, match="twice"):
        learner.act(np.zeros((2, 4)), [0, 1])
    with pytest.raises(RptError, match="between act"):
        learner.save(tmp_path / "x.zip")
    with pytest.raises(RptError, match="rewards must hold 2"):
        learner.record([0.0], np.zeros((2, 4)), [False, False], [False, False])
    with pytest.raises(RptError, match="not an rpt learner checkpoint"):
        PPO("MlpPolicy", "CartPole-v1", n_steps=8, batch_size=8).save(tmp_path / "plain.zip")
        Learner.load(tmp_path / "plain.zip")


def _adam_pair(**kwargs: Any) -> tuple[torch.nn.Module, torch.optim.Adam, torch.nn.Module, torch.optim.Adam]:
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(4, 16), torch.nn.Tanh(), torch.nn.Linear(16, 3))
    twin = pickle.loads(pickle.dumps(net))
    return net, torch.optim.Adam(net.parameters(), **kwargs), twin, torch.optim.Adam(twin.parameters(), **kwargs)


@pytest.mark.parametrize("kwargs", [{"fused": True, "eps": 1e-5, "lr": 3e-3}, {"lr": 1e-3}, {"foreach": True}])
def test_optimizer_step_is_bit_equal_to_adam_step(kwargs: dict[str, Any]) -> None:
    """The direct fused-kernel call (and the fallback for other kernels) leaves parameters, moments and step
    counters exactly where ``Adam.step`` does, over many steps, and a saved state reloads into either path."""
    from rpt_cli.learners.backend.adam import clear_grads, optimizer_step

    net, opt, twin, twin_opt = _adam_pair(**kwargs)
    gen = torch.Generator().manual_seed(1)
    for step in range(40):
        x = torch.randn(8, 4, generator=gen)
        opt.zero_grad()
        net(x).pow(2).sum().backward()
        opt.step()
        clear_grads(twin_opt)
        assert all(p.grad is None for p in twin.parameters())
        twin(x).pow(2).sum().backward()
        optimizer_step(twin_opt)
        if step == 20:  # resume-like: the twin's optimiser reloaded from a state dict
            twin_opt.load_state_dict(pickle.loads(pickle.dumps(twin_opt.state_dict())))
    for (name, a), b in zip(net.named_parameters(), twin.parameters(), strict=True):
        assert torch.equal(a, b), name
        for key in ("exp_avg", "exp_avg_sq", "step"):
            assert torch.equal(opt.state[a][key], twin_opt.state[b][key]), (name, key)


def test_learners_saved_before_adam_impl_keep_torchs_default_kernel(tmp_path: Path) -> None:
    """A checkpoint whose config predates ``adam_impl`` resumes with the kernel it was trained with."""
    for algo in ("ppo", "dqn"):
        path = _learner(algo).save(tmp_path / algo)
        with zipfile.ZipFile(path) as archive:
            entries = {name: archive.read(name) for name in archive.namelist()}
        meta = json.loads(entries[META_ENTRY])
        assert meta["config"].pop("adam_impl") == "fused"
        entries[META_ENTRY] = json.dumps(meta).encode()
        old = tmp_path / f"{algo}_old.zip"
        with zipfile.ZipFile(old, "w") as archive:
            for name, data in entries.items():
                archive.writestr(name, data)
        assert Learner.load(old).config.adam_impl == "for-loop"
        assert Learner.load(path).config.adam_impl == "fused"
