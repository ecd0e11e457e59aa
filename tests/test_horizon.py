"""Equal rollout horizons: under experiments/paper.toml every compared method's on-policy learners get the same
consecutive own steps per stream between update cuts (at least 128), still with 512 transitions per update; the
run folder records the horizon each learner had."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from rpt_cli.config import load_train_config
from rpt_cli.errors import RptError
from rpt_cli.team import copies_for_horizon
from rpt_cli.train import run

SLOTS = ["observer_0", "observer_1", "drone_0", "drone_1"]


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
    for method, steps in (("ippo", 2560), ("shared-ppo", 2560), ("rpt", 6000)):
        cfg = load_train_config(None, {"method": method, "timesteps": steps, "out": root / method,
                                       "eval_every": 0, "checkpoint_every": 0, "learner_processes": 0})  # fmt: skip
        run(cfg, progress=False)
        out[method] = json.loads((root / method / "summary.json").read_text())
    return out


@pytest.mark.parametrize("method", ["ippo", "shared-ppo", "rpt"])
def test_recorded_horizon_is_equal_across_methods_and_at_least_128(horizons: dict, method: str) -> None:
    summary = horizons[method]
    assert summary["num_envs"] == {"ippo": 4, "shared-ppo": 2, "rpt": 12}[method]
    stats = summary["horizon"]
    assert stats, "no on-policy learner recorded its horizon"
    for name, h in stats.items():
        assert h["updates"] >= 3, name
        # Still the paper's 512 transitions per update (a step can add a few rows past 512 for RPT's learners,
        # which play a varying number of streams at a time).
        assert h["transitions_min"] >= 512 and h["transitions_max"] <= 512 + 12, name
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
