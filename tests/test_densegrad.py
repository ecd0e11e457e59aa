"""The C++ gradient steps (``rpt_cli.learners.backend.native``, on the chains of
``rpt_cli.learners.backend.densegrad``) leave the same bits as autograd on ``rpt_cli.learners.losses``.

Each test trains two copies of one network on the same batches for many steps, one with the C++ steps and one
through autograd (the dense chains switched off), and compares every parameter and optimiser state as raw bits
(``torch.equal`` would let ``-0.0 == 0.0`` through). The equivalence tests with SB3's own ``learn()``/``train()``
(``test_learners_equivalence.py``, ``test_learner_fast_update.py``, ``test_ddqn.py``) run through both.
"""

from __future__ import annotations

import copy
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from native_steps import cpp_steps
from stable_baselines3.common.utils import polyak_update

from rpt_cli.errors import RptError
from rpt_cli.learners import (
    DQNConfig,
    DQNLearner,
    PPOConfig,
    dqn,
    make_learner,
    onpolicy,
)
from rpt_cli.learners.backend import densegrad, dqn_steps, ppo_steps


@pytest.fixture
def dense_path() -> str:
    """The C++ steps (:mod:`native`; skipped only where they cannot be built here, ``native_steps.cpp_steps``)."""
    cpp_steps()
    return "c++"


def _bits(t: torch.Tensor) -> torch.Tensor:
    t = t.detach().contiguous()
    return t.view(torch.int32) if t.dtype == torch.float32 else t


def assert_same_bits(a: torch.nn.Module, b: torch.nn.Module, opt_a: Any = None, opt_b: Any = None) -> None:
    for (name, x), (_, y) in zip(a.state_dict().items(), b.state_dict().items(), strict=True):
        assert torch.equal(_bits(x), _bits(y)), name
    if opt_a is not None:
        sa, sb = opt_a.state_dict()["state"], opt_b.state_dict()["state"]
        assert sa.keys() == sb.keys()
        for k in sa:
            for field in ("exp_avg", "exp_avg_sq", "step"):
                assert torch.equal(_bits(sa[k][field]), _bits(sb[k][field])), (k, field)


def test_dense_chain_recognises_only_what_it_can_differentiate() -> None:
    relu = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.ReLU(), torch.nn.Linear(4, 2))
    chain = densegrad.dense_chain(relu)
    assert chain is not None and chain.activations == ("relu", None)
    assert chain.parameters() == list(relu.parameters())
    tanh = densegrad.dense_chain(torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.Tanh()), torch.nn.Linear(4, 1))
    assert tanh is not None and tanh.activations == ("tanh", None)
    assert densegrad.dense_chain(torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.ELU())) is None
    assert densegrad.dense_chain(torch.nn.Linear(3, 4, bias=False)) is None
    assert densegrad.dense_chain(torch.nn.Sequential(torch.nn.ReLU(), torch.nn.Linear(3, 4))) is None
    frozen = torch.nn.Linear(3, 4)
    frozen.weight.requires_grad_(False)
    assert densegrad.dense_chain(frozen) is None
    assert densegrad.dense_chain(torch.nn.Sequential()) is None


DQN_CASES = [(False, "mse", None), (True, "mse", None), (False, "huber", 10.0), (True, "huber", 0.5)]


def test_target_blend_equals_sb3_polyak_update() -> None:
    space = gym.spaces.Box(-5.0, 5.0, (6,), np.float32)
    learner = make_learner("dqn", space, gym.spaces.Discrete(3), seed=1, config=DQNConfig(net_arch=(17,), tau=0.37))
    policy = learner.model.policy
    with torch.no_grad():
        for p in policy.q_net.parameters():
            p.add_(torch.randn_like(p))
    reference = copy.deepcopy(policy)
    for _ in range(5):
        learner._blend_target()
        polyak_update(reference.q_net.parameters(), reference.q_net_target.parameters(), 0.37)
    assert_same_bits(policy, reference)


