"""The sinks of ``rpt_cli/sinks.py`` on their own: the rows each writes, and on a resume the rows each keeps (those
the checkpoint knows of) and drops (those the killed process wrote after it, a torn one too), or the file it refuses
(one that lacks rows the checkpoint knows of). End-to-end resumes are in tests/test_resume.py,
tests/test_torn_records.py, tests/test_updates.py and tests/test_tensorboard.py."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from rpt_cli.errors import RptError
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
    resume_plan,
)

PPO = SimpleNamespace(name="ppo_drone_0", algo="ppo", slots=[0], policy=SimpleNamespace(agent_steps=0))
TEAM: Any = SimpleNamespace(slots=["drone_0"], trained_members=[PPO], team_roles=())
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


CHECKPOINT = Path("checkpoints/step_0000000030")


def plan(folder: RunFolder, env_steps: int, episodes: int, updates: int | None = None,
         evaluations: list[int] | None = None) -> Any:  # fmt: skip
    """What a resume from a checkpoint at ``env_steps`` that counted ``episodes`` episodes and ``updates`` update rows
    keeps of each file (evaluations: one row each at these env steps)."""
    return resume_plan(folder, TEAM, CHECKPOINT, env_steps, episodes, updates, evaluations, 1)


def refusal(folder: RunFolder, env_steps: int, episodes: int, **kw: Any) -> str:
    """The one line a resume of ``plan(folder, env_steps, episodes, **kw)`` is refused with."""
    with pytest.raises(RptError) as err:
        plan(folder, env_steps, episodes, **kw)
    return str(err.value)


def write_episodes(folder: RunFolder, resume: Any, ks: range) -> None:
    sink = EpisodesCsv(folder, TEAM, resume)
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
    with open(folder.episodes, "ab") as f:
        f.write(episode_line(3).encode()[:7])  # and the kill tore the row of a fourth
    cut = plan(folder, 10, 1).episodes
    assert (cut.rows, cut.dropped, cut.torn) == (1, 3, 1)
    assert cut.describe("episodes") == ("episodes.csv: kept the 1 episodes the checkpoint knows of, dropped 3 rows "
                                        "written after it (1 of them torn)")  # fmt: skip
    write_episodes(folder, cut, range(1, 3))  # the resumed run plays episodes 1 and 2 again
    assert folder.episodes.read_bytes().decode() == EPISODES_HEADER + "".join(episode_line(k) for k in range(3))
    assert plan(folder, 30, 3).episodes.describe("episodes") is None  # nothing after the checkpoint's rows


@pytest.mark.parametrize(
    ("content", "problem"),
    [
        (None, "episodes.csv is missing, and checkpoint step_0000000030 knows of 2 episodes in it"),
        (EPISODES_HEADER + episode_line(0), "episodes.csv holds 1 episodes but checkpoint step_0000000030 knows of 2"),
        (EPISODES_HEADER + episode_line(0) + episode_line(1)[:5], "line 3 of episodes.csv is torn, within the 2"),
        (EPISODES_HEADER + episode_line(0) + episode_line(1)[:5] + episode_line(2),
         "line 3 of episodes.csv is torn (12 fields, not 10), within the 2 episodes"),
        (EPISODES_HEADER + episode_line(0) + episode_line(2), "line 3 of episodes.csv is episode 2, not episode 1"),
        (EPISODES_HEADER + episode_line(0) + episode_line(1).replace("20", "40", 1),
         "line 3 of episodes.csv is an episode that ended at env step 40, after the checkpoint's 30"),
        (EPISODES_HEADER.replace("copy", "cpy") + episode_line(0) + episode_line(1),
         "episodes.csv starts with another header than this run's"),
        ("", "episodes.csv is empty"),
    ],
)  # fmt: skip
def test_a_resume_refuses_an_episodes_csv_without_the_checkpoints_rows(
    content: str | None, problem: str, tmp_path: Path
) -> None:
    folder = RunFolder(tmp_path)
    if content is not None:
        folder.episodes.write_bytes(content.encode())
    with pytest.raises(RptError) as err:
        plan(folder, 30, 2)
    assert str(err.value).startswith(f"cannot resume {tmp_path}: {problem}"), err.value
    assert str(err.value).endswith("; restore episodes.csv from a copy, or start the run over with --force (its "
                                   f"command is in {tmp_path / 'command.txt'})")  # fmt: skip


def test_with_no_rows_to_keep_a_damaged_or_missing_file_starts_anew(tmp_path: Path) -> None:
    folder = RunFolder(tmp_path)
    assert plan(folder, 4, 0).episodes.size == 0
    folder.episodes.write_bytes(b"episode,co")  # a header torn by the kill
    cut = plan(folder, 4, 0).episodes
    assert cut.size == 0
    write_episodes(folder, cut, range(1))
    assert folder.episodes.read_bytes().decode() == EPISODES_HEADER + episode_line(0)


def test_updates_csv_keeps_the_checkpoints_rows_on_a_resume(tmp_path: Path) -> None:
    folder = RunFolder(tmp_path)
    write_episodes(folder, None, range(1))
    sink = UpdatesCsv(folder, TEAM, None)
    sink.on_updates([update(1), update(2), update(3)])
    sink.close()
    resumed = plan(folder, 250, 1, updates=2)
    assert resumed.updates is not None and (resumed.updates.rows, resumed.updates.dropped) == (2, 1)
    sink = UpdatesCsv(folder, TEAM, resumed.updates)
    sink.on_updates([update(4)])
    sink.close()
    lines = folder.updates.read_text().splitlines()
    assert lines[0] == ",".join(UPDATE_COLUMNS)
    assert [line.split(",")[:6] for line in lines[1:]] == [
        [str(100 * k), "ppo_drone_0", "ppo", "drone_0", str(50 * k), str(k)] for k in (1, 2, 4)
    ]
    assert lines[1].split(",")[UPDATE_COLUMNS.index("entropy")] == "0.333333"  # 6 significant digits
    assert folder.updates_doc.read_text() == UPDATE_COLUMNS_DOC
    # A checkpoint that knows of more rows than the file holds (or rows after its env steps) is refused.
    assert "updates.csv holds 3 update rows but checkpoint step_0000000030 knows of 4" in refusal(
        folder, 500, 1, updates=4
    )
    assert "line 4 of updates.csv is an update at env step 400, after the checkpoint's" in refusal(
        folder, 250, 1, updates=3
    )
    # Without updates.csv in the plan (no diagnostics, or a checkpoint older than the file): nothing is checked.
    assert plan(folder, 250, 1).updates is None


def test_eval_csv_keeps_the_evaluations_up_to_the_checkpoint(tmp_path: Path) -> None:
    folder = RunFolder(tmp_path)
    write_episodes(folder, None, range(1))
    path = folder.eval_during_training
    rows = [[steps, *range(len(CURVE_COLUMNS) - 1)] for steps in (0, 1000, 2000)]
    sink = EvalCsv(path, None)
    assert sink.last_env_steps == -1
    sink.on_evaluation(rows)
    sink.close()
    cut = plan(folder, 1500, 1, evaluations=[0, 1000]).evaluations  # the evaluation at 2,000 is made again
    assert cut is not None and (cut.rows, cut.dropped) == (2, 1)
    sink = EvalCsv(path, cut)
    assert sink.last_env_steps == 1000
    sink.on_evaluation(rows[2:])
    sink.close()
    assert path.read_text().splitlines() == [",".join(CURVE_COLUMNS), *(",".join(map(str, r)) for r in rows)]
    # The evaluation at the checkpoint's own step is kept when it is there, and made again when it is not (a run
    # stopped by a signal checkpoints before it).
    at_2000 = plan(folder, 2000, 1, evaluations=[0, 1000, 2000]).evaluations
    assert at_2000 is not None and (at_2000.rows, at_2000.last) == (3, [str(x) for x in rows[2]])
    with open(path, "rb+") as f:
        f.truncate(len(path.read_bytes()) - 5)  # the row at 2,000 torn
    at_2000 = plan(folder, 2000, 1, evaluations=[0, 1000, 2000]).evaluations
    assert at_2000 is not None and (at_2000.rows, at_2000.torn, at_2000.last) == (2, 1, [str(x) for x in rows[1]])
    # One before the checkpoint's step missing: refused.
    assert "line 3 of eval_during_training.csv is an evaluation at env step 1000, not" in refusal(
        folder, 1500, 1, evaluations=[0, 500, 1000]
    )
    path.unlink()
    assert "eval_during_training.csv is missing, and checkpoint step_0000000030 knows" in refusal(
        folder, 1500, 1, evaluations=[0, 1000]
    )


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
