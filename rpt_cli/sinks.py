"""Where the training loop's events go: the sinks that write a run's episodes.csv, updates.csv,
eval_during_training.csv and TensorBoard event files, and draw the progress bar.

``rpt_cli.train`` runs the rollout loop and tells every sink what happened, in the order it happened:

=================  ====================================================================================
event              when, with what
=================  ====================================================================================
``on_episodes``    after every loop step: the run's env steps and the episodes the step finished
``on_updates``     every ``UPDATES_EVERY`` env steps (rpt_cli.train), before each checkpoint and at the end:
                   the learners' update records since the last call (none with ``[train] diagnostics`` off)
``on_evaluation``  after each periodic evaluation (``eval_every``): its rows of eval_during_training.csv
``on_checkpoint``  before a checkpoint is written: everything told so far is on disk
``close``          at the end of the run, however it ends
=================  ====================================================================================

A resumed run continues the files of the killed process. Before anything is written, ``resume_plan`` checks each
CSV file against what the checkpoint knows of it (``resume_cut``: the header, then the rows the checkpoint counts,
each complete and the one it should be: episode k on row k, no update or evaluation after the checkpoint's env
steps). What the killed process wrote after them (whole rows, or a row torn by the kill) is dropped; a file that
lacks rows the checkpoint knows of (deleted, cut short, a torn row among them) is refused in one line, since the
resumed run cannot write them again. Each sink is then opened with its cut, so the resumed run's files are those
of an uninterrupted run.
"""

from __future__ import annotations

import csv
import os
import time
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from rpt_cli.errors import RptError
from rpt_cli.evaluate import CURVE_COLUMNS
from rpt_cli.learners.base import UpdateRecord
from rpt_cli.rollout import EpisodeRecord
from rpt_cli.runfolder import RunFolder
from rpt_cli.tblog import TensorBoardLog
from rpt_cli.team import Member, Team

EPISODE_COLUMNS_DOC = """\
episode            index of the episode in the run, in the order episodes finished
copy               env copy that played it
env_steps          env steps of the whole run when it finished (all copies)
length             cycles in the episode
team_return        sum of every agent's rewards over the episode (with --team: of the team's agents alone)
opponent_return    with --team only: sum of the other agents' (the opponents') rewards
captures           targets captured in the episode
end_reason         why it ended (time_limit, drone_out_of_search_area, ...)
member_<slot>      the pool member that played <slot> in this episode
return_<slot>      <slot>'s own return
agent_steps_<m>    transitions learner <m> had recorded when the episode finished
"""

UPDATE_COLUMNS_DOC = """\
env_steps          env steps of the whole run (all copies) at the end of the step after which the update ran
learner            the member that updated (a learners/<learner>.zip)
algo               its algorithm: ppo, a2c, dqn or ddqn
slots              the slots it may play, joined by '+' (shared PPO: every slot of its role)
own_steps          transitions the learner had recorded when it updated (its agent steps)
update             its update count after this update. PPO, A2C: one per rollout, one row each. DQN: one per
                   update round (every update_interval own steps); a row is one maybe_update call and covers
                   the rounds since the previous row (more than one when a step gave the learner several rows)
gradient_steps     optimiser steps in this update (PPO: epochs x minibatches; A2C: minibatches; DQN: rounds x
                   gradient_steps)
learning_rate      the optimiser's learning rate
grad_norm          global L2 norm of the gradients before clipping (what clip_grad_norm_ returns), mean over the
                   gradient steps; DQN without clipping (max_grad_norm none, the paper's): the same norm at the
                   update's last gradient step (a pass over the gradients at every step would cost ~3 %)
policy_loss        PPO: the clipped surrogate loss; A2C: the policy-gradient loss (means over the minibatches)
value_loss         PPO, A2C: MSE of the value net against the lambda-returns, mean over the minibatches
entropy            PPO, A2C: mean entropy of the policy (nats) on the minibatches (the negative of SB3's
                   entropy_loss)
approx_kl          PPO: SB3's estimate of KL(old || new), mean((ratio - 1) - log ratio), mean over the minibatches
clip_fraction      PPO: fraction of samples whose probability ratio left [1 - clip_range, 1 + clip_range]
explained_variance PPO, A2C: 1 - Var(returns - values) / Var(returns) over the rollout: act-time values against
                   the lambda-returns, as SB3 computes it (1 is perfect, 0 no better than a constant)
transitions        PPO, A2C: transitions in the rollout: exactly n_steps (the rollout is cut there; rows past the
                   cut open the next rollout)
horizon            PPO, A2C: loop steps whose transitions are in the rollout (a step split by an update cut counts
                   in both): the consecutive own steps of a stream it played throughout (summary.json's horizon_*
                   summarise this column)
streams            PPO, A2C: distinct streams (env copy, slot) in the rollout
steps_per_stream   PPO, A2C: transitions per stream, transitions / streams
loss               DQN: TD loss (MSE or Huber), mean over the gradient steps
q_mean             DQN: mean Q(s, a) of the online net on the replayed actions
target_mean        DQN: mean TD target r + gamma (1 - terminated) Q_target(s', a')
epsilon            DQN: epsilon of the next epsilon-greedy action
replay_size        DQN: transitions held in the replay buffer
An empty cell: the column does not apply to the learner's algorithm. Floats have 6 significant digits.
"""
#: The columns of updates.csv: the loop's (env_steps, learner, algo, slots), then the record's.
UPDATE_COLUMNS = ["env_steps", "learner", "algo", "slots", *UpdateRecord._fields[1:]]


