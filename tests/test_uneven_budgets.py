"""Budgets that do not divide by the number of copies finish (for every method, with and without a periodic
evaluator, on HeMAC and on --env), and an agent that leaves before its copy ends sees its own end."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rpt_cli.config import load_train_config
from rpt_cli.rollout import RolloutLoop
from rpt_cli.rotation import RotationScheduler
from rpt_cli.team import build_team
from rpt_cli.train import run
from rpt_cli.vecenv import ParallelVecEnv, load_factory

LEAVING = f"{Path(__file__).parent / 'leaving_env.py'}:make"


@pytest.mark.parametrize("method", ["ippo", "shared-ppo", "rpt", "ddqn", "a2c", "dqn", "scripted:greedy"])
def test_uneven_budget_without_evaluator_finishes(method: str, tmp_path: Path) -> None:
    # 1,000 env steps on 64 copies: the loop stops at 1,024, past the budget, with no evaluator and no checkpoint.
    out = tmp_path / "run"
    cfg = load_train_config(None, {"method": method, "timesteps": 1000, "num_envs": 64, "eval_every": 0,
                                   "learner_processes": 0, "out": out})  # fmt: skip
    run(cfg, progress=False)
    assert (out / "DONE").exists() and (out / "summary.json").exists()
    pool = 3 if method == "rpt" else 1
    assert json.loads((out / "summary.json").read_text())["env_steps"] == -(-1000 * pool // 64) * 64


def test_uneven_budget_with_an_evaluator_finishes(tmp_path: Path) -> None:
    out = tmp_path / "run"
    cfg = load_train_config(None, {"method": "ippo", "timesteps": 1000, "num_envs": 64, "eval_every": 300,
                                   "eval_episodes": 2, "learner_processes": 0, "out": out})  # fmt: skip
    run(cfg, progress=False)
    assert (out / "DONE").exists()
    steps = [int(line.split(",")[0]) for line in (out / "eval_during_training.csv").read_text().splitlines()[1:]]
    assert steps[0] == 0 and steps[-1] == 1024


@pytest.mark.parametrize("method", ["ippo", "rpt"])
def test_env_run_with_uneven_budget_finishes(method: str, tmp_path: Path) -> None:
    out = tmp_path / "run"
    cfg = load_train_config(None, {"method": method, "env": LEAVING, "timesteps": 50, "num_envs": 3,
                                   "learner_processes": 0, "out": out})  # fmt: skip
    run(cfg, progress=False)
    assert (out / "DONE").exists()


class Recorder:
    """A member that acts 0 and keeps what the loop routes to it."""

    algo = "scripted"

    def __init__(self) -> None:
        self.agent_steps = 0
        self.n_updates = 0
        self.rows: list[tuple[Any, ...]] = []
        self._streams: np.ndarray = np.zeros(0, np.int64)

    def act(self, obs: np.ndarray, streams: np.ndarray) -> np.ndarray:
        self._streams = np.asarray(streams)
        return np.zeros(len(obs), np.int64)

    def record(self, rewards: Any, next_obs: Any, terminated: Any, truncated: Any) -> None:
        for i, s in enumerate(self._streams):
            self.rows.append((int(s), bool(terminated[i]), bool(truncated[i])))
        self.agent_steps += len(self._streams)

    def maybe_update(self, env_steps: int | None = None) -> None:
        return None


def test_an_agent_that_leaves_early_sees_its_own_end_and_nothing_after() -> None:
    env = ParallelVecEnv(load_factory(LEAVING), 2)
    team = build_team("scripted:random", env.slots, env.observation_spaces, env.action_spaces, seed=0, hparams={})
    recorders = [Recorder(), Recorder()]
    for m, r in zip(team.members, recorders, strict=True):
        m.policy = r
    loop = RolloutLoop(env, team, RotationScheduler([1, 1], seed=0), seed=0, training=True)
    records = []
    for _ in range(14):  # two episodes of 7 steps in each copy
        records += loop.step()
    a_rows, b_rows = recorders[0].rows, recorders[1].rows
    # Agent a: 7 steps per episode, truncated at its last; agent b: 3 steps, terminated at its 3rd, then nothing
    # until its copy resets.
    assert len(a_rows) == 2 * 2 * 7 and len(b_rows) == 2 * 2 * 3
    for copy in range(2):
        b = [r for r in b_rows if r[0] == copy * 2 + 1]
        assert [t for _, t, _ in b] == [False, False, True] * 2
        assert not any(tr for _, _, tr in b)
        a = [r for r in a_rows if r[0] == copy * 2]
        assert [tr for _, _, tr in a] == ([False] * 6 + [True]) * 2
    assert len(records) == 4 and all(r.length == 7 for r in records)
