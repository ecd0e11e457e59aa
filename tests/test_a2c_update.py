"""A2C as in the paper's framework (skrl's A2C): Adam, advantages standardised once over the whole rollout.

The oracle below recomputes each rollout's GAE by hand (float64, one stream at a time) and checks what
every minibatch's SB3 ``RolloutBuffer`` receives.  The full-batch case is held bit-equal to SB3's own
``A2C.learn()`` in ``tests/test_learners_equivalence.py``.
"""

from __future__ import annotations

import dataclasses
import json
import zipfile
from pathlib import Path
from typing import Any, cast

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import A2C

from rpt_cli.errors import RptError
from rpt_cli.learners import A2CConfig, Learner, PPOConfig, make_learner
from rpt_cli.learners.a2c import standardize_over_rollout
from rpt_cli.learners.base import META_ENTRY
from rpt_cli.learners.onpolicy import OnPolicyLearner

OBS = gym.spaces.Box(-3.0, 3.0, (4,), np.float32)
DISCRETE = gym.spaces.Discrete(3)
K = 3  # streams, one row each per step
STEPS = 8  # 8 steps x 3 streams = one rollout of 24
GAMMA, LAM = 0.99, 0.95


def _config(**kwargs: Any) -> A2CConfig:
    base: dict[str, Any] = {"n_steps": K * STEPS, "minibatch_size": 8, "net_arch": (8,), "normalize_obs": False}
    return A2CConfig(**(base | kwargs))


def _a2c(config: A2CConfig, seed: int = 5) -> OnPolicyLearner:
    return cast(OnPolicyLearner, make_learner("a2c", OBS, DISCRETE, seed=seed, config=config))


