"""updates.csv: one row per learner update, the documented columns, and nothing of it changes training.

Learner level: a learner with diagnostics on ends bit-equal (parameters and generators) to one with them off, for
every update path (PPO's own minibatch loop, SB3's PPO.train() and A2C.train(), DQN with and without gradient
clipping), and its records hold finite values where they apply. Run level: IPPO and RPT runs (RPT's DQN members
update within the budget) have one row per update of every member, the same file with learners in this process and
in two worker processes, the same file after a kill and resume, and --no-diagnostics writes none and leaves
episodes.csv as it was.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import shutil
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from conftest import SMALL
from typer.testing import CliRunner

from rpt_cli.cli import app
from rpt_cli.config import load_train_config
from rpt_cli.learners import A2CConfig, DQNConfig, Learner, PPOConfig, make_learner
from rpt_cli.learners.base import UpdateRecord
from rpt_cli.runfolder import UPDATES, UPDATES_DOC, load_run_config
from rpt_cli.train import UPDATE_COLUMNS, UPDATE_COLUMNS_DOC, run

OBS = gym.spaces.Box(-3.0, 3.0, (4,), np.float32)
DISCRETE = gym.spaces.Discrete(3)
BOX = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)

ON_POLICY = ("policy_loss", "value_loss", "entropy", "explained_variance", "transitions", "horizon", "streams",
             "steps_per_stream")  # fmt: skip
PPO_ONLY = ("approx_kl", "clip_fraction")
FLOATS = ("grad_norm", "policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction", "explained_variance")
DQN_ONLY = ("loss", "q_mean", "target_mean", "epsilon", "replay_size")

PPO = PPOConfig(n_steps=24, batch_size=8, n_epochs=2, net_arch=(16,))
CASES: dict[str, tuple[str, Any, gym.spaces.Space[Any]]] = {
    "ppo-fast": ("ppo", PPO, DISCRETE),
    "ppo-sb3-train": ("ppo", dataclasses.replace(PPO, fast_update=False), DISCRETE),
    "ppo-box": ("ppo", PPO, BOX),
    "a2c-minibatches": ("a2c", A2CConfig(n_steps=24, minibatch_size=8, net_arch=(16,)), DISCRETE),
    "a2c-full-batch": ("a2c", A2CConfig(n_steps=24, minibatch_size=None, net_arch=(16,)), BOX),
    "dqn": ("dqn", DQNConfig(buffer_size=60, batch_size=8, random_steps=4, learning_starts=10, net_arch=(16,)),
            DISCRETE),
    "ddqn-clipped": ("ddqn", DQNConfig(buffer_size=60, batch_size=8, random_steps=4, learning_starts=10,
                     net_arch=(16,), double=True, max_grad_norm=0.5, loss="huber", update_interval=2), DISCRETE),
}  # fmt: skip


def drive(learner: Learner, steps: int = 30, k: int = 3) -> None:
    """``steps`` loop steps of ``k`` streams of made-up data, with episode ends, tagged with a fake env-step clock."""
    rng = np.random.default_rng(11)
    obs = rng.normal(size=(k, 4)).astype(np.float32)
    for step in range(steps):
        learner.act(obs, np.arange(k))
        nxt = rng.normal(size=(k, 4)).astype(np.float32)
        learner.record(rng.normal(size=k), nxt, rng.random(k) < 0.1, rng.random(k) < 0.05)
        learner.maybe_update(env_steps=10 * (step + 1))
        obs = nxt


@pytest.mark.parametrize("case", sorted(CASES))
def test_diagnostics_leave_the_learner_bit_equal(case: str) -> None:
    algo, cfg, actions = CASES[case]
    learners = []
    for on in (False, True):
        learner = make_learner(algo, OBS, actions, seed=3, config=cfg)
        learner.enable_diagnostics(on)
        drive(learner)
        learners.append(learner)
    off, on = learners
    for key, tensor in off.model.policy.state_dict().items():
        assert torch.equal(tensor, on.model.policy.state_dict()[key]), (case, key)
    for key in ("torch_cpu", "numpy"):
        assert repr(off.get_state()["rng"]["train"][key]) == repr(on.get_state()["rng"]["train"][key]), (case, key)
    assert off.take_update_records() == []
    records = on.take_update_records()
    assert on.take_update_records() == []  # taken once
    updates = on.n_updates
    assert records and records[-1].update == updates
    if algo in ("ppo", "a2c"):
        assert [r.update for r in records] == list(range(1, updates + 1))
    own = [r.own_steps for r in records]
    assert own == sorted(own) and all(r.env_steps == 10 * r.own_steps // 3 for r in records)
    for r in records:
        applies = ON_POLICY + (PPO_ONLY if algo == "ppo" else ()) if algo in ("ppo", "a2c") else DQN_ONLY
        for name in (*applies, "gradient_steps", "learning_rate", "grad_norm"):
            value = getattr(r, name)
            assert value is not None and math.isfinite(value), (case, name, value)
        for name in set(UpdateRecord._fields) - {*applies, "env_steps", "own_steps", "update", "gradient_steps",
                                                 "learning_rate", "grad_norm"}:  # fmt: skip
            assert getattr(r, name) is None, (case, name)
        assert r.grad_norm is not None and r.grad_norm > 0
        assert r.learning_rate == cfg.learning_rate
    if case == "ppo-fast":
        assert all(r.gradient_steps == 2 * 3 and r.transitions == 24 and r.horizon == 8 for r in records)
    if algo in ("dqn", "ddqn"):
        assert all(r.replay_size is not None and r.replay_size <= 60 for r in records)


def test_ppo_update_paths_report_the_same_diagnostics() -> None:
    """rpt's PPO minibatch loop and SB3's PPO.train() make the same updates (bit-equal, tested elsewhere), so they
    report the same numbers: the gradient norms the fast loop keeps are those SB3's train() discards."""
    records = {}
    for fast in (True, False):
        learner = make_learner("ppo", OBS, DISCRETE, seed=5, config=dataclasses.replace(PPO, fast_update=fast))
        learner.enable_diagnostics()
        drive(learner)
        records[fast] = learner.take_update_records()
    assert len(records[True]) == len(records[False]) > 0
    for a, b in zip(records[True], records[False], strict=True):
        assert a._replace(**dict.fromkeys(FLOATS, 0.0)) == b._replace(**dict.fromkeys(FLOATS, 0.0))
        for name in FLOATS:
            # Float32 rounding apart (approx_kl, ~1e-7 here, is mostly rounding of (ratio - 1) - log ratio).
            assert getattr(a, name) == pytest.approx(getattr(b, name), rel=1e-4, abs=1e-6), name


