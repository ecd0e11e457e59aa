"""What a researcher edits is what trains: the one place of each loss (``rpt_cli/learners/losses.py``).

Mutation tests: for PPO, A2C, DQN and DDQN, an edit to the loss or target in ``losses.py`` (the function's source
changed and compiled again, as an edited file is on the next run) changes the weights after the update in the
default configuration, where the C++ steps, built, would otherwise run; the unedited update runs in C++ and gives
autograd's bits. A changed loss turns the C++ steps off with one warning that names the place to edit. The docs
page ``docs/changing-a-learner.md`` runs as written in ``tests/test_docs_examples.py``.
"""

from __future__ import annotations

import inspect
import textwrap
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from native_steps import cpp_steps

from rpt_cli.learners import DQNConfig, make_learner
from rpt_cli.learners import losses as losses_module
from rpt_cli.learners.backend import native
from rpt_cli.learners.hparams import default_config

OBS = gym.spaces.Box(-5.0, 5.0, (7,), np.float32)
ACTIONS = gym.spaces.Discrete(5)

# Per algorithm: the function edited, and the edit (old text, new text) as a researcher would make it.
MUTATIONS: dict[str, tuple[str, str, str]] = {
    "ppo": ("ppo_loss", "cfg.ent_coef * entropy_loss", "2.0 * cfg.ent_coef * entropy_loss"),
    "a2c": ("a2c_loss", "cfg.ent_coef * entropy_loss", "2.0 * cfg.ent_coef * entropy_loss"),
    "dqn": ("dqn_target", "discounts * next_q", "discounts * next_q + 1.0"),
    "ddqn": ("double_dqn_target", "discounts * next_q", "discounts * next_q + 1.0"),
}


def edited(name: str, old: str, new: str) -> Any:
    """``losses.<name>`` with ``old`` replaced by ``new`` in its source, compiled in the module's namespace."""
    source = textwrap.dedent(inspect.getsource(getattr(losses_module, name)))
    assert source.count(old) == 1, (name, old)
    namespace = dict(vars(losses_module))
    exec(compile(source.replace(old, new), f"<edited {name}>", "exec"), namespace)
    return namespace[name]


class _Counting:
    """The C++ module, counting the calls of its update functions."""

    def __init__(self, ext: Any) -> None:
        self._ext = ext
        self.calls = 0

    def __getattr__(self, name: str) -> Any:
        if name in ("ppo_update", "dqn_update"):
            self.calls += 1
        return getattr(self._ext, name)


def _learner(algo: str) -> Any:
    cfg = default_config(algo)
    if isinstance(cfg, DQNConfig):
        # The default configuration but for the warm-up, so that updates come within a few hundred transitions.
        import dataclasses

        cfg = dataclasses.replace(cfg, learning_starts=200, random_steps=50, buffer_size=1000)
    return make_learner(algo, OBS, ACTIONS, seed=3, config=cfg)


def _feed_until_update(learner: Any, rng: np.random.Generator, rows: int = 4) -> None:
    """Act and record ``rows`` transitions at a time until an update has run."""
    while True:
        obs = rng.normal(size=(rows, 7)).astype(np.float32)
        learner.act(obs, np.arange(rows))
        learner.record(rng.normal(size=rows), obs + 0.1, rng.random(rows) < 0.05, np.zeros(rows, bool))
        if learner.maybe_update() is not None:
            return


def _weights(learner: Any) -> list[torch.Tensor]:
    return [p.detach().clone() for p in learner.model.policy.parameters()]


def _two_updates(algo: str, monkeypatch: pytest.MonkeyPatch, mutate: bool) -> tuple[list[torch.Tensor], int]:
    """A learner's weights after its second update (the first one makes Adam's state, which the C++ steps take),
    the second update with the edit where ``mutate``; and how many C++ update calls the second made."""
    learner = _learner(algo)
    rng = np.random.default_rng(0)
    _feed_until_update(learner, rng)
    counting = _Counting(native.module())
    name, old, new = MUTATIONS[algo]
    with monkeypatch.context() as m:
        m.setattr(native, "_MODULE", counting)
        m.setattr(native, "_WARNED", set())
        if mutate:
            m.setattr(losses_module, name, edited(name, old, new))
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            _feed_until_update(learner, rng)
    said = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
    if mutate and algo != "a2c":
        assert len(said) == 1 and f"rpt_cli/learners/losses.py:{name}" in said[0], said
    else:
        assert not said, said
    return _weights(learner), counting.calls


