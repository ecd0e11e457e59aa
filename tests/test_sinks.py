"""The sinks of ``rpt_cli/sinks.py`` on their own: the rows each writes, and on a resume the rows each keeps (those
the checkpoint knows of) and drops (those the killed process wrote after it). End-to-end resumes are in
tests/test_resume.py, tests/test_updates.py and tests/test_tensorboard.py."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Any

from rpt_cli.evaluate import CURVE_COLUMNS
from rpt_cli.learners.base import UpdateRecord
from rpt_cli.rollout import EpisodeRecord
from rpt_cli.runfolder import RunFolder
from rpt_cli.sinks import (
    EPISODE_COLUMNS_DOC,
    UPDATE_COLUMNS,
    UPDATE_COLUMNS_DOC,
    EpisodesCsv,
    EvalCsv,
    ProgressBar,
    Sink,
    UpdatesCsv,
)

PPO = SimpleNamespace(name="ppo_drone_0", algo="ppo", slots=[0], policy=SimpleNamespace(agent_steps=0))
TEAM: Any = SimpleNamespace(slots=["drone_0"], trained_members=[PPO])
EPISODES_HEADER = "episode,copy,env_steps,length,team_return,captures,end_reason,member_drone_0,return_drone_0,"
EPISODES_HEADER += "agent_steps_ppo_drone_0\r\n"


def episode(k: int) -> EpisodeRecord:
    return EpisodeRecord(episode=k, copy=0, env_steps=10 * (k + 1), length=10, team_return=k + 0.5,
                         slot_returns=[k + 0.5], captures=0, end_reason="time_limit", members=["ppo_drone_0"],
                         agent_steps={PPO.name: k})  # fmt: skip


def episode_line(k: int) -> str:
    return f"{k},0,{10 * (k + 1)},10,{k + 0.5},0,time_limit,ppo_drone_0,{k + 0.5},{k}\r\n"


def update(k: int) -> tuple[Any, UpdateRecord]:
    return PPO, UpdateRecord(100 * k, 50 * k, k, 4, 0.0003, 0.5, entropy=1.0 / 3)


def write_episodes(folder: RunFolder, keep: int | None, ks: range) -> None:
    sink = EpisodesCsv(folder, TEAM, keep)
    sink.on_episodes(0, [episode(k) for k in ks])
    sink.close()


def test_episodes_csv_writes_a_row_per_episode_and_its_column_doc(tmp_path: Path) -> None:
    folder = RunFolder(tmp_path)
    write_episodes(folder, None, range(2))
    assert folder.episodes.read_bytes().decode() == EPISODES_HEADER + episode_line(0) + episode_line(1)
    assert folder.episodes_doc.read_text() == EPISODE_COLUMNS_DOC


def test_a_resumed_episodes_csv_keeps_the_checkpoints_rows_and_continues(tmp_path: Path) -> None:
    folder = RunFolder(tmp_path)
    write_episodes(folder, None, range(3))  # the killed process wrote 3 episodes; its checkpoint knew of 1
    write_episodes(folder, 1, range(1, 3))  # the resumed run plays episodes 1 and 2 again
    assert folder.episodes.read_bytes().decode() == EPISODES_HEADER + "".join(episode_line(k) for k in range(3))
    # Without the file (nothing to continue) a resumed run starts it anew.
    folder.episodes.unlink()
    write_episodes(folder, 1, range(1, 2))
    assert folder.episodes.read_bytes().decode() == EPISODES_HEADER + episode_line(1)


def test_updates_csv_keeps_the_checkpoints_rows_on_a_resume(tmp_path: Path) -> None:
    folder = RunFolder(tmp_path)
    sink = UpdatesCsv(folder, TEAM, None)
    sink.on_updates([update(1), update(2), update(3)])
    sink.close()
    sink = UpdatesCsv(folder, TEAM, 2)
    sink.on_updates([update(4)])
    sink.close()
    lines = folder.updates.read_text().splitlines()
    assert lines[0] == ",".join(UPDATE_COLUMNS)
    assert [line.split(",")[:6] for line in lines[1:]] == [
        [str(100 * k), "ppo_drone_0", "ppo", "drone_0", str(50 * k), str(k)] for k in (1, 2, 4)
    ]
    assert lines[1].split(",")[UPDATE_COLUMNS.index("entropy")] == "0.333333"  # 6 significant digits
    assert folder.updates_doc.read_text() == UPDATE_COLUMNS_DOC


def test_eval_csv_keeps_the_evaluations_up_to_the_checkpoint(tmp_path: Path) -> None:
    path = tmp_path / "eval_during_training.csv"
    rows = [[steps, *range(len(CURVE_COLUMNS) - 1)] for steps in (0, 1000, 2000)]
    sink = EvalCsv(path, None)
    assert sink.last_env_steps == -1
    sink.on_evaluation(rows)
    sink.close()
    sink = EvalCsv(path, 1500)  # a checkpoint at 1,500 env steps: the evaluation at 2,000 is made again
    assert sink.last_env_steps == 1000
    sink.on_evaluation(rows[2:])
    sink.close()
    assert path.read_text().splitlines() == [",".join(CURVE_COLUMNS), *(",".join(map(str, r)) for r in rows)]
    sink = EvalCsv(tmp_path / "none.csv", 1500)
    assert sink.last_env_steps == -1
    sink.close()


def test_a_sink_ignores_the_events_it_does_not_override() -> None:
    sink = Sink()
    sink.on_episodes(10, [episode(0)])
    sink.on_updates([update(1)])
    sink.on_evaluation([[0]])
    sink.on_checkpoint()
    sink.close()


def test_the_progress_bar_keeps_the_recent_returns_and_learner_stats() -> None:
    bar = ProgressBar(False, 100, TEAM)
    bar.on_episodes(20, [episode(0), episode(1)])
    bar.on_updates([update(1)])
    assert bar.info(bar.recent) == "return 1.0 | ppo_drone_0:0 H=0.33"
    bar.close()