def episode_columns(team: Team) -> list[str]:
    cols = ["episode", "copy", "env_steps", "length", "team_return"]
    cols += ["opponent_return"] if team.team_roles else []
    cols += ["captures", "end_reason"]
    cols += [f"member_{s}" for s in team.slots]
    cols += [f"return_{s}" for s in team.slots]
    cols += [f"agent_steps_{m.name}" for m in team.trained_members]
    return cols


def episode_row(rec: EpisodeRecord, team: Team) -> list[Any]:
    row: list[Any] = [rec.episode, rec.copy, rec.env_steps, rec.length, round(rec.team_return, 6)]
    if team.team_roles:
        assert rec.opponent_return is not None  # the loop's records of a named team carry it
        row.append(round(rec.opponent_return, 6))
    row += [rec.captures, rec.end_reason]
    row += rec.members
    row += [round(r, 6) for r in rec.slot_returns]
    row += [rec.agent_steps[m.name] for m in team.trained_members]
    return row


def update_row(member: Member, record: UpdateRecord, team: Team) -> list[Any]:
    """One row of updates.csv (columns: UPDATE_COLUMNS)."""
    slots = "+".join(team.slots[k] for k in member.slots)
    cells = [_cell(v) for v in record[1:]]
    return [record.env_steps, member.name, member.algo, slots, *cells]


def _cell(value: float | int | None) -> Any:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.6g}"
    return value


class Sink:
    """What the training loop tells a run's outputs. A sink overrides the events it writes; the rest do nothing."""

    def on_episodes(self, env_steps: int, records: list[EpisodeRecord]) -> None:
        """After every loop step: the run's env steps (all copies) and the episodes that step finished."""

    def on_updates(self, records: list[tuple[Member, UpdateRecord]]) -> None:
        """The learners' update records collected since the last call, in the order the updates happened."""

    def on_evaluation(self, rows: list[list[Any]]) -> None:
        """One periodic evaluation: its rows of eval_during_training.csv (columns: ``CURVE_COLUMNS``)."""

    def on_checkpoint(self) -> None:
        """A checkpoint is written next, and it counts what the sinks hold: put everything on disk."""

    def close(self) -> None:
        """The run ended (finished, stopped at a checkpoint, or failed)."""


class CsvSink(Sink):
    """An append-only CSV file of the run folder: a new file starts with its header; a resumed one (``resume``, from
    ``resume_cut``) is cut back to what the checkpoint knows of and continued."""

    def __init__(self, path: Path, header: list[str], resume: CsvCut | None) -> None:
        #: Whether this run continues the file of a killed process (a checkpoint was loaded and holds rows of it).
        self.appending = resume is not None and resume.size > 0
        if resume is not None and self.appending:
            resume.apply()
        self.file = open(path, "a" if self.appending else "w", newline="")
        self.writer = csv.writer(self.file)
        if not self.appending:
            self.writer.writerow(header)

    def on_checkpoint(self) -> None:
        self.file.flush()
        os.fsync(self.file.fileno())

    def close(self) -> None:
        if not self.file.closed:
            self.on_checkpoint()
            self.file.close()


class EpisodesCsv(CsvSink):
    """episodes.csv, one row per finished episode, and its column doc (episodes.columns.txt) beside it.

    ``resume``: on a resume, the file's cut (``resume_plan``): the episodes the checkpoint knows of are kept, the
    killed process's rows after them dropped."""

    def __init__(self, folder: RunFolder, team: Team, resume: CsvCut | None) -> None:
        self.team = team
        super().__init__(folder.episodes, episode_columns(team), resume)
        if not self.appending:
            folder.episodes_doc.write_text(EPISODE_COLUMNS_DOC)

    def on_episodes(self, env_steps: int, records: list[EpisodeRecord]) -> None:
        # Buffered: the file goes to disk at each checkpoint (a resume keeps only the rows the checkpoint knows of)
        # and at the end.
        self.writer.writerows(episode_row(rec, self.team) for rec in records)


