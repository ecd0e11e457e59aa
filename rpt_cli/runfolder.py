"""The layout of a run folder, in one place: every module that reads or writes a run goes through these names.

::

    RUN/                               rpt train --out RUN
      config.toml  command.txt  versions.json  team.json
      episodes.csv  episodes.columns.txt  eval_during_training.csv
      updates.csv  updates.columns.txt              one row per learner update ([train] diagnostics)
      tensorboard/events.out.tfevents.*             rpt train --tensorboard (tags: rpt_cli/tblog.py)
      checkpoints/step_<env steps, 10 digits>/{<member>.zip | <member>.json, loop_state.pkl}
      learners/<member>.zip | <member>.json         the final policies
      summary.json  DONE                            written last: the run is finished
      eval/<stem>[@<checkpoint>].csv + .json        rpt eval / rpt zsc (stems: eval_stem)
      eval/over_training_<stem>.csv + .json         rpt eval / rpt zsc --checkpoint all
      export/<final | step_N>/<member>.zip + export.json   rpt export: SB3-native copies of the policies
      .rpt.lock                                     held while a process trains the run

A sweep names its runs ``<method>_seed<seed>`` (``scripted:greedy`` -> ``scripted-greedy_seed0``), as
``rpt train`` does by default, so a ZSC partner is found next to the runs it partners.
"""

from __future__ import annotations

import re
from pathlib import Path

CONFIG = "config.toml"
COMMAND = "command.txt"
VERSIONS = "versions.json"
TEAM = "team.json"
EPISODES = "episodes.csv"
EPISODES_DOC = "episodes.columns.txt"
UPDATES = "updates.csv"
UPDATES_DOC = "updates.columns.txt"
EVAL_DURING_TRAINING = "eval_during_training.csv"
CHECKPOINTS = "checkpoints"
LOOP_STATE = "loop_state.pkl"
LEARNERS = "learners"
SUMMARY = "summary.json"
DONE = "DONE"
EVAL_DIR = "eval"
EXPORT_DIR = "export"
TENSORBOARD = "tensorboard"
EXPORT_INDEX = "export.json"
LOCK = ".rpt.lock"
#: What a finished or started run holds; ``rpt train --force`` clears these (and nothing else) before a new run.
RUN_OUTPUTS = (
    EPISODES,
    UPDATES,
    UPDATES_DOC,
    CHECKPOINTS,
    LEARNERS,
    DONE,
    TEAM,
    EVAL_DURING_TRAINING,
    EVAL_DIR,
    EXPORT_DIR,
    TENSORBOARD,
)


#: The way on from a damaged checkpoint (its loop state or one of its learner files), in every message that
#: reports one. Only the latest checkpoint keeps what resuming needs (the replay buffers, pending transitions);
#: the ones before it keep the policies, for curves and evaluation.
DAMAGED_CHECKPOINT_HINT = (
    "delete that folder; a run resumes from its latest checkpoint only (the ones before keep policies), so "
    "without it start the run over with --force"
)


def checkpoint_holding(path: str | Path) -> Path | None:
    """The checkpoint folder (``checkpoints/step_<N>/``) that ``path`` lies in, or None."""
    parent = Path(path).parent
    if parent.parent.name == CHECKPOINTS and re.fullmatch(r"step_\d+", parent.name):
        return parent
    return None


def run_name(method: str, seed: int) -> str:
    """``<method>_seed<seed>``, file-name safe."""
    return f"{label_for(method)}_seed{seed}"


def parse_run_name(name: str) -> tuple[str, str]:
    """(method, seed) of a ``<method>_seed<seed>`` folder name."""
    method, _, seed = name.rpartition("_seed")
    return method, seed


def label_for(spec: str) -> str:
    """A file-name-safe tag for a partner or checkpoint ('scripted:greedy' -> 'scripted-greedy')."""
    return re.sub(r"[^A-Za-z0-9._-]+", "-", spec).strip("-")


def checkpoint_name(env_steps: int) -> str:
    """``step_<env steps>``, zero-padded so that names sort by step."""
    return f"step_{int(env_steps):010d}"