def _oracle_gae(
    learner: OnPolicyLearner, rows: list[dict[str, np.ndarray]]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Raw GAE(λ) advantages, values and observations of the rollout in insertion order (step-major).

    Values come from the policy before the update (no update ran during the rollout); episode ends are
    terminations only; each stream's last transition that did not end is bootstrapped from V(next obs).
    """
    policy = learner.model.policy

    def value(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return policy.predict_values(torch.as_tensor(obs)).numpy().astype(np.float64).ravel()

    obs = np.stack([r["obs"] for r in rows])  # (steps, K, 4)
    v = np.stack([value(r["obs"]) for r in rows])  # (steps, K)
    rew = np.stack([r["rewards"] for r in rows]).astype(np.float64)
    term = np.stack([r["term"] for r in rows])
    v_last_next = value(rows[-1]["next_obs"])
    adv = np.zeros_like(v)
    for s in range(K):
        following = 0.0
        for t in reversed(range(len(rows))):
            if term[t, s]:
                next_v, following = 0.0, 0.0
            else:
                next_v = v[t + 1, s] if t + 1 < len(rows) else v_last_next[s]
            following = rew[t, s] + GAMMA * next_v - v[t, s] + GAMMA * LAM * following
            adv[t, s] = following
    return adv.ravel(), v.ravel(), obs.reshape(-1, 4)


def _one_rollout(
    learner: OnPolicyLearner, seed: int, monkeypatch: pytest.MonkeyPatch
) -> tuple[list[dict[str, Any]], np.ndarray, np.ndarray, np.ndarray]:
    """Fill one rollout, compute the oracle before the update, then let the update run and capture every
    buffer an A2C step is given (copied before the step flattens it)."""
    rng = np.random.default_rng(seed)
    rows: list[dict[str, np.ndarray]] = []
    obs = rng.normal(size=(K, 4)).astype(np.float32)
    for step in range(STEPS):
        learner.act(obs, np.arange(K))
        next_obs = rng.normal(size=(K, 4)).astype(np.float32)
        rewards = rng.normal(size=K).astype(np.float32)
        term = rng.random(K) < 0.15
        rows.append({"obs": obs, "next_obs": next_obs, "rewards": rewards, "term": term})
        learner.record(rewards, next_obs, term, np.zeros(K, dtype=bool))
        if step < STEPS - 1:
            assert learner.maybe_update() is None
        obs = next_obs
    raw, values, all_obs = _oracle_gae(learner, rows)

    model = cast(A2C, learner.model)
    original_step = learner._a2c_step
    captured: list[dict[str, Any]] = []

    def capturing_step(cfg: A2CConfig, *, normalize: bool) -> Any:
        buf = model.rollout_buffer
        captured.append(
            {
                "obs": buf.observations.reshape(-1, 4).copy(),
                "advantages": buf.advantages.ravel().copy(),
                "returns": buf.returns.ravel().copy(),
                "sb3_normalizes": normalize,
            }
        )
        return original_step(cfg, normalize=normalize)

    with monkeypatch.context() as patch:
        patch.setattr(learner, "_a2c_step", capturing_step)
        assert learner.maybe_update() is not None
    return captured, raw, values, all_obs


def _rows_of(captured: list[dict[str, Any]], all_obs: np.ndarray) -> list[np.ndarray]:
    """Each captured buffer's rollout row indices, matched by observation (all distinct)."""
    index = {row.tobytes(): i for i, row in enumerate(all_obs)}
    assert len(index) == all_obs.shape[0]
    return [np.array([index[row.tobytes()] for row in c["obs"]]) for c in captured]


def _standardized(raw: np.ndarray) -> np.ndarray:
    return (raw - raw.mean()) / (raw.std(ddof=1) + 1e-8)


def test_a2c_minibatches_receive_rollout_normalised_advantages(monkeypatch: pytest.MonkeyPatch) -> None:
    """Paper defaults: each 8-sample slice gets the advantages standardised over all 24, SB3's own per-step
    normalisation off, the returns the raw ``A + V``; two rollouts (the second after an update)."""
    learner = _a2c(_config())
    for rollout in range(2):
        captured, raw, values, all_obs = _one_rollout(learner, 10 + rollout, monkeypatch)
        assert len(captured) == 3
        rows = _rows_of(captured, all_obs)
        assert sorted(np.concatenate(rows).tolist()) == list(range(K * STEPS)), "one pass over the rollout"
        expected = _standardized(raw)
        for c, idx in zip(captured, rows, strict=True):
            assert c["sb3_normalizes"] is False
            assert idx.shape == (8,)
            np.testing.assert_allclose(c["advantages"], expected[idx], rtol=0, atol=2e-5)
            np.testing.assert_allclose(c["returns"], (raw + values)[idx], rtol=0, atol=2e-5)
        fed = np.concatenate([c["advantages"] for c in captured])
        np.testing.assert_allclose([fed.mean(), fed.std(ddof=1)], [0.0, 1.0], atol=1e-5)
        # Not per-slice standardisation: the slices' own means are not all zero.
        assert max(abs(float(c["advantages"].mean())) for c in captured) > 1e-3
        assert learner.n_updates == rollout + 1


def test_a2c_minibatches_without_rollout_normalisation_receive_raw_advantages(monkeypatch: pytest.MonkeyPatch) -> None:
    learner = _a2c(_config(normalize_advantage_over_rollout=False))
    captured, raw, values, all_obs = _one_rollout(learner, 10, monkeypatch)
    for c, idx in zip(captured, _rows_of(captured, all_obs), strict=True):
        assert c["sb3_normalizes"] is False
        np.testing.assert_allclose(c["advantages"], raw[idx], rtol=0, atol=2e-5)
        np.testing.assert_allclose(c["returns"], (raw + values)[idx], rtol=0, atol=2e-5)


def test_a2c_full_batch_leaves_the_rollout_normalisation_to_sb3(monkeypatch: pytest.MonkeyPatch) -> None:
    """One full-batch step: the batch is the rollout, so SB3's own normalisation standardises over it."""
    learner = _a2c(_config(minibatch_size=None))
    captured, raw, _, all_obs = _one_rollout(learner, 10, monkeypatch)
    assert len(captured) == 1 and captured[0]["sb3_normalizes"] is True
    (idx,) = _rows_of(captured, all_obs)
    np.testing.assert_allclose(captured[0]["advantages"], raw[idx], rtol=0, atol=2e-5)


def test_standardize_over_rollout_is_skrls_formula() -> None:
    adv = np.random.default_rng(0).normal(3.0, 2.0, size=100).astype(np.float32)
    out = standardize_over_rollout(adv)
    assert out.dtype == np.float32
    t = torch.as_tensor(adv)
    assert np.array_equal(out, ((t - t.mean()) / (t.std(unbiased=True) + 1e-8)).numpy())
    np.testing.assert_allclose(out, _standardized(adv.astype(np.float64)), rtol=0, atol=1e-5)
    with pytest.raises(RptError, match="at least 2"):
        standardize_over_rollout(adv[:1])


def test_a2c_defaults_are_the_papers_framework() -> None:
    cfg = A2CConfig()
    assert (cfg.use_rms_prop, cfg.normalize_advantage_over_rollout, cfg.normalize_advantage) == (False, True, False)
    a2c = make_learner("a2c", OBS, DISCRETE, seed=0, config=_config())
    ppo = make_learner("ppo", OBS, DISCRETE, seed=0, config=PPOConfig(n_steps=24, batch_size=8, net_arch=(8,)))
    opt_a2c, opt_ppo = a2c.model.policy.optimizer, ppo.model.policy.optimizer
    assert type(opt_a2c) is type(opt_ppo) is torch.optim.Adam
    settings = [
        {k: v for k, v in g.items() if k != "params"} for g in (opt_a2c.param_groups[0], opt_ppo.param_groups[0])
    ]
    assert settings[0] == settings[1], "A2C's Adam has PPO's settings"
    assert settings[0]["eps"] == 1e-5
    rms = make_learner("a2c", OBS, DISCRETE, seed=0, config=_config(use_rms_prop=True, rms_prop_eps=1e-3))
    assert isinstance(rms.model.policy.optimizer, torch.optim.RMSprop)
    assert rms.model.policy.optimizer.param_groups[0]["eps"] == 1e-3


def test_a2c_config_refuses_double_normalisation_and_one_step_rollouts() -> None:
    with pytest.raises(RptError, match="pick one normalisation"):
        A2CConfig(normalize_advantage=True)
    A2CConfig(normalize_advantage=True, normalize_advantage_over_rollout=False)
    with pytest.raises(RptError, match="n_steps"):
        A2CConfig(n_steps=1, minibatch_size=None)
    A2CConfig(n_steps=1, minibatch_size=None, normalize_advantage_over_rollout=False)
    with pytest.raises(RptError, match="True or False"):
        A2CConfig(normalize_advantage_over_rollout=1)  # type: ignore[arg-type]


def test_a2c_checkpoint_from_before_rollout_normalisation_keeps_its_behaviour(tmp_path: Path) -> None:
    """A file whose config lacks the field (written before it existed) loads as it trained: without it."""
    old = _config(use_rms_prop=True, normalize_advantage_over_rollout=False)
    learner = make_learner("a2c", OBS, DISCRETE, seed=0, config=old)
    path = learner.save(tmp_path / "old.zip")
    rewritten = tmp_path / "rewritten.zip"
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(rewritten, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == META_ENTRY:
                meta = json.loads(data)
                del meta["config"]["normalize_advantage_over_rollout"]
                data = json.dumps(meta).encode()
            dst.writestr(item, data)
    loaded = Learner.load(rewritten)
    assert loaded.config == old
    assert isinstance(loaded.model.policy.optimizer, torch.optim.RMSprop)
    # A current file round-trips its own value.
    new = make_learner("a2c", OBS, DISCRETE, seed=0, config=_config())
    assert Learner.load(new.save(tmp_path / "new.zip")).config == dataclasses.replace(_config())