def test_dqn_gradient_norm_without_clipping_is_what_clipping_would_see() -> None:
    """Unclipped, DQN measures the norm itself (at an update's last gradient step); a clip that never bites
    (max_grad_norm=1e9 scales every gradient by exactly 1.0) trains the same and returns clip_grad_norm_'s own norm.
    With one gradient step per update the two are the same number."""
    _, cfg, actions = CASES["dqn"]
    records = {}
    for clip in (None, 1e9):
        learner = make_learner("dqn", OBS, actions, seed=3, config=dataclasses.replace(cfg, max_grad_norm=clip))
        learner.enable_diagnostics()
        drive(learner, k=1)
        records[clip] = learner.take_update_records()
    assert len(records[None]) == len(records[1e9]) == 20  # own steps 11..30
    assert records[None] == records[1e9]


def test_the_doc_names_every_column() -> None:
    lines = [line for line in UPDATE_COLUMNS_DOC.splitlines() if line and not line[0].isspace()]
    assert [line.split()[0] for line in lines[:-1]] == UPDATE_COLUMNS
    assert lines[-1].startswith("An empty cell")
    assert UPDATE_COLUMNS[:6] == ["env_steps", "learner", "algo", "slots", "own_steps", "update"]


# ------------------------------------------------------------------------------------------- runs


def train(tmp_path: Path, name: str, method: str, timesteps: int, **kw: Any) -> Path:
    config = tmp_path / "small.toml"
    config.write_text(SMALL)
    out = tmp_path / name
    overrides = {"method": method, "timesteps": timesteps, "num_envs": 4, "eval_every": 0, "out": out,
                 "learner_processes": 0, **kw}  # fmt: skip
    run(load_train_config(config, overrides), progress=False)
    return out


def read_rows(out: Path) -> list[dict[str, str]]:
    with open(out / UPDATES, newline="") as f:
        reader = csv.DictReader(f)
        assert reader.fieldnames == UPDATE_COLUMNS
        return list(reader)


