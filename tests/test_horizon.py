"""Equal rollout horizons: under experiments/paper.toml every compared method's on-policy learners get the same
consecutive own steps per stream between update cuts (at least 128), still with 512 transitions per update; the
run folder records the horizon each learner had."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from test_gae import _sb3_gae

from rpt_cli.config import load_train_config
from rpt_cli.errors import RptError
from rpt_cli.learners import A2CConfig, Learner, OnPolicyLearner, PPOConfig, make_learner
from rpt_cli.runfolder import load_run_config
from rpt_cli.team import copies_for_horizon
from rpt_cli.train import run

SLOTS = ["observer_0", "observer_1", "drone_0", "drone_1"]
RPT_CHECKPOINT = 16_000
"""Env steps of the one checkpoint of the RPT run (of 18,000: 3 x 6,000)."""


def test_copies_for_horizon_oracle() -> None:
    # 512 transitions / 128 steps = 4 streams per learner: IPPO one stream per copy, shared PPO two (the role's
    # two slots), RPT's PPO a third of a stream per copy (one member of three drawn per episode).
    assert copies_for_horizon("ippo", SLOTS, 512, 128) == 4
    assert copies_for_horizon("shared-ppo", SLOTS, 512, 128) == 2
    assert copies_for_horizon("rpt", SLOTS, 512, 128) == 12
    assert copies_for_horizon("ddqn", SLOTS, 512, 128) == 4
    assert copies_for_horizon("ippo", SLOTS, 512, 1000) == 1
    with pytest.raises(RptError):
        copies_for_horizon("ippo", SLOTS, 512, 0)


def test_command_line_copies_replace_the_derived_ones(tmp_path: Path) -> None:
    derived = load_train_config(None, {"method": "ippo", "out": tmp_path / "a"})
    assert derived.horizon == 128
    given = load_train_config(None, {"method": "ippo", "num_envs": 8, "out": tmp_path / "b"})
    assert given.horizon == 0 and given.num_envs == 8


@pytest.fixture(scope="module")
def horizons(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict]:
    """Short runs of the three compared methods on the protocol's defaults (horizon 128)."""
    root = tmp_path_factory.mktemp("horizon")
    out = {}
    # Budgets for 5 updates of IPPO's and shared PPO's learners and about 6 of each RPT PPO/A2C member.
    # RPT's run checkpoints once, near its end, for the resume test below (its checkpoint keeps the resume state,
    # which a finished run keeps in none by default).
    for method, steps in (("ippo", 2560), ("shared-ppo", 2560), ("rpt", 6000)):
        cfg = load_train_config(None, {"method": method, "timesteps": steps, "out": root / method, "eval_every": 0,
                                       "checkpoint_every": RPT_CHECKPOINT if method == "rpt" else 0,
                                       "learner_processes": 0, "resumable_checkpoints": "all"})  # fmt: skip
        run(cfg, progress=False)
        out[method] = {**json.loads((root / method / "summary.json").read_text()), "_folder": root / method}
    return out


@pytest.mark.parametrize("method", ["ippo", "shared-ppo", "rpt"])
def test_recorded_horizon_is_equal_across_methods_and_at_least_128(horizons: dict, method: str) -> None:
    summary = horizons[method]
    assert summary["num_envs"] == {"ippo": 4, "shared-ppo": 2, "rpt": 12}[method]
    stats = summary["horizon"]
    assert stats, "no on-policy learner recorded its horizon"
    for name, h in stats.items():
        assert h["updates"] >= 3, name
        # Exactly the paper's 512 transitions per update, also for RPT's learners, which play a varying number of
        # streams at a time (the rows of a step past 512 open the next rollout).
        assert h["transitions_min"] == h["transitions_max"] == h["transitions_per_update"] == 512, name
        assert h["steps_per_stream_min"] <= h["steps_per_stream_mean"] <= h["steps_per_stream_max"], name
    if method in ("ippo", "shared-ppo"):
        # Exactly 128 consecutive own steps per stream at every update, for every learner.
        for name, h in stats.items():
            assert h["horizon_min"] == h["horizon_max"] == 128, name
            assert h["streams_mean"] == 4.0 and h["steps_per_stream_mean"] == 128.0, name
    else:
        # RPT's members play a random number of streams at a time (draws per episode), so the horizon varies by
        # update; over all its on-policy members it averages the others' 128.
        windows = [h["horizon_mean"] for h in stats.values()]
        assert len(windows) == 8  # PPO and A2C in each of the 4 slots
        assert abs(float(np.mean(windows)) - 128) < 0.15 * 128


