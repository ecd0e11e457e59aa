"""Learners in worker processes give exactly the results of in-process learners."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from rpt_cli.config import load_train_config
from rpt_cli.errors import RptError
from rpt_cli.learners import Learner
from rpt_cli.learners.backend.remote import LearnerPool
from rpt_cli.train import run


def test_remote_run_equals_local_run(tmp_path: Path) -> None:
    outs = {}
    for procs in (0, 2):
        out = tmp_path / f"p{procs}"
        cfg = load_train_config(
            None,
            {"method": "ippo", "timesteps": 1600, "num_envs": 4, "out": out, "learner_processes": procs},
        )
        run(cfg, progress=False)
        outs[procs] = out
    assert (outs[0] / "episodes.csv").read_bytes() == (outs[2] / "episodes.csv").read_bytes()
    assert (outs[0] / "summary.json").read_text().split('"seconds"')[0] == (outs[2] / "summary.json").read_text().split(
        '"seconds"'
    )[0]
    for zip_path in sorted((outs[0] / "learners").glob("*.zip")):
        a = Learner.load(zip_path).model.policy.state_dict()
        b = Learner.load(outs[2] / "learners" / zip_path.name).model.policy.state_dict()
        for key in a:
            assert torch.equal(a[key], b[key]), (zip_path.name, key)


def test_errors_in_a_worker_reach_the_caller() -> None:
    import gymnasium as gym
    import numpy as np

    with LearnerPool(1) as pool:
        with pytest.raises(RptError, match="Discrete"):
            pool.make("dqn", gym.spaces.Box(-1, 1, (2,), np.float32), gym.spaces.Box(-1, 1, (2,), np.float32), seed=0)
        learner = pool.make("ppo", gym.spaces.Box(-1, 1, (2,), np.float32), gym.spaces.Discrete(2), seed=0)
        with pytest.raises(RptError, match="shape"):
            learner.act(np.zeros((3, 5), np.float32), np.arange(3))