class UpdatesCsv(CsvSink):
    """updates.csv, one row per learner update with its diagnostics, and its column doc (updates.columns.txt).

    ``resume``: on a resume, the file's cut (``resume_plan``): the update rows the checkpoint knows of are kept,
    the killed process's rows after them dropped."""

    def __init__(self, folder: RunFolder, team: Team, resume: CsvCut | None) -> None:
        self.team = team
        folder.updates_doc.write_text(UPDATE_COLUMNS_DOC)
        super().__init__(folder.updates, UPDATE_COLUMNS, resume)

    def on_updates(self, records: list[tuple[Member, UpdateRecord]]) -> None:
        self.writer.writerows(update_row(m, r, self.team) for m, r in records)
        self.file.flush()


class EvalCsv(CsvSink):
    """eval_during_training.csv, the periodic evaluations (columns: ``rpt_cli.evaluate.CURVE_COLUMNS``).

    ``resume``: on a resume, the file's cut (``resume_plan``): the evaluations made up to the checkpoint are kept,
    those made after it dropped (the resumed run makes them again)."""

    def __init__(self, path: Path, resume: CsvCut | None) -> None:
        super().__init__(path, CURVE_COLUMNS, resume)
        #: The env steps of the last evaluation the file holds (-1: none).
        self.last_env_steps = int(resume.last[0]) if resume is not None and resume.last is not None else -1

    def on_evaluation(self, rows: list[list[Any]]) -> None:
        self.writer.writerows(rows)
        self.file.flush()


class TensorBoardSink(Sink):
    """TensorBoard event files in tensorboard/ (the tags: ``rpt_cli.tblog``).

    ``resumed_at``: on a resume, the checkpoint's env steps. The writer purges the points the killed process wrote
    after it (TensorBoard drops steps >= purge_step; those at the checkpoint's step were written before it)."""

    def __init__(self, folder: Path, team: Team, resumed_at: int | None) -> None:
        self.log = TensorBoardLog(folder, team, None if resumed_at is None else resumed_at + 1)

    def on_episodes(self, env_steps: int, records: list[EpisodeRecord]) -> None:
        for rec in records:
            self.log.episode(rec)

    def on_updates(self, records: list[tuple[Member, UpdateRecord]]) -> None:
        self.log.updates(records)

    def on_evaluation(self, rows: list[list[Any]]) -> None:
        self.log.evaluation([dict(zip(CURVE_COLUMNS, row, strict=True)) for row in rows])

    def on_checkpoint(self) -> None:
        self.log.flush()

    def close(self) -> None:
        self.log.close()


class ProgressBar(Sink):
    """A rich progress bar: env steps, recent team return, per learner its agent steps and latest entropy or ε (seen
    as the run collects update records, every 8,192 env steps), ETA. ``env_steps``: where the run starts."""

    def __init__(self, enabled: bool, total: int, team: Team, env_steps: int = 0) -> None:
        self.enabled = enabled
        self.total = total
        self.team = team
        #: The team returns of the last 100 episodes.
        self.recent: deque[float] = deque(maxlen=100)
        self._last = 0.0
        self._closed = False
        self._stats: dict[str, str] = {}
        if enabled:
            from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

            self.progress = Progress(
                TextColumn("[bold]train"),
                BarColumn(),
                TextColumn("{task.completed:,}/{task.total:,} env steps"),
                TimeElapsedColumn(),
                TextColumn("ETA"),
                TimeRemainingColumn(),
                TextColumn("{task.fields[info]}"),
                transient=False,
            )
            self.progress.start()
            self.task = self.progress.add_task("train", total=self.total, info="")
            self.update(env_steps, self.recent)

    def on_episodes(self, env_steps: int, records: list[EpisodeRecord]) -> None:
        self.recent.extend(rec.team_return for rec in records)
        self.update(env_steps, self.recent)

    def on_updates(self, records: list[tuple[Member, UpdateRecord]]) -> None:
        self.learner_stats(records)

    def learner_stats(self, records: list[tuple[Member, UpdateRecord]]) -> None:
        """Keep each learner's latest entropy (PPO, A2C) or epsilon (DQN family) from its update records."""
        for member, record in records:
            if record.entropy is not None:
                self._stats[member.name] = f"H={record.entropy:.2f}"
            elif record.epsilon is not None:
                self._stats[member.name] = f"eps={record.epsilon:.2f}"

    def update(self, steps: int, recent: deque[float]) -> None:
        """Redraw, at most twice a second (and at the end)."""
        if not self.enabled:
            return
        now = time.perf_counter()
        if now - self._last < 0.5 and steps < self.total:
            return
        self._last = now
        self.progress.update(self.task, completed=min(steps, self.total), info=self.info(recent))

    def info(self, recent: deque[float]) -> str:
        """Recent return, then per learner (the first four): agent steps and latest entropy or epsilon."""
        ret = f"return {np.mean(recent):.1f}" if recent else "return -"
        learners = " ".join(
            f"{m.name}:{m.policy.agent_steps:,}" + (f" {self._stats[m.name]}" if m.name in self._stats else "")
            for m in self.team.trained_members[:4]
        )
        more = " …" if len(self.team.trained_members) > 4 else ""
        return f"{ret} | {learners}{more}"

    def close(self) -> None:
        if self.enabled and not self._closed:
            self._closed = True
            self.progress.stop()