def check_rows(out: Path) -> None:
    """One row per update of every member, in loop order, with the values that apply to its algorithm."""
    rows = read_rows(out)
    assert (out / UPDATES_DOC).read_text() == UPDATE_COLUMNS_DOC
    summary = json.loads((out / "summary.json").read_text())
    team = json.loads((out / "team.json").read_text())
    members = [m["name"] for m in team["members"]]
    order = [(int(r["env_steps"]), members.index(r["learner"])) for r in rows]
    assert order == sorted(order) and len(set(order)) == len(order)
    for m in team["members"]:
        mine = [r for r in rows if r["learner"] == m["name"]]
        updates = summary["updates"][m["name"]]
        assert updates > 0 and mine, m["name"]
        assert {r["algo"] for r in mine} == {m["algo"]}
        assert {r["slots"] for r in mine} == {"+".join(team["slots"][k] for k in m["slots"])}
        counts = [int(r["update"]) for r in mine]
        if m["algo"] in ("ppo", "a2c"):
            assert counts == list(range(1, updates + 1)), m["name"]  # exactly one row per update
            applies: tuple[str, ...] = ON_POLICY + (PPO_ONLY if m["algo"] == "ppo" else ())
        else:
            # DQN: a row per maybe_update that ran update rounds; its count is the rounds so far.
            assert counts == sorted(set(counts)) and counts[-1] == updates, m["name"]
            applies = DQN_ONLY
        own = [int(r["own_steps"]) for r in mine]
        assert own == sorted(own) and own[-1] <= summary["agent_steps"][m["name"]]
        for r in mine:
            for name in (*applies, "gradient_steps", "learning_rate", "grad_norm"):
                assert r[name] != "" and math.isfinite(float(r[name])), (m["name"], name, r[name])
            for name in set(UPDATE_COLUMNS[6:]) - {*applies, "gradient_steps", "learning_rate", "grad_norm"}:
                assert r[name] == "", (m["name"], name)


def test_ippo_run_writes_one_row_per_update_and_no_diagnostics_writes_none(tmp_path: Path) -> None:
    on = train(tmp_path, "on", "ippo", 600)
    check_rows(on)
    off = tmp_path / "off"
    r = CliRunner().invoke(app, ["train", "--method", "ippo", "--timesteps", "600", "--num-envs", "4",
                                 "--eval-every", "0", "--learner-processes", "0", "--no-diagnostics", "--no-progress",
                                 "--config", str(tmp_path / "small.toml"), "--out", str(off)])  # fmt: skip
    assert r.exit_code == 0, r.output
    assert not (off / UPDATES).exists() and not (off / UPDATES_DOC).exists()
    assert "diagnostics = false" in (off / "config.toml").read_text()
    assert (off / "episodes.csv").read_bytes() == (on / "episodes.csv").read_bytes()
    for zip_path in sorted((on / "learners").glob("*.zip")):
        a = Learner.load(zip_path).model.policy.state_dict()
        b = Learner.load(off / "learners" / zip_path.name).model.policy.state_dict()
        assert all(torch.equal(a[key], b[key]) for key in a), zip_path.name


def test_rpt_run_same_rows_in_worker_processes_and_after_resume(tmp_path: Path) -> None:
    ref = train(tmp_path, "ref", "rpt", 450, checkpoint_every=600, resumable_checkpoints="all")
    check_rows(ref)
    workers = train(tmp_path, "workers", "rpt", 450, checkpoint_every=600, learner_processes=2)
    assert (workers / UPDATES).read_bytes() == (ref / UPDATES).read_bytes()
    assert (workers / "episodes.csv").read_bytes() == (ref / "episodes.csv").read_bytes()

    # Killed after the first checkpoint (later checkpoints, the final policies and DONE gone; updates.csv longer
    # than the checkpoint knows), then resumed: the same file, none lost, none written twice.
    cut = tmp_path / "cut"
    shutil.copytree(ref, cut)
    for ckpt in (cut / "checkpoints").glob("step_*"):
        if ckpt.name > "step_0000000600":
            shutil.rmtree(ckpt)
    shutil.rmtree(cut / "learners")
    (cut / "DONE").unlink()
    (cut / "summary.json").unlink()
    assert [p.name for p in (cut / "checkpoints").glob("step_*")] == ["step_0000000600"]
    rows_at_600 = sum(1 for r in read_rows(cut) if int(r["env_steps"]) <= 600)
    assert 0 < rows_at_600 < len(read_rows(cut))
    run(load_run_config(cut), progress=False)
    assert (cut / UPDATES).read_bytes() == (ref / UPDATES).read_bytes()
    assert (cut / "episodes.csv").read_bytes() == (ref / "episodes.csv").read_bytes()