@pytest.mark.parametrize("algo", ["ppo", "a2c", "dqn", "ddqn"])
def test_an_edit_to_the_loss_changes_what_trains(algo: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """The edited loss trains (other weights after the update); the unedited one took the C++ steps (PPO, DQN,
    DDQN), which the edit turned off (no C++ call)."""
    cpp_steps()
    plain, plain_calls = _two_updates(algo, monkeypatch, mutate=False)
    changed, changed_calls = _two_updates(algo, monkeypatch, mutate=True)
    assert any(not torch.equal(a, b) for a, b in zip(plain, changed, strict=True))
    assert plain_calls == (0 if algo == "a2c" else 1)
    assert changed_calls == 0


@pytest.mark.parametrize("algo", ["ppo", "dqn", "ddqn"])
def test_the_cpp_steps_give_autograds_bits_on_the_unedited_loss(algo: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """A change that changes nothing (the same source compiled again, so no fingerprint) runs through autograd
    and lands on the C++ steps' bits: the fast path is the loss of ``losses.py``, not another one."""
    cpp_steps()
    fast, fast_calls = _two_updates(algo, monkeypatch, mutate=False)
    name = MUTATIONS[algo][0]
    source = textwrap.dedent(inspect.getsource(getattr(losses_module, name)))
    monkeypatch.setitem(MUTATIONS, algo, (name, source.splitlines()[0], source.splitlines()[0]))
    slow, slow_calls = _two_updates(algo, monkeypatch, mutate=True)
    assert (fast_calls, slow_calls) == (1, 0)
    for a, b in zip(fast, slow, strict=True):
        assert torch.equal(a.view(torch.int32), b.view(torch.int32))


def test_the_fingerprints_are_those_of_the_sources(tmp_path: Path) -> None:
    """``native.WRITTEN_FOR`` describes ``losses.py`` as it is: a change to a loss in rpt itself comes with the same
    change to ``csrc/dense_steps.cpp`` and new fingerprints (``python -c "from rpt_cli.learners import native;
    print(native.fingerprint(...))"``)."""
    assert native.changed_losses("ppo") == []
    assert native.changed_losses("dqn") == []
    # Layout, comments and the docstring are not the code: reformatting leaves the fast path on.
    source = textwrap.dedent(inspect.getsource(losses_module.q_loss))
    body = source.replace('"""', '"""Another docstring. ', 1).replace("    return", "    # a comment\n    return")
    namespace = dict(vars(losses_module))
    path = tmp_path / "reformatted_loss.py"
    path.write_text(body)
    exec(compile(body, str(path), "exec"), namespace)
    # Compiled from a file, so inspect finds the source; the same code, so the same fingerprint.
    import linecache

    linecache.checkcache(str(path))
    assert native.fingerprint(namespace["q_loss"]) == native.WRITTEN_FOR["q_loss"]


def test_a_custom_loss_is_named_with_the_place_to_edit(monkeypatch: pytest.MonkeyPatch) -> None:
    cpp_steps()
    monkeypatch.setattr(native, "_WARNED", set())
    monkeypatch.setattr(losses_module, "q_loss", lambda current, target, kind: (current - target).abs().mean())
    with pytest.warns(RuntimeWarning) as record:
        assert native.fast_path("dqn") is None
        assert native.fast_path("dqn") is None  # once per process
    assert len(record) == 1
    message = str(record[0].message)
    assert "rpt_cli/learners/losses.py:q_loss" in message and "docs/changing-a-learner.md" in message
    assert native.fast_path("ppo") is not None  # PPO's losses are untouched
