"""The C++ gradient steps (``rpt_cli.learners.backend.native``): built where a compiler is, used by training,
cached, and off (with one warning, autograd on the Python update running) where they cannot be built or ``RPT_NATIVE=0``
says so.

That they give autograd's bits is held in ``tests/test_densegrad.py`` (every dense update against autograd's
steps on the Python update) and ``tests/test_kernels.py`` (the PPO head, edge cases included).
"""

from __future__ import annotations

import pickle
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from native_steps import cpp_steps

from rpt_cli.learners import DQNConfig, PPOConfig, make_learner
from rpt_cli.learners.backend import native


def test_the_extension_is_built_and_cached_where_a_compiler_is() -> None:
    cpp_steps()
    cached = native.cache_dir() / f"{native._name()}.so"
    assert cached.is_file()
    # A process that finds it cached imports it from there, with the same functions.
    again = native._import(native._name(), cached)
    assert {"dqn_update", "replay_rows", "ppo_update", "ppo_head", "all_finite"} <= set(dir(again))


class _Counting:
    """The extension, counting the calls made to it."""

    def __init__(self, ext: Any) -> None:
        self.ext, self.calls = ext, dict[str, int]()

    def __getattr__(self, name: str) -> Any:
        fn = getattr(self.ext, name)

        def counted(*args: Any) -> Any:
            self.calls[name] = self.calls.get(name, 0) + 1
            return fn(*args)

        return counted


def test_training_runs_its_updates_through_the_extension(monkeypatch: pytest.MonkeyPatch) -> None:
    """After a fresh optimiser's first update (which creates Adam's state, in Python), a DQN or PPO update is one
    C++ call; every update's NaN/inf weight check is one more."""
    ext = cpp_steps()
    counting = _Counting(ext)
    monkeypatch.setattr(native, "_MODULE", counting)
    space, acts = gym.spaces.Box(-5.0, 5.0, (6,), np.float32), gym.spaces.Discrete(3)
    dqn = make_learner("dqn", space, acts, seed=0, config=DQNConfig(net_arch=(16,), learning_starts=40,
                                                                   random_steps=10, batch_size=8))  # fmt: skip
    ppo = make_learner("ppo", space, acts, seed=0, config=PPOConfig(net_arch=(16,), n_steps=32, batch_size=16,
                                                                   n_epochs=2))  # fmt: skip
    rng = np.random.default_rng(0)
    for _ in range(64):
        for learner in (dqn, ppo):
            obs = rng.normal(size=(1, 6)).astype(np.float32)
            learner.act(obs, np.zeros(1, np.int64))
            learner.record(rng.normal(size=1), obs, np.zeros(1, bool), np.zeros(1, bool))
            learner.maybe_update()
    # DQN: 24 updates after learning_starts, the first in Python; PPO: 2 updates, the first in Python; a weight
    # check after each of the 26 updates.
    # DQN's replay rows are one call before each C++ update.
    assert counting.calls == {"replay_rows": 23, "dqn_update": 23, "ppo_update": 1, "all_finite": 26}