def _lost_rows_hint(path: Path) -> str:
    """The way on from a CSV file that lacks rows its checkpoint knows of, in every message that refuses one."""
    return (f"restore {path.name} from a copy, or start the run over with --force (its command is in "
            f"{RunFolder(path.parent).command})")  # fmt: skip


#: Checks row ``index`` (0-based, after the header) of a file being resumed: None if it is the row the checkpoint
#: expects there, else what is wrong with it ("holds episode 7, not 5").
RowCheck = Callable[[int, list[str]], str | None]


class CsvCut(NamedTuple):
    """What a resumed run keeps of a CSV file the killed process wrote (made by ``resume_cut``)."""

    path: Path
    size: int
    """Bytes kept (the header and ``rows`` rows); 0: the file starts anew (the checkpoint knows none of its rows)."""
    rows: int
    """Rows kept: those the checkpoint knows of."""
    dropped: int
    """Rows after them, written after the checkpoint (a torn one included), that the cut drops."""
    torn: int
    """How many of the dropped rows are torn (cut mid-write by the kill, or run together with the next)."""
    last: list[str] | None
    """The last row kept (None: none)."""

    def apply(self) -> None:
        """Cut the file back to its first ``size`` bytes (a prefix: what is kept is never rewritten)."""
        if self.path.stat().st_size > self.size:
            os.truncate(self.path, self.size)

    def describe(self, what: str) -> str | None:
        """What the cut does, for a line on stderr; None when it drops nothing."""
        if not self.dropped:
            return None
        torn = f" ({'it is' if self.dropped == 1 else f'{self.torn} of them'} torn)" if self.torn else ""
        return (f"{self.path.name}: kept the {self.rows:,} {what} the checkpoint knows of, dropped {self.dropped:,} "
                f"row{'s' if self.dropped != 1 else ''} written after it{torn}")  # fmt: skip


def resume_cut(
    path: Path, header: Sequence[str], rows: int, checkpoint: str, what: str, check: RowCheck, optional: int = 0
) -> CsvCut:
    """Check a CSV file a resumed run continues against its checkpoint, and say what to keep of it.

    The checkpoint (named ``checkpoint``) knows of the file's first ``rows`` rows (``what``: "episodes"): the
    header must be ``header``, and each of those rows complete (a line end, one field per column) and accepted by
    ``check``. The next ``optional`` rows are kept too when all of them are complete and accepted (the evaluation
    made at the checkpoint's own step, which a run stopped by a signal has not made: the resumed run makes it).
    Everything after is dropped. A file that lacks one of the ``rows`` rows (deleted, cut short, a torn or foreign
    row among them) is refused in one line naming it and the way on: the resumed run cannot write them again. With
    ``rows`` 0 nothing can be lost, and a missing or damaged file starts anew."""
    run = path.parent
    fresh = CsvCut(path, 0, 0, 0, 0, None)

    def refuse(problem: str) -> RptError:
        return RptError(f"cannot resume {run}: {problem}; {_lost_rows_hint(path)}")

    if not path.is_file():
        if rows == 0:
            return fresh
        raise refuse(f"{path.name} is missing, and checkpoint {checkpoint} knows of {rows:,} {what} in it")
    data = path.read_bytes()
    lines = data.split(b"\n")
    tail = lines.pop()  # b"" when the file ends with a line end; else a row torn mid-write
    parsed = list(csv.reader(line.decode("utf-8", "replace") for line in lines))
    if not parsed or parsed[0] != list(header):
        if rows == 0:
            return fresh
        damage = "is empty" if not data else "does not start with its header line" if not parsed else (
            "starts with another header than this run's")  # fmt: skip
        raise refuse(f"{path.name} {damage} (checkpoint {checkpoint} knows of {rows:,} {what} in it)")
    body = parsed[1:]

    def problem_at(index: int) -> str | None:
        """What is wrong with row ``index`` (None: it is whole and the row the checkpoint expects there)."""
        if index >= len(body):
            return "torn" if tail else "missing"
        row = body[index]
        if len(row) != len(header):
            return f"torn ({len(row)} fields, not {len(header)})"
        try:
            return check(index, row)
        except (ValueError, IndexError):
            return "not a row of this file"

    for index in range(rows):
        problem = problem_at(index)
        if problem == "missing":
            raise refuse(f"{path.name} holds {index:,} {what} but checkpoint {checkpoint} knows of {rows:,}")
        if problem is not None:
            raise refuse(f"line {index + 2} of {path.name} is {problem}, within the {rows:,} {what} checkpoint "
                         f"{checkpoint} knows of")  # fmt: skip
    keep = rows
    if optional and all(problem_at(rows + k) is None for k in range(optional)):
        keep += optional
    size = sum(len(line) + 1 for line in lines[: keep + 1])
    dropped = len(body) - keep + (1 if tail else 0)
    torn = (1 if tail else 0) + sum(1 for r in body[keep:] if len(r) != len(header))
    return CsvCut(path, size, keep, dropped, torn, body[keep - 1] if keep else None)


