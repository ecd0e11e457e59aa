"""Deterministic evaluation does not depend on the batching (B7): with continuous actions, episode ``j`` of an
evaluation returns the same bits whether it is played alone or beside other episodes, and whatever ``num_envs``.
The rollout loop asks a learned continuous-action policy for blocks of a fixed number of rows there (or one row at
a time), since a row of a batched forward pass need not come out the same bits whatever the number of rows.
Discrete-action policies stay batched (their argmax moves only at a tie); the sidecar's ``batching`` says which
statement an evaluation's file holds."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from gymnasium import spaces

from rpt_cli import rollout
from rpt_cli.config import EvalSettings, load_train_config
from rpt_cli.evaluate import evaluate_run, load_team, play, scripted_team, selfplay
from rpt_cli.rollout import BLOCK_ROWS, EpisodePlan
from rpt_cli.train import run

pytest.importorskip("mpe2")

#: mpe2's simple spread with continuous actions (Box(0, 1, (5,))), two agents, 25-step episodes.
SPREAD = """
from mpe2 import simple_spread_v4


def make():
    return simple_spread_v4.parallel_env(N=2, max_cycles=25, continuous_actions=True)
"""


@pytest.fixture(scope="module")
def spread_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("batching")
    game = root / "spread.py"
    game.write_text(SPREAD)
    out = root / "ippo_seed0"
    cfg = load_train_config(None, {"method": "ippo", "env": f"{game}:make", "timesteps": 1000, "seed": 0,
                                   "out": out})  # fmt: skip
    run(cfg, progress=False)
    return out


def _returns(team: object, seeds: list[int], num_envs: int = 64) -> list[list[float]]:
    """Per episode, the slots' returns at full precision (the CSV rounds them to six decimals)."""
    plan = EpisodePlan.fixed(seeds, len(team.slots))  # type: ignore[attr-defined]
    return [r.slot_returns for r in play(team, plan, seeds[0], True, num_envs=num_envs)]  # type: ignore[arg-type]


def test_continuous_deterministic_episodes_do_not_depend_on_the_batching(spread_run: Path) -> None:
    team = load_team(spread_run)
    together = _returns(team, [5, 6, 7])
    for j, seed in enumerate([5, 6, 7]):
        assert _returns(team, [seed]) == [together[j]], f"episode {j} alone differs"
    # Any number of copies, episodes finishing and restarting in them.
    assert _returns(team, list(range(5, 12)), num_envs=3)[:3] == together
    df_one = selfplay(team, 4, seed=5, deterministic=True, num_envs=1)
    df_many = selfplay(team, 4, seed=5, deterministic=True, num_envs=64)
    assert df_one.equals(df_many)


def test_the_loop_asks_continuous_deterministic_policies_for_fixed_blocks(
    spread_run: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The rows a learned continuous-action policy is asked for: blocks of BLOCK_ROWS when deterministic (one row
    at a time where the blocks were measured to change a row's bits), all running rows at once when sampling
    (whose draws depend on the batch anyway)."""
    team = load_team(spread_run)
    policy = team.target(0).policy
    sizes: list[int] = []
    predict = type(policy).predict

    def counting(self: object, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        sizes.append(len(obs))
        return predict(self, obs, deterministic)  # type: ignore[arg-type]

    monkeypatch.setattr(type(policy), "predict", counting)
    selfplay(team, 3, seed=0, deterministic=True)
    assert set(sizes) == ({BLOCK_ROWS} if rollout.blocks_independent(policy) else {1})
    sizes.clear()
    selfplay(team, 3, seed=0, deterministic=False)
    assert set(sizes) == {3}


def test_one_row_at_a_time_is_batch_free_too(spread_run: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Where the blocks would change a row's bits, the loop asks for one row at a time."""
    monkeypatch.setattr(rollout, "blocks_independent", lambda policy: False)
    team = load_team(spread_run)
    together = _returns(team, [5, 6, 7])
    assert [_returns(team, [s])[0] for s in (5, 6, 7)] == together


class _Rows:
    """A policy stand-in whose actions are its rows' sums, plus ``leak`` times the block's mean."""

    observation_space = spaces.Box(-1.0, 1.0, (3,), np.float32)

    def __init__(self, leak: float) -> None:
        self.leak = leak

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        return obs.sum(axis=1, keepdims=True) + self.leak * obs.mean()


def test_the_block_probe_finds_rows_that_depend_on_their_neighbours() -> None:
    assert rollout.blocks_independent(_Rows(0.0))
    assert not rollout.blocks_independent(_Rows(1e-6))


def test_the_sidecar_says_when_episodes_depend_on_the_batching(spread_run: Path, tmp_path: Path) -> None:
    def batching(run: Path, deterministic: bool) -> str:
        out = tmp_path / f"{run.name}_{deterministic}.csv"
        settings = EvalSettings(episodes=2, deterministic=deterministic)
        evaluate_run(run, "selfplay", settings, out=out)
        return str(json.loads(out.with_suffix(".json").read_text())["batching"])

    assert batching(spread_run, True) == "independent"
    assert batching(spread_run, False) == "dependent"


def test_discrete_and_scripted_batching_statements() -> None:
    from envs.hemac.config import make_config
    from rpt_cli.evaluate import batching
    from rpt_cli.vecenv import EnvSpec

    env = EnvSpec(scenario=make_config("simple_fleet_2q2o"))
    assert batching(scripted_team("greedy", env), True) == "independent up to ties"
    assert batching(scripted_team("random", env), True) == "dependent"
    assert batching(scripted_team("greedy", env), True, scripted_team("random", env)) == "dependent"
