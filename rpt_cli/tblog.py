"""TensorBoard event files of a training run (``rpt train --tensorboard``, ``[train] tensorboard = true``).

Written with torch's ``SummaryWriter`` into ``RUN/tensorboard/``, so ``tensorboard --logdir runs/`` shows each run
folder as one run. Every scalar's step is the run's env steps. The tags, grouped by what they describe:

* ``episode/team_return``, ``episode/length`` (and ``episode/captures`` on HeMAC; ``episode/opponent_return`` where
  ``--team`` named the team): one point per finished episode.
* ``slot_return/<slot>``: each slot's return in that episode.
* ``<learner>/<metric>``: each learner's update diagnostics, the columns of ``updates.csv`` (``policy_loss``,
  ``value_loss``, ``entropy``, ``approx_kl``, ``clip_fraction``, ``explained_variance``, ``grad_norm``,
  ``learning_rate``; DQN-family ``loss``, ``q_mean``, ``target_mean``, ``epsilon``, ``replay_size``; and
  ``own_steps``). On-policy learners give one point per update; DQN-family learners update nearly every step, so
  they give the mean of their updates in each window in which the run collects update records (8,192 env steps,
  and at each checkpoint). Needs ``[train] diagnostics`` (on by default).
* ``eval/<condition>[_<partner>]``: the periodic evaluations' mean team return (``eval_every``), with
  ``eval/<...>_ci_low`` and ``_ci_high``.

A resumed run opens its writer with ``purge_step`` just after the checkpoint, so TensorBoard drops the points the
interrupted process wrote after it: the resumed run's scalars are those of an uninterrupted run.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from rpt_cli.errors import RptError
from rpt_cli.learners.base import UpdateRecord
from rpt_cli.rollout import EpisodeRecord
from rpt_cli.runfolder import label_for
from rpt_cli.team import Member, Team

#: The updates.csv fields written as ``<learner>/<field>`` (the loop's bookkeeping fields are left out).
UPDATE_TAGS = tuple(f for f in UpdateRecord._fields if f not in ("env_steps", "update", "gradient_steps"))
#: Learners whose update records are averaged per collection window (they update nearly every env step).
WINDOWED_ALGOS = ("dqn", "ddqn")


def require_tensorboard() -> None:
    """Refuse in one line, before anything is written, when the tensorboard package is missing."""
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        raise RptError(
            "--tensorboard needs the tensorboard package: pip install 'rpt[tensorboard]' (make install has it)"
        ) from None


class TensorBoardLog:
    """Scalars of one run into ``folder``; ``purge_step``: the env steps a resumed run restarts from."""

    def __init__(self, folder: Path, team: Team, purge_step: int | None = None) -> None:
        require_tensorboard()
        from torch.utils.tensorboard import SummaryWriter

        self.team = team
        self.hemac = team.env is not None and team.env.is_hemac
        self.writer = SummaryWriter(log_dir=str(folder), purge_step=purge_step, flush_secs=30)

    def __enter__(self) -> TensorBoardLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def episode(self, rec: EpisodeRecord) -> None:
        step = rec.env_steps
        add = self.writer.add_scalar
        add("episode/team_return", rec.team_return, step)
        add("episode/length", rec.length, step)
        if self.hemac:
            add("episode/captures", rec.captures, step)
        if rec.opponent_return is not None:
            add("episode/opponent_return", rec.opponent_return, step)
        for slot, ret in zip(self.team.slots, rec.slot_returns, strict=True):
            add(f"slot_return/{slot}", ret, step)

    def updates(self, records: list[tuple[Member, UpdateRecord]]) -> None:
        """One collection of update records (``RolloutLoop.take_updates``)."""
        windows: dict[str, list[UpdateRecord]] = defaultdict(list)
        for member, record in records:
            if member.algo in WINDOWED_ALGOS:
                windows[member.name].append(record)
            else:
                self._write(member.name, record.env_steps or 0, record._asdict())
        for name, group in windows.items():
            step = max(r.env_steps or 0 for r in group)
            means: dict[str, Any] = {}
            for tag in UPDATE_TAGS:
                values = [getattr(r, tag) for r in group if getattr(r, tag) is not None]
                means[tag] = float(np.mean(values)) if values else None
            self._write(name, step, means)

    def _write(self, learner: str, step: int, values: dict[str, Any]) -> None:
        for tag in UPDATE_TAGS:
            value = values.get(tag)
            if value is not None and np.isfinite(value):
                self.writer.add_scalar(f"{learner}/{tag}", float(value), step)

    def evaluation(self, rows: list[dict[str, Any]]) -> None:
        """Rows of eval_during_training.csv (as dicts of CURVE_COLUMNS)."""
        for row in rows:
            name = str(row["condition"]) + (f"_{label_for(str(row['partner']))}" if row.get("partner") else "")
            step = int(row["env_steps"])
            for key, suffix in (("mean", ""), ("ci_low", "_ci_low"), ("ci_high", "_ci_high")):
                value = row.get(key)
                if value is not None and np.isfinite(float(value)):
                    self.writer.add_scalar(f"eval/{name}{suffix}", float(value), step)

    def flush(self) -> None:
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()