class ResumePlan(NamedTuple):
    """The cuts of a resumed run's CSV files (``resume_plan``); None: the file is not written, or starts anew."""

    episodes: CsvCut
    updates: CsvCut | None
    evaluations: CsvCut | None

    def notes(self) -> list[str]:
        """One line per file the resume cuts back (rows the killed process wrote after the checkpoint)."""
        cuts = ((self.episodes, "episodes"), (self.updates, "update rows"), (self.evaluations, "evaluation rows"))
        return [note for cut, what in cuts if cut is not None and (note := cut.describe(what)) is not None]


def resume_plan(
    folder: RunFolder,
    team: Team,
    checkpoint: Path,
    env_steps: int,
    episodes: int,
    updates: int | None,
    evaluations: Sequence[int] | None,
    rows_per_evaluation: int,
) -> ResumePlan:
    """Check every CSV file a run resumed from ``checkpoint`` continues, before anything is written, and cut none
    yet: the checkpoint was made at ``env_steps`` and counted ``episodes`` episodes and ``updates`` update rows
    (None: updates.csv is not written, or the checkpoint is older than updates.csv and the file starts anew);
    ``evaluations``: the env steps of the periodic evaluations up to it (``rpt_cli.train.evaluation_steps``; None:
    no periodic evaluation), each ``rows_per_evaluation`` rows. Raises ``RptError`` (one line) for a file the run
    cannot continue."""
    name = checkpoint.name

    def episode_row_check(index: int, row: list[str]) -> str | None:
        if int(row[0]) != index:
            return f"episode {row[0]}, not episode {index}"
        if int(row[2]) > env_steps:
            return f"an episode that ended at env step {row[2]}, after the checkpoint's {env_steps}"
        return None

    def updates_row_check(index: int, row: list[str]) -> str | None:
        if int(row[0]) > env_steps:
            return f"an update at env step {row[0]}, after the checkpoint's {env_steps}"
        return None

    cut_episodes = resume_cut(folder.episodes, episode_columns(team), episodes, name, "episodes", episode_row_check)
    cut_updates = None
    if updates is not None:
        cut_updates = resume_cut(folder.updates, UPDATE_COLUMNS, updates, name, "update rows", updates_row_check)
    cut_evals = None
    if evaluations is not None:
        # One block of rows per evaluation, in order. The one at the checkpoint's own step is made before a
        # periodic checkpoint, but not before one that a signal asked for: it is kept when it is there.
        expected = [steps for steps in evaluations for _ in range(rows_per_evaluation)]
        before = sum(1 for steps in expected if steps < env_steps)

        def eval_row_check(index: int, row: list[str]) -> str | None:
            if int(row[0]) != expected[index]:
                return f"an evaluation at env step {row[0]}, not at {expected[index]}"
            return None

        path = folder.eval_during_training
        cut_evals = resume_cut(path, CURVE_COLUMNS, before, name, "evaluation rows", eval_row_check,
                               optional=len(expected) - before)  # fmt: skip
    return ResumePlan(cut_episodes, cut_updates, cut_evals)