def checkpoint_steps(name: str) -> int:
    """The env steps of a checkpoint name."""
    return int(name.split("_", 1)[1])


def normalize_checkpoint(name: str) -> str:
    """``"500"``, ``"step_500"`` and ``"step_0000000500"`` name one checkpoint; other names are returned as given."""
    digits = name.removeprefix("step_")
    return checkpoint_name(int(digits)) if digits.isdigit() else name


def eval_stem(condition: str, deterministic: bool, partner: str | None = None, slots: str = "all") -> str:
    """The name an evaluation's files share: ``selfplay_<mode>`` or ``zsc_<partner>_<slots>_<mode>``, where
    ``partner`` names the partner: its run folder's name for a trained one (``zsc_ddqn_seed100_all_stochastic``,
    so the evaluations with several partners of one method stand apart), ``scripted:NAME`` for a scripted one
    (``zsc_scripted-greedy_all_stochastic``)."""
    mode = "deterministic" if deterministic else "stochastic"
    return f"selfplay_{mode}" if condition == "selfplay" else f"zsc_{label_for(partner or '')}_{slots}_{mode}"


class RunFolder:
    """The paths of one run folder."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    def __truediv__(self, name: str) -> Path:
        return self.path / name

    @property
    def config(self) -> Path:
        return self.path / CONFIG

    @property
    def command(self) -> Path:
        return self.path / COMMAND

    @property
    def versions(self) -> Path:
        return self.path / VERSIONS

    @property
    def team(self) -> Path:
        return self.path / TEAM

    @property
    def episodes(self) -> Path:
        return self.path / EPISODES

    @property
    def episodes_doc(self) -> Path:
        return self.path / EPISODES_DOC

    @property
    def updates(self) -> Path:
        return self.path / UPDATES

    @property
    def updates_doc(self) -> Path:
        return self.path / UPDATES_DOC

    @property
    def eval_during_training(self) -> Path:
        return self.path / EVAL_DURING_TRAINING

    @property
    def checkpoints(self) -> Path:
        return self.path / CHECKPOINTS

    @property
    def learners(self) -> Path:
        return self.path / LEARNERS

    @property
    def summary(self) -> Path:
        return self.path / SUMMARY

    @property
    def done(self) -> Path:
        return self.path / DONE

    @property
    def eval_dir(self) -> Path:
        return self.path / EVAL_DIR

    @property
    def tensorboard(self) -> Path:
        return self.path / TENSORBOARD

    @property
    def export_dir(self) -> Path:
        return self.path / EXPORT_DIR

    @property
    def lock(self) -> Path:
        return self.path / LOCK

    @property
    def finished(self) -> bool:
        """The run wrote its final policies and its DONE marker."""
        return self.done.exists()

    @property
    def holds_run(self) -> bool:
        """The folder exists and holds anything but a lock file."""
        return self.path.is_dir() and any(p.name != LOCK for p in self.path.iterdir())

    def checkpoint(self, env_steps: int) -> Path:
        return self.checkpoints / checkpoint_name(env_steps)

    def tmp_checkpoint(self, env_steps: int) -> Path:
        """Where a checkpoint is written before it is renamed into place."""
        return self.checkpoints / f".tmp_{checkpoint_name(env_steps)}"

    @staticmethod
    def loop_state(checkpoint: Path) -> Path:
        """A checkpoint's loop state: written last, so a checkpoint is complete once it exists."""
        return checkpoint / LOOP_STATE

    def checkpoint_names(self) -> list[str]:
        """The complete checkpoints, oldest first."""
        if not self.checkpoints.is_dir():
            return []
        return sorted(p.name for p in self.checkpoints.glob("step_*") if self.loop_state(p).is_file())

    def eval_file(self, stem: str, checkpoint: str | None = None) -> Path:
        """``eval/<stem>[@<checkpoint>].csv``."""
        return self.eval_dir / (f"{stem}@{checkpoint}.csv" if checkpoint else f"{stem}.csv")

    def curve_file(self, stem: str) -> Path:
        """``eval/over_training_<stem>.csv``."""
        return self.eval_dir / f"over_training_{stem}.csv"