@pytest.mark.parametrize("batch_size", [20, 16])
@pytest.mark.parametrize("stacked_metrics", [None, False])
def test_ppo_dense_minibatches_equal_autograd_bit_for_bit(
    stacked_metrics: bool | None, batch_size: int, dense_path: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Weights, Adam states and the logged figures (losses, KL, clip fraction, gradient norm) of dense PPO updates
    equal autograd's. A rollout of 41 leaves a last minibatch of one row (advantages left unnormalised) at 20 rows,
    of 9 at 16; minibatches of 16 rows are sliced from each epoch's rows gathered once, those of 20 gathered one by
    one. The dense update takes the figures after its last minibatch: for the minibatches of each size in one pass
    where the probe allows it (None), or one by one (the probe's answer forced False). The first update runs
    through autograd (a fresh Adam has no state for the C++ steps), the others in C++."""

    def drive(dense: bool) -> tuple[torch.nn.Module, list[Any]]:
        cfg = PPOConfig(n_steps=41, batch_size=batch_size, n_epochs=2, net_arch=(19, 23), clip_range=0.1)
        learner = make_learner("ppo", gym.spaces.Box(-9.0, 9.0, (7,), np.float32), gym.spaces.Discrete(5), seed=5,
                               config=cfg)  # fmt: skip
        learner.enable_diagnostics(True)
        assert (ppo_steps._actor_critic_chains(learner.model.policy) is not None) is True
        rng = np.random.default_rng(1)
        stats = []
        with monkeypatch.context() as m:
            if not dense:
                m.setattr(onpolicy, "_actor_critic_chains", lambda policy: None)
                m.setattr(ppo_steps, "_actor_critic_chains", lambda policy: None)
            elif stacked_metrics is not None:
                m.setattr(ppo_steps, "_stacked_metrics_exact", lambda *args: stacked_metrics)
            for _ in range(130):
                obs = rng.normal(size=(1, 7)).astype(np.float32) * 3
                learner.act(obs, np.zeros(1, np.int64))
                learner.record(rng.normal(size=1) * 4, obs, rng.random(1) < 0.05, np.zeros(1, bool))
                stats.append(learner.maybe_update())
        return learner.model.policy, stats

    (fast, fast_stats), (slow, slow_stats) = drive(True), drive(False)
    assert_same_bits(fast, slow, fast.optimizer, slow.optimizer)  # type: ignore[attr-defined]
    assert sum(s is not None for s in fast_stats) == 3
    assert fast_stats == slow_stats
    assert all("grad_norm" in s for s in fast_stats if s is not None)


def test_stacked_ppo_metrics_fall_back_where_they_lose_bits(monkeypatch: pytest.MonkeyPatch) -> None:
    """A stand-in for the stacked metrics that is off in the last bits is found out by the probe, which leaves
    torch's and numpy's generators alone and runs once per key; the metrics then come one minibatch at a time."""
    real = ppo_steps._ppo_metrics_stacked
    monkeypatch.setattr(ppo_steps, "_METRIC_ROWS", {})
    monkeypatch.setattr(ppo_steps, "_ppo_metrics_stacked", lambda terms, clip: real(terms, clip) * (1 + 2**-20))
    torch_state, numpy_state = torch.get_rng_state(), np.random.get_state(legacy=True)  # noqa: NPY002
    assert ppo_steps._stacked_metrics_exact(6, 3, torch.float32, torch.device("cpu"), 0.2) is False
    assert torch.equal(torch.get_rng_state(), torch_state)
    after = np.random.get_state(legacy=True)  # noqa: NPY002
    assert np.array_equal(after[1], numpy_state[1]) and after[2:] == numpy_state[2:]
    monkeypatch.setattr(ppo_steps, "_ppo_metrics_stacked", lambda *args: pytest.fail("probed twice"))
    assert ppo_steps._stacked_metrics_exact(6, 3, torch.float32, torch.device("cpu"), 0.2) is False
    # With the real function restored, the probe passes on this machine's kernels or falls back: either way the
    # rows are each minibatch's own metrics.
    monkeypatch.setattr(ppo_steps, "_ppo_metrics_stacked", real)
    monkeypatch.setattr(ppo_steps, "_METRIC_ROWS", {})
    gen = torch.Generator().manual_seed(3)
    terms = []
    for _ in range(5):
        logits = torch.log_softmax(torch.randn(6, 3, generator=gen), -1)
        ratio = torch.exp(torch.randn(6, generator=gen) * 0.3)
        adv = torch.randn(6, generator=gen)
        fields = {"clamped": logits, "probs": logits.exp(), "unclipped": adv * ratio,
                  "clipped": adv * ratio.clamp(0.8, 1.2), "returns": torch.randn(6, generator=gen),
                  "values": torch.randn(6, generator=gen), "log_ratio": ratio.log(), "ratio": ratio}  # fmt: skip
        terms.append(ppo_steps._PPOTerms(**{f: fields.get(f, torch.zeros(0)) for f in ppo_steps._PPOTerms._fields}))
    rows = ppo_steps._metric_rows(terms, 0.2)
    assert all(densegrad.same_bits(r, ppo_steps._ppo_metrics(t, 0.2)) for r, t in zip(rows, terms, strict=True))


@pytest.mark.parametrize("algo", ["dqn", "ppo"])
def test_weight_check_catches_inf_and_nan_in_every_checked_weight(algo: str) -> None:
    """PPO: every policy weight. DQN: every online weight (the target net only takes blends of checked ones)."""
    space = gym.spaces.Box(-5.0, 5.0, (4,), np.float32)
    cfg = DQNConfig(net_arch=(8,)) if algo == "dqn" else PPOConfig(net_arch=(8,))
    learner = make_learner(algo, space, gym.spaces.Discrete(2), seed=0, config=cfg)
    policy = learner.model.policy
    checked = list(policy.q_net.parameters()) if algo == "dqn" else list(policy.parameters())
    learner._check_finite({"loss": 1.0})
    for param in checked:
        for bad in (float("inf"), float("-inf"), float("nan")):
            with torch.no_grad():
                saved = param.clone()
                param.view(-1)[-1] = bad
            with pytest.raises(RptError, match="a weight became NaN/inf"):
                learner._check_finite({"loss": 1.0})
            with torch.no_grad():
                param.copy_(saved)
    learner._check_finite({"loss": 1.0})
    with pytest.raises(RptError, match="the loss became NaN/inf"):
        learner._check_finite({"loss": float("nan")})
    # Finite weights whose sum overflows float32 pass (the sums only send them to the elementwise pass); an inf
    # and a -inf in one tensor, whose sum is NaN, do not.
    with torch.no_grad():
        checked[0].fill_(3e38)
    learner._check_finite({"loss": 1.0})
    with torch.no_grad():
        checked[0].view(-1)[:2] = torch.tensor([float("inf"), float("-inf")])
    with pytest.raises(RptError, match="a weight became NaN/inf"):
        learner._check_finite({"loss": 1.0})


def _drive_dqn(
    cfg: DQNConfig,
    monkeypatch: pytest.MonkeyPatch,
    *,
    dense: bool,
    rows: int,
    rounds: int,
    independent: bool | None = None,
    diagnostics: bool = False,
) -> DQNLearner:
    """A DQN-family learner on a 6-dimensional Box with 3 actions, fed ``rows`` transitions per act/record and
    updated after each, ``rounds`` times; ``dense`` False switches the dense path off (autograd's steps, one by
    one), ``independent`` forces :func:`densegrad.rows_independent`'s answer."""
    space = gym.spaces.Box(-5.0, 5.0, (6,), np.float32)
    learner = make_learner("ddqn" if cfg.double else "dqn", space, gym.spaces.Discrete(3), seed=4, config=cfg)
    learner.enable_diagnostics(diagnostics)
    rng = np.random.default_rng(2)
    with monkeypatch.context() as m:
        if not dense:
            m.setattr(dqn, "_q_chains", lambda policy: None)
        elif independent is not None:
            m.setattr(densegrad, "rows_independent", lambda chain, n: independent)
        for _ in range(rounds):
            obs = rng.normal(size=(rows, 6)).astype(np.float32)
            learner.act(obs, np.arange(rows))
            learner.record(rng.normal(size=rows), obs + 0.1, rng.random(rows) < 0.1, np.zeros(rows, bool))
            learner.maybe_update()
    assert isinstance(learner, DQNLearner)
    return learner


@pytest.mark.parametrize(("double", "loss", "max_grad_norm"), DQN_CASES)
def test_dqn_updates_with_blends_equal_autograd_steps(
    double: bool, loss: str, max_grad_norm: float | None, dense_path: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Whole ``maybe_update`` calls: several rounds of two steps each, target blends between them, minibatches of
    an odd size; the C++ update (one target pass per segment) against autograd's steps one by one."""

    cfg = DQNConfig(net_arch=(40, 24), double=double, loss=loss, max_grad_norm=max_grad_norm,  # type: ignore[arg-type]
                    learning_rate=2e-3, buffer_size=300, batch_size=13, learning_starts=50, random_steps=20,
                    target_update_interval=3, gradient_steps=2, tau=0.2)  # fmt: skip
    fast, slow = (
        _drive_dqn(cfg, monkeypatch, dense=dense, rows=5, rounds=60, diagnostics=True) for dense in (True, False)
    )
    assert fast.n_gradient_steps == slow.n_gradient_steps > 100
    assert fast.n_target_updates == slow.n_target_updates > 30
    assert_same_bits(fast.model.policy, slow.model.policy, fast.model.policy.optimizer, slow.model.policy.optimizer)
    assert fast.take_update_records() == slow.take_update_records()


@pytest.mark.parametrize("double", [False, True])
@pytest.mark.parametrize("independent", [None, False])
def test_small_minibatches_on_wide_layers_equal_autograd_steps(
    double: bool, independent: bool | None, dense_path: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Minibatches of 4 rows through a 256-wide layer, 6 steps per ``maybe_update``: a size at which a BLAS may
    give a row other bits beside other rows (MKL does on the CPU rpt is developed on: this test failed there while
    the dense update stacked minibatches without asking :func:`densegrad.rows_independent`). ``None``: the probe
    decides; ``False``: the probe's answer forced, so the one-minibatch-at-a-time passes run on any CPU."""

    cfg = DQNConfig(net_arch=(256,), double=double, learning_rate=2e-3, buffer_size=300, batch_size=4,
                    learning_starts=50, random_steps=20, target_update_interval=7, tau=0.2)  # fmt: skip
    fast = _drive_dqn(cfg, monkeypatch, dense=True, rows=6, rounds=40, independent=independent)
    slow = _drive_dqn(cfg, monkeypatch, dense=False, rows=6, rounds=40)
    assert fast.n_gradient_steps == slow.n_gradient_steps > 150
    assert_same_bits(fast.model.policy, slow.model.policy, fast.model.policy.optimizer, slow.model.policy.optimizer)


def test_rows_independent_is_measured_once_without_touching_the_generators(monkeypatch: pytest.MonkeyPatch) -> None:
    chain = densegrad.dense_chain(torch.nn.Sequential(torch.nn.Linear(5, 33), torch.nn.Tanh(), torch.nn.Linear(33, 2)))
    assert chain is not None
    monkeypatch.setattr(densegrad, "_INDEPENDENT", {})
    torch_state, numpy_state = torch.get_rng_state(), np.random.get_state(legacy=True)  # noqa: NPY002
    answer = densegrad.rows_independent(chain, 7)
    assert torch.equal(torch.get_rng_state(), torch_state)
    after = np.random.get_state(legacy=True)  # noqa: NPY002
    assert np.array_equal(after[1], numpy_state[1]) and after[2:] == numpy_state[2:]
    assert len(densegrad._INDEPENDENT) == 1
    monkeypatch.setattr(densegrad, "_probe_rows", lambda *args: pytest.fail("probed twice"))
    assert densegrad.rows_independent(chain, 7) is answer


def test_rows_independent_sees_a_product_whose_rows_depend_on_their_neighbours(monkeypatch: pytest.MonkeyPatch) -> None:
    """A product that rounds by the number of rows (a stand-in whose rows depend on their own first entry only,
    nudged in products of more than 9 rows) is told apart from one that does not."""
    chain = densegrad.dense_chain(torch.nn.Sequential(torch.nn.Linear(5, 33), torch.nn.ReLU(), torch.nn.Linear(33, 2)))
    assert chain is not None
    monkeypatch.setattr(densegrad, "_INDEPENDENT", {})

    def by_rows(bias: torch.Tensor, x: torch.Tensor, weight_t: torch.Tensor) -> torch.Tensor:
        out = bias + x[:, :1].expand(x.shape[0], weight_t.shape[1])
        return out + 1e-3 if x.shape[0] > 9 else out

    monkeypatch.setattr(torch, "addmm", by_rows)
    assert densegrad.rows_independent(chain, 3) is False  # 4 blocks of 3 rows are nudged, one block is not
    assert densegrad.rows_independent(chain, 10) is True  # one block or many: all nudged alike


def test_own_numpy_draws_what_the_swapped_in_global_generator_draws() -> None:
    """A learner's numpy stream drawn through ``own_numpy`` (the dense DQN update's replay rows) and through the
    global generator inside ``active`` (SB3's sampler) continue one sequence; the global state is untouched."""
    from rpt_cli.learners.base import GlobalRngStream

    a, b = GlobalRngStream(7, torch.device("cpu")), GlobalRngStream(7, torch.device("cpu"))
    np.random.seed(123)  # noqa: NPY002 - the caller's global state, which neither stream may move
    outer = np.random.get_state(legacy=True)  # noqa: NPY002
    seq_a, seq_b = [], []
    for i in range(6):
        if i % 3 == 2:
            with a.active(torch_rng=False, numpy_rng=True):
                seq_a.append(np.random.randint(0, 1000, size=5))  # noqa: NPY002
        else:
            seq_a.append(a.own_numpy().randint(0, 1000, size=5))
        with b.active(torch_rng=False, numpy_rng=True):
            seq_b.append(np.random.randint(0, 1000, size=5))  # noqa: NPY002
        if i == 3:
            snapshot = a.get_state()
    assert all(np.array_equal(x, y) for x, y in zip(seq_a, seq_b, strict=True))
    after = np.random.get_state(legacy=True)  # noqa: NPY002
    assert after[0] == outer[0] and np.array_equal(after[1], outer[1]) and after[2:] == outer[2:]
    a.set_state(snapshot)  # back to after draw 3: the next draws repeat draws 4 and 5
    assert np.array_equal(a.own_numpy().randint(0, 1000, size=5), seq_b[4])
    with a.active(torch_rng=False, numpy_rng=True):
        assert np.array_equal(np.random.randint(0, 1000, size=5), seq_b[5])  # noqa: NPY002


def test_a_hook_on_any_module_keeps_the_modules_and_autograd() -> None:
    """The dense path calls no module, so a forward hook (on a layer, a container or globally) would never fire:
    the learner then keeps SB3's modules, and goes back to the dense path once the hook is removed."""
    space = gym.spaces.Box(-5.0, 5.0, (4,), np.float32)
    dqn = make_learner("dqn", space, gym.spaces.Discrete(2), seed=0, config=DQNConfig(net_arch=(8,)))
    ppo = make_learner("ppo", space, gym.spaces.Discrete(2), seed=0, config=PPOConfig(net_arch=(8,)))
    assert dqn_steps._q_chains(dqn.model.policy) is not None
    assert ppo_steps._actor_critic_chains(ppo.model.policy) is not None
    calls: list[int] = []
    hooks = [
        dqn.model.policy.q_net.register_forward_hook(lambda m, a, o: calls.append(1)),
        ppo.model.policy.action_net.register_forward_hook(lambda m, a, o: calls.append(2)),
    ]
    assert dqn_steps._q_chains(dqn.model.policy) is None
    assert ppo_steps._actor_critic_chains(ppo.model.policy) is None
    ppo.act(np.zeros((3, 4), np.float32), np.arange(3))
    assert calls == [2]
    for hook in hooks:
        hook.remove()
    assert dqn_steps._q_chains(dqn.model.policy) is not None
    handle = torch.nn.modules.module.register_module_forward_hook(lambda m, a, o: None)
    try:
        assert ppo_steps._actor_critic_chains(ppo.model.policy) is None
    finally:
        handle.remove()
    assert ppo_steps._actor_critic_chains(ppo.model.policy) is not None
