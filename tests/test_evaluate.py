"""Evaluation of a trained run on fixed episode seeds: paired with scripted baselines, deterministic, errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from envs.hemac.episodes import run_scripted_episodes
from rpt_cli.config import load_train_config
from rpt_cli.errors import RptError
from rpt_cli.evaluate import evaluate_run
from rpt_cli.train import run


@pytest.fixture(scope="module")
def ippo_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "ippo"
    run(load_train_config(None, {"method": "ippo", "timesteps": 600, "num_envs": 4, "out": out}), progress=False)
    return out


def test_evaluation_is_repeatable_and_seeded(ippo_run: Path) -> None:
    a = evaluate_run(ippo_run, episodes=6, seed=10)
    b = evaluate_run(ippo_run, episodes=6, seed=10)
    c = evaluate_run(ippo_run, episodes=6, seed=11)
    assert np.array_equal(a.team_return, b.team_return) and np.array_equal(a.length, b.length)
    # Episode j is seeded seed + j: shifting the seed by one shifts the episodes by one.
    assert np.array_equal(a.length[1:], c.length[:-1])


def test_scripted_run_evaluates_like_the_scripted_runner(tmp_path: Path) -> None:
    out = tmp_path / "bc"
    run(load_train_config(None, {"method": "scripted:brake-circle", "timesteps": 10, "num_envs": 2, "out": out}),
        progress=False)  # fmt: skip
    got = evaluate_run(out, episodes=5, seed=20)
    ref = run_scripted_episodes("simple_fleet_2q2o", "brake-circle", 5, seed=20)
    assert np.array_equal(got.team_return, ref.team_return) and np.array_equal(got.length, ref.length)


def test_missing_run_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(RptError, match="not a run folder"):
        evaluate_run(tmp_path / "nope")