def test_rpt_native_0_turns_the_extension_off(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(native, "_MODULE", native._UNSET)
    monkeypatch.setenv("RPT_NATIVE", "0")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert native.module() is None
        assert native.module() is None


def test_a_failed_build_warns_once_and_leaves_the_python_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A source that does not compile (here: an ``#error``, as a missing compiler would fail) gives one
    RuntimeWarning and None for the rest of the process; no half-built library is left in the cache."""
    bad = tmp_path / "dense_steps.cpp"
    bad.write_text('#error "this file does not compile"\n')
    monkeypatch.setattr(native, "SOURCE", bad)
    monkeypatch.setattr(native, "_MODULE", native._UNSET)
    monkeypatch.setenv("RPT_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("RPT_NATIVE", raising=False)
    with pytest.warns(RuntimeWarning, match="could not be built"):
        assert native.module() is None
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert native.module() is None
    assert list((tmp_path / "cache").iterdir()) == []


def test_the_library_name_follows_the_source(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A changed source is a new name, so a cached library of an older source is never loaded for it."""
    first = native._name()
    copy = tmp_path / "dense_steps.cpp"
    copy.write_text(native.SOURCE.read_text() + "\n// changed\n")
    monkeypatch.setattr(native, "SOURCE", copy)
    assert native._name() != first
    assert native._name().startswith("rpt_dense_steps_")


def test_the_cache_folder_follows_the_environment(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("RPT_CACHE_DIR", str(tmp_path / "a"))
    assert native.cache_dir() == tmp_path / "a"
    monkeypatch.delenv("RPT_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "b"))
    assert native.cache_dir() == tmp_path / "b" / "rpt"


def test_an_out_of_range_action_in_a_cpp_minibatch_raises_a_python_error() -> None:
    ext = cpp_steps()
    raw = torch.randn(4, 3)
    with pytest.raises(IndexError, match="out of range"):
        ext.ppo_head(raw, torch.tensor([0, 1, 3, 2]), torch.zeros(4), torch.randn(4), True, 0.2, 0.01)


def _filled_buffer(full: bool) -> Any:
    """A DQN learner's replay buffer (50 rows) holding random values in every field, the dones and timeouts
    included (not only 0 and 1, so that the TD coefficient's arithmetic shows), written up to row 37 or full."""
    space = gym.spaces.Box(-5.0, 5.0, (6,), np.float32)
    learner = make_learner("dqn", space, gym.spaces.Discrete(3), seed=0, config=DQNConfig(buffer_size=50, batch_size=8))
    buffer = learner.replay_buffer
    rng = np.random.default_rng(7)
    for name in ("observations", "next_observations", "rewards", "dones", "timeouts"):
        array = getattr(buffer, name)
        array[...] = rng.normal(size=array.shape).astype(array.dtype)
    buffer.actions[...] = rng.integers(3, size=buffer.actions.shape)
    buffer.pos, buffer.full = (0, True) if full else (37, False)
    return buffer


@pytest.mark.parametrize("full", [False, True])
@pytest.mark.parametrize(("n_batches", "batch_size"), [(1, 1), (3, 13), (4, 64)])
def test_replay_rows_are_sample_blocks_rows_bit_for_bit(full: bool, n_batches: int, batch_size: int) -> None:
    """The C++ gather of the DQN update's replay rows against ``dqn.sample_block`` (numpy's gathers) and the
    Python update's ``(1 - done) * gamma``: the same dtypes, shapes and bits, from the same draws."""
    from rpt_cli.learners.backend.dqn_steps import replay_tensors
    from rpt_cli.learners.dqn import sample_block

    ext = cpp_steps()
    buffer = _filled_buffer(full)
    gamma = 0.97
    block = sample_block(buffer, n_batches, batch_size, np.random.RandomState(3))
    assert block is not None
    upper = buffer.buffer_size if full else buffer.pos
    rows = np.random.RandomState(3).randint(0, upper, size=n_batches * batch_size)
    got = ext.replay_rows(*replay_tensors(buffer), torch.from_numpy(rows), gamma)
    want = (block.observations, block.actions, block.next_observations, block.dones, block.rewards,
            (1 - block.dones) * gamma)  # fmt: skip
    for g, w in zip(got, want, strict=True):
        assert g.dtype == w.dtype and g.shape == w.shape
        bits = (lambda t: t.view(torch.int32)) if w.dtype == torch.float32 else (lambda t: t)
        assert torch.equal(bits(g), bits(w))


def test_a_replay_row_out_of_range_raises_a_python_error() -> None:
    ext = cpp_steps()
    from rpt_cli.learners.backend.dqn_steps import replay_tensors

    buffer = _filled_buffer(full=True)
    for row in (50, -1):
        with pytest.raises(IndexError, match="out of range"):
            ext.replay_rows(*replay_tensors(buffer), torch.tensor([0, row]), 0.99)


def _dqn_pair() -> tuple[Any, Any, Any]:
    space, acts = gym.spaces.Box(-5.0, 5.0, (6,), np.float32), gym.spaces.Discrete(3)
    cfg = DQNConfig(net_arch=(16,), learning_starts=40, random_steps=10, batch_size=8)
    a, b = (make_learner("dqn", space, acts, seed=0, config=cfg) for _ in range(2))
    rng = np.random.default_rng(0)

    def steps(n: int) -> None:
        for _ in range(n):
            obs = rng.normal(size=(1, 6)).astype(np.float32)
            reward = rng.normal(size=1)
            for learner in (a, b):
                learner.act(obs, np.zeros(1, np.int64))
                learner.record(reward, obs, np.zeros(1, bool), np.zeros(1, bool))
                learner.maybe_update()

    return a, b, steps


def test_the_cpp_updates_arguments_are_read_again_when_their_sources_change() -> None:
    """The C++ update's unchanging arguments are read once (``DQNLearner._plan``) and again where what they
    were read from changed: an optimiser reloaded from its own state dict (new moment tensors), torch's thread
    count. The reloaded learner ends with the weights and Adam state of its twin that was never reloaded."""
    cpp_steps()
    a, b, steps = _dqn_pair()
    steps(60)
    plan = b._native_plan
    assert plan is not None and plan.state is b._policy.optimizer.state
    optimizer = b._policy.optimizer
    optimizer.load_state_dict(pickle.loads(pickle.dumps(optimizer.state_dict())))
    threads = torch.get_num_threads()
    steps(20)
    assert b._native_plan is not plan and b._native_plan.state is optimizer.state
    plan = b._native_plan
    torch.set_num_threads(threads + 1)
    try:
        steps(8)
        assert b._native_plan is not plan and b._native_plan.threads == threads + 1
    finally:
        torch.set_num_threads(threads)
    steps(8)
    assert b._native_plan.threads == threads
    for p, q in zip(a._policy.parameters(), b._policy.parameters(), strict=True):
        assert torch.equal(p, q)
    mine, theirs = a._policy.optimizer.state_dict()["state"], optimizer.state_dict()["state"]
    assert mine.keys() == theirs.keys()
    for index, entries in mine.items():
        for key, value in entries.items():
            assert torch.equal(value, theirs[index][key]), (index, key)
