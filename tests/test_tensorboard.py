"""``rpt train --tensorboard``: event files that tensorboard's own reader reads, with the tags docs/training.md lists,
the values of episodes.csv and updates.csv, and the same scalars after a kill and resume as without one."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import SMALL

from rpt_cli.config import load_train_config
from rpt_cli.runfolder import load_run_config
from rpt_cli.tblog import UPDATE_TAGS
from rpt_cli.train import run

event_accumulator = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")

MANUAL = Path(__file__).resolve().parent.parent / "docs" / "training.md"


def train(root: Path, name: str) -> Path:
    config = root / "small.toml"
    config.write_text(SMALL)
    out = root / name
    overrides = {
        "method": "rpt",
        "timesteps": 450,
        "num_envs": 4,
        "eval_every": 500,
        "eval_episodes": 3,
        "checkpoint_every": 600,
        "learner_processes": 0,
        "tensorboard": True,
        "out": out,
        "resumable_checkpoints": "all",
    }  # fmt: skip  (the resume test cuts the finished run back)
    run(load_train_config(config, overrides), progress=False)
    return out


def scalars(run_dir: Path) -> dict[str, list[tuple[int, float]]]:
    acc = event_accumulator.EventAccumulator(str(run_dir / "tensorboard"), size_guidance={"scalars": 0})
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def ref(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return train(tmp_path_factory.mktemp("tb"), "ref")


def test_event_files_hold_the_documented_tags_and_the_run_files_values(ref: Path) -> None:
    got = scalars(ref)
    episodes = rows(ref / "episodes.csv")
    updates = rows(ref / "updates.csv")
    slots = [c.removeprefix("return_") for c in episodes[0] if c.startswith("return_")]
    learners = sorted({r["learner"] for r in updates})
    assert len(learners) == 12
    expected = {"episode/team_return", "episode/length", "episode/captures"}
    expected |= {f"slot_return/{s}" for s in slots}
    for name in learners:
        mine = [r for r in updates if r["learner"] == name]
        expected |= {f"{name}/{tag}" for tag in UPDATE_TAGS if mine[0][tag] != ""}
    expected |= {f"eval/selfplay{suffix}" for suffix in ("", "_ci_low", "_ci_high")}
    assert set(got) == expected
    # One point per episode, at its env step, with its return (float32 in the event file).
    assert [s for s, _ in got["episode/team_return"]] == [int(r["env_steps"]) for r in episodes]
    np.testing.assert_allclose([v for _, v in got["episode/team_return"]],
                               [float(r["team_return"]) for r in episodes], rtol=1e-6, atol=1e-6)  # fmt: skip
    np.testing.assert_allclose([v for _, v in got[f"slot_return/{slots[2]}"]],
                               [float(r[f"return_{slots[2]}"]) for r in episodes], rtol=1e-6, atol=1e-6)  # fmt: skip
    # On-policy learners: one point per update, as in updates.csv (6 significant digits there).
    ppo = next(n for n in learners if n.startswith("ppo_"))
    mine = [r for r in updates if r["learner"] == ppo]
    for tag in ("entropy", "approx_kl", "value_loss", "explained_variance"):
        assert [s for s, _ in got[f"{ppo}/{tag}"]] == [int(r["env_steps"]) for r in mine]
        np.testing.assert_allclose([v for _, v in got[f"{ppo}/{tag}"]], [float(r[tag]) for r in mine],
                                   rtol=1e-5, atol=1e-7)  # fmt: skip
    # DQN-family learners: the mean of their updates per collection window, at the window's last update.
    dqn = next(n for n in learners if n.startswith("dqn_"))
    mine = [r for r in updates if r["learner"] == dqn]
    points = got[f"{dqn}/epsilon"]
    assert 1 <= len(points) < len(mine)
    start = 0
    for step, value in points:
        window = [r for r in mine[start:] if int(r["env_steps"]) <= step]
        assert window and int(window[-1]["env_steps"]) == step
        assert value == pytest.approx(np.mean([float(r["epsilon"]) for r in window]), rel=1e-5)
        start += len(window)
    assert start == len(mine)
    # The periodic evaluations.
    curve = rows(ref / "eval_during_training.csv")
    assert [(s, pytest.approx(v, rel=1e-5)) for s, v in got["eval/selfplay"]] == [
        (int(r["env_steps"]), float(r["mean"])) for r in curve
    ]


def test_the_manual_lists_the_tags() -> None:
    text = MANUAL.read_text()
    for pattern in ("episode/team_return", "episode/length", "episode/captures", "slot_return/<slot>",
                    "<learner>/<metric>", "eval/<condition>"):  # fmt: skip
        assert f"`{pattern}" in text, pattern


def test_resumed_run_has_the_scalars_of_the_uninterrupted_one(ref: Path, tmp_path: Path) -> None:
    out = tmp_path / "cut"
    shutil.copytree(ref, out)
    checkpoints = sorted(p.name for p in (out / "checkpoints").glob("step_*"))
    assert len(checkpoints) >= 2
    for name in checkpoints[1:]:
        shutil.rmtree(out / "checkpoints" / name)
    shutil.rmtree(out / "learners")
    for name in ("DONE", "summary.json"):
        (out / name).unlink()
    run(load_run_config(out), progress=False)
    got, want = scalars(out), scalars(ref)
    assert got.keys() == want.keys()
    for tag in want:
        assert got[tag] == want[tag], tag


def test_missing_tensorboard_is_refused_before_anything_is_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import sys

    from rpt_cli.errors import RptError

    monkeypatch.setitem(sys.modules, "tensorboard", None)  # import tensorboard now fails
    out = tmp_path / "o"
    with pytest.raises(
        RptError, match=r"--tensorboard needs the tensorboard package: pip install 'rpt\[tensorboard\]'"
    ):
        run(load_train_config(None, {"timesteps": 10, "num_envs": 2, "tensorboard": True, "out": out}), progress=False)
    assert not out.exists()


def test_progress_bar_shows_each_learners_latest_entropy_or_epsilon() -> None:
    from collections import deque
    from types import SimpleNamespace

    from rpt_cli.learners.base import UpdateRecord
    from rpt_cli.train import _Progress

    ppo = SimpleNamespace(name="ppo_drone_0", policy=SimpleNamespace(agent_steps=1200))
    dqn = SimpleNamespace(name="dqn_drone_0", policy=SimpleNamespace(agent_steps=900))
    team = SimpleNamespace(trained_members=[ppo, dqn])
    bar = _Progress(False, 10, team)  # type: ignore[arg-type]
    assert bar.info(deque([1.0, 3.0])) == "return 2.0 | ppo_drone_0:1,200 dqn_drone_0:900"
    bar.learner_stats([(ppo, UpdateRecord(10, 5, 1, 4, 1e-4, 0.5, entropy=1.234)),  # type: ignore[list-item]
                       (dqn, UpdateRecord(10, 5, 1, 1, 1e-4, 0.5, epsilon=0.456)),
                       (ppo, UpdateRecord(20, 9, 2, 4, 1e-4, 0.5, entropy=0.9))])  # fmt: skip
    assert bar.info(deque([1.0])) == "return 1.0 | ppo_drone_0:1,200 H=0.90 dqn_drone_0:900 eps=0.46"