@pytest.mark.parametrize("method", ["ippo", "shared-ppo", "rpt"])
def test_updates_csv_has_512_transitions_on_every_on_policy_row(horizons: dict, method: str) -> None:
    with open(horizons[method]["_folder"] / "updates.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["algo"] in ("ppo", "a2c")]
    assert rows and {r["transitions"] for r in rows} == {"512"}
    assert {r["algo"] for r in rows} == ({"ppo", "a2c"} if method == "rpt" else {"ppo"})
    for r in rows:
        assert float(r["steps_per_stream"]) == pytest.approx(512 / int(r["streams"]), rel=1e-5)
        assert int(r["horizon"]) >= float(r["steps_per_stream"])  # one row per stream per loop step at most


def test_rpt_resumed_with_carried_rows_equals_the_uninterrupted_run(horizons: dict, tmp_path: Path) -> None:
    """Resumed from a checkpoint at which on-policy members hold rows carried over their last cut (the rows of a
    step past 512), the RPT run writes the same episodes.csv and updates.csv and ends with the same parameters."""
    ref = horizons["rpt"]["_folder"]
    (ckpt,) = sorted((ref / "checkpoints").glob("step_*"))
    with open(ref / "updates.csv", newline="") as f:
        own_at_update = {(r["learner"], int(r["update"])): int(r["own_steps"]) for r in csv.DictReader(f)}
    carrying = []
    for path in sorted(ckpt.glob("*.zip")):
        learner = Learner.load(path)
        if not isinstance(learner, OnPolicyLearner) or learner.n_updates == 0:
            continue
        # Own steps at the last cut past 512 per update: rows carried; no update since, so they are still held.
        carried = own_at_update[(path.stem, learner.n_updates)] - 512 * learner.n_updates
        assert learner.agent_steps - 512 * learner.n_updates == learner.n_buffered
        if carried > 0:
            carrying.append(path.stem)
    assert carrying, "no member holds carried rows at the checkpoint: the test would not cover them"

    cut = tmp_path / "cut"
    shutil.copytree(ref, cut)
    shutil.rmtree(cut / "learners")
    (cut / "DONE").unlink()
    (cut / "summary.json").unlink()
    run(load_run_config(cut), progress=False)
    for name in ("episodes.csv", "updates.csv"):
        assert (cut / name).read_bytes() == (ref / name).read_bytes(), name
    for path in sorted((ref / "learners").glob("*.zip")):
        want = Learner.load(path).model.policy.state_dict()
        got = Learner.load(cut / "learners" / path.name).model.policy.state_dict()
        assert all(torch.equal(want[key], got[key]) for key in want), path.name


def test_horizon_survives_save_and_load(tmp_path: Path) -> None:
    from rpt_cli.learners import Learner, make_learner

    obs_space = __import__("gymnasium").spaces.Box(-1, 1, (3,), np.float32)
    act_space = __import__("gymnasium").spaces.Discrete(2)
    learner = make_learner("ppo", obs_space, act_space, seed=1)
    rng = np.random.default_rng(0)
    for _ in range(130 + 20):  # one update at 128 loop steps (4 streams), then 20 steps held
        learner.act(rng.standard_normal((4, 3)).astype(np.float32), np.arange(4))
        learner.record(np.zeros(4, np.float32), rng.standard_normal((4, 3)).astype(np.float32),
                       np.zeros(4, bool), np.zeros(4, bool))  # fmt: skip
        learner.maybe_update()
    before = learner.horizon_stats
    assert before["updates"] == 1 and before["horizon_min"] == 128
    learner.save(tmp_path / "l.zip")
    loaded = Learner.load(tmp_path / "l.zip")
    assert loaded.horizon_stats == before  # type: ignore[attr-defined]
    state = learner.get_state()
    assert state["horizon"]["window"] == 22


# ---------------------------------------------------------------- exactly n_steps per update, the rest carried

OBS3 = gym.spaces.Box(-100.0, 100.0, (3,), np.float32)
ACT2 = gym.spaces.Discrete(2)


def _learner(kind: str, n_steps: int, seed: int = 0) -> OnPolicyLearner:
    """A small PPO (``ppo-fast``: rpt's update; ``ppo-sb3``: SB3's ``PPO.train()``) or A2C learner."""
    cfg: A2CConfig | PPOConfig
    if kind == "a2c":
        cfg = A2CConfig(n_steps=n_steps, minibatch_size=2, net_arch=(8,), normalize_obs=False)
    else:
        cfg = PPOConfig(n_steps=n_steps, batch_size=2, n_epochs=2, net_arch=(8,), normalize_obs=False,
                        fast_update=kind == "ppo-fast")  # fmt: skip
    learner = make_learner(kind[:3], OBS3, ACT2, seed=seed, config=cfg)
    assert isinstance(learner, OnPolicyLearner)
    return learner


def _spy_rollouts(learner: OnPolicyLearner, monkeypatch: pytest.MonkeyPatch) -> list[Any]:
    """The batch of every update as the learner hands it to GAE (both update paths go through _advantages)."""
    taken: list[Any] = []
    advantages = learner._advantages

    def spy(batch: Any) -> Any:
        taken.append(batch)
        return advantages(batch)

    monkeypatch.setattr(learner, "_advantages", spy)
    return taken


@pytest.mark.parametrize("kind", ["ppo-fast", "ppo-sb3", "a2c"])
def test_uneven_records_update_on_exactly_n_steps_and_carry_the_rest(
    kind: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Records of 7, 12, 5, 12, 7, 5 rows (distinct streams within each) into n_steps = 16: updates after the 2nd,
    4th and 6th record, each on the next 16 rows in insertion order; the rows past a cut stay held (3, then 4,
    then none) and open the next rollout, with the values and log-probabilities they were acted with."""
    learner = _learner(kind, 16)
    taken = _spy_rollouts(learner, monkeypatch)
    rng = np.random.default_rng(4)
    sizes = [7, 12, 5, 12, 7, 5]
    row = 0
    acted: list[tuple[int, float, float]] = []  # per row in insertion order: stream, act-time value and log-prob
    held, updates = [], []
    for k in sizes:
        streams = rng.permutation(12)[:k]
        # Observation column 0 numbers the row in insertion order, so the rollouts can be read back.
        obs = np.column_stack([np.arange(row, row + k), rng.uniform(-1, 1, (k, 2))]).astype(np.float32)
        learner.act(obs, streams)
        pending = learner._pending
        acted += zip(streams.tolist(), pending.values.tolist(), pending.log_probs.tolist(), strict=True)
        row += k
        learner.record(rng.normal(size=k), obs + 1, np.zeros(k, bool), np.zeros(k, bool))
        learner.maybe_update()
        held.append(learner.n_buffered)
        updates.append(learner.n_updates)
    assert held == [7, 3, 8, 4, 11, 0]
    assert updates == [0, 1, 1, 2, 2, 3]
    assert len(taken) == 3
    for i, batch in enumerate(taken):
        rows = np.arange(16 * i, 16 * (i + 1))
        np.testing.assert_array_equal(batch.obs[:, 0], rows)
        assert batch.stream_ids.tolist() == [acted[r][0] for r in rows]
        # Carried rows (16-18 and 32-35) keep what the policy of an update ago gave them at act time.
        np.testing.assert_array_equal(batch.values, np.array([acted[r][1] for r in rows], np.float32))
        np.testing.assert_array_equal(batch.log_probs, np.array([acted[r][2] for r in rows], np.float32))
    # Loop steps each rollout spans (a record split by a cut counts in both): records 1-2, 2-4, 4-6.
    assert [w for w, _, _ in learner._horizon_log] == [2, 3, 3]
    stats = learner.horizon_stats
    assert stats["transitions_min"] == stats["transitions_max"] == stats["transitions_per_update"] == 16
    assert stats["updates"] == 3 and stats["horizon_min"] == 2 and stats["horizon_max"] == 3


def test_a_record_of_several_rollouts_updates_once_per_n_steps() -> None:
    """A record bigger than n_steps: one update per n_steps of it within the one maybe_update call, the rest held."""
    learner = _learner("ppo-fast", 4)
    learner.enable_diagnostics(True)
    rng = np.random.default_rng(5)
    learner.act(rng.uniform(-1, 1, (10, 3)).astype(np.float32), np.arange(10))
    learner.record(np.ones(10), rng.uniform(-1, 1, (10, 3)).astype(np.float32), np.zeros(10, bool),
                   np.zeros(10, bool))  # fmt: skip
    stats = learner.maybe_update(env_steps=7)
    assert stats is not None and stats["n_samples"] == 4.0
    assert learner.n_updates == 2 and learner.n_buffered == 2
    records = learner.take_update_records()
    assert [(r.update, r.transitions, r.streams, r.horizon) for r in records] == [(1, 4, 4, 1), (2, 4, 4, 1)]
    assert learner.maybe_update() is None


def test_gae_across_the_cut_equals_sb3_per_stream(monkeypatch: pytest.MonkeyPatch) -> None:
    """n_steps = 6 over three streams whose records the cuts split; the oracle is SB3's own GAE run on each stream's
    rows of each rollout alone (``test_gae._sb3_gae``), with the test's own rewards (truncation folded with γ·V(final
    obs)), the values each row was acted with, and at the cut V(next obs) of the pre-update value net.

    Records (stream order as recorded), cut after 6 rows each time:
      r0 [A B]   r1 [A B C(truncated)]   r2 [C A B(terminated)] -> rollout 1 = r0 r1 C@r2; A@r2 B@r2 carried
      r3 [A C]   r4 [B A C]                                     -> rollout 2 = A@r2 B@r2 r3 B@r4 A@r4; C@r4 carried
    Rollout 1 bootstraps A and B from V(obs at r2) (their rows there are past the cut) and C from V(next obs at r2);
    rollout 2 starts A and B with the carried rows, ends B's first segment at its termination, bootstraps A from
    V(next obs at r4) and C from V(obs at r4) with the value net after the first update.
    """
    learner = _learner("ppo-sb3", 6, seed=2)
    policy = learner.model.policy
    cfg = learner._config
    rng = np.random.default_rng(6)
    a, b, c = 5, 9, 2

    def value(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return policy.predict_values(torch.as_tensor(obs, dtype=torch.float32)).flatten().numpy()

    captured: list[dict[str, np.ndarray]] = []
    gae_of = learner._advantages

    def spy(batch: Any) -> Any:
        result = gae_of(batch)
        # Called before the update: the test's own V(next obs) with the same (pre-update) net.
        captured.append({"ids": batch.stream_ids.copy(), "values": batch.values.copy(),
                         "next": value(batch.next_obs), "adv": result.advantages.copy()})  # fmt: skip
        return result

    monkeypatch.setattr(learner, "_advantages", spy)
    schedule = [[a, b], [a, b, c], [c, a, b], [a, c], [b, a, c]]
    truncate, terminate = {(1, c)}, {(2, b)}
    current = {s: rng.uniform(-1, 1, 3).astype(np.float32) for s in (a, b, c)}
    fed: list[dict[str, object]] = []
    for step, streams in enumerate(schedule):
        obs = np.stack([current[s] for s in streams])
        learner.act(obs, streams)
        k = len(streams)
        nxt = rng.uniform(-1, 1, (k, 3)).astype(np.float32)
        rew = rng.normal(size=k).astype(np.float32)
        term = np.array([(step, s) in terminate for s in streams])
        trunc = np.array([(step, s) in truncate for s in streams])
        folded = rew.copy()
        for i, s in enumerate(streams):
            if trunc[i]:
                folded[i] += np.float32(cfg.gamma) * value(nxt[i][None])[0]
            fed.append({"stream": s, "reward": folded[i], "end": bool(term[i] or trunc[i])})
            current[s] = rng.uniform(-1, 1, 3).astype(np.float32) if term[i] or trunc[i] else nxt[i]
        learner.record(rew, nxt, term, trunc)
        learner.maybe_update()
    assert learner.n_updates == 2 and learner.n_buffered == 1 and len(captured) == 2
    assert captured[0]["ids"].tolist() == [a, b, a, b, c, c]
    assert captured[1]["ids"].tolist() == [a, b, a, c, b, a]
    for i, got in enumerate(captured):
        rows = fed[6 * i : 6 * (i + 1)]
        ids = got["ids"]
        for stream in (a, b, c):
            mine = np.flatnonzero(ids == stream)
            rewards = np.array([rows[j]["reward"] for j in mine], np.float32)
            dones = np.array([rows[j]["end"] for j in mine])
            last = 0.0 if dones[-1] else float(got["next"][mine[-1]])
            adv, _ = _sb3_gae(rewards, got["values"][mine], dones, last, cfg.gamma, cfg.gae_lambda)
            np.testing.assert_allclose(got["adv"][mine], adv, rtol=1e-5, atol=1e-6)


def test_carried_rows_survive_save_and_load(tmp_path: Path) -> None:
    """Saved while holding rows carried over a cut (and newer ones), a loaded learner continues bit-equal."""
    rng = np.random.default_rng(8)
    data = []
    for k in [5, 6, 3, 7, 2, 6, 4, 5]:
        data.append((rng.uniform(-1, 1, (k, 3)).astype(np.float32), rng.permutation(8)[:k], rng.normal(size=k),
                     rng.uniform(-1, 1, (k, 3)).astype(np.float32), rng.random(k) < 0.2))  # fmt: skip

    def feed(learner: Learner, items: list[Any]) -> None:
        for obs, ids, rew, nxt, ends in items:
            learner.act(obs, ids)
            learner.record(rew, nxt, ends, np.zeros(len(ids), bool))
            learner.maybe_update()

    whole = _learner("ppo-fast", 8, seed=3)
    feed(whole, data)
    part = _learner("ppo-fast", 8, seed=3)
    feed(part, data[:3])  # 14 rows: one update on 8, then 3 rows of the 2nd record carried and the 3rd's held
    assert part.n_updates == 1 and part.n_buffered == 6 and part.get_state()["horizon"]["window"] == 2
    part.save(tmp_path / "part.zip")
    loaded = Learner.load(tmp_path / "part.zip")
    feed(loaded, data[3:])
    assert loaded.n_updates == whole.n_updates == 4 and loaded.n_buffered == whole.n_buffered
    assert isinstance(loaded, OnPolicyLearner)
    assert loaded.horizon_stats == whole.horizon_stats
    want, got = whole.model.policy.state_dict(), loaded.model.policy.state_dict()
    assert all(torch.equal(want[key], got[key]) for key in want)
