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

Beside the names, this module does the work on a run folder that is not training or evaluating: the lock that
keeps one writer per folder (:class:`RunLock`, :func:`refuse_live_run`), the refusals of a folder named on the
command line (:func:`check_target`), reading what a run recorded
(:func:`load_run_config`, :func:`run_env`, :func:`resolve_checkpoint`, the ``--env`` fingerprint), the files a run
writes at its start, on a resume and at its end (:func:`start_run`, :func:`record_resume`, :func:`finish_run`),
and its checkpoints (:func:`write_checkpoint`, :func:`restore_checkpoint`, :func:`keep_policies_only`).
"""

from __future__ import annotations

import json
import os
import pickle
import platform
import re
import shutil
import tomllib
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from rpt_cli.ablations import method_of_label
from rpt_cli.errors import RptError, did_you_mean

if TYPE_CHECKING:
    from rpt_cli.config import TrainConfig
    from rpt_cli.rollout import RolloutLoop
    from rpt_cli.team import Team
    from rpt_cli.vecenv import EnvSpec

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
    """(method, seed) of a ``<method>_seed<seed>`` folder name (an ablation's label back to its name:
    :func:`rpt_cli.ablations.method_of_label`)."""
    label, _, seed = name.rpartition("_seed")
    return method_of_label(label), seed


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


# ------------------------------------------------------------------------------------------- one writer: the lock


class RunLock:
    """One writer per run folder: an exclusive ``flock`` on ``<out>/.rpt.lock`` for the whole run. The kernel
    drops it when the process ends, however it ends, so a killed run never leaves a stale lock."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.created = False
        self._file: Any = None

    def __enter__(self) -> RunLock:
        import fcntl

        refuse_not_a_folder(self.out)
        if not self.out.exists():
            try:
                self.out.mkdir(parents=True)
            except OSError as exc:
                raise RptError(f"cannot create run folder {self.out}: {exc.strerror}; choose another --out") from None
            self.created = True
        path = RunFolder(self.out).lock
        try:
            self._file = open(path, "a+")
        except OSError as exc:
            raise RptError(f"cannot write to run folder {self.out}: {exc.strerror}; choose another --out") from None
        try:
            fcntl.flock(self._file.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._file.seek(0)
            pid = self._file.read().strip() or "?"
            self._file.close()
            raise RptError(
                f"run folder {self.out} is in use by another rpt process (pid {pid}); wait for it to finish or "
                "choose another --out"
            ) from None
        self._file.seek(0)
        self._file.truncate()
        self._file.write(f"{os.getpid()}\n")
        self._file.flush()
        return self

    def __exit__(self, exc_type: object, *rest: object) -> None:
        if self._file is not None:
            self._file.close()
        # A folder this run created and left with nothing but the lock (it failed before writing) goes away.
        if self.created and exc_type is not None:
            lock = RunFolder(self.out).lock
            leftovers = [p for p in self.out.iterdir() if p != lock]
            if not leftovers:
                lock.unlink(missing_ok=True)
                self.out.rmdir()


def lock_holder(out: Path) -> str | None:
    """The pid of the process training in ``out`` now (it holds the run's ``flock``, see :class:`RunLock`), or
    None. Asked with a shared lock that is let go at once, so it never stands in a trainer's way for long."""
    import fcntl

    try:
        f = open(RunFolder(out).lock)
    except OSError:
        return None
    with f:
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return f.read().strip() or "?"
        fcntl.flock(f.fileno(), fcntl.LOCK_UN)
    return None


def refuse_live_run(out: Path) -> None:
    """Refuse a run folder another process is training in, before anything else is said of it (that it holds
    an unfinished run, which --resume or --force would take): neither applies while that process runs."""
    pid = lock_holder(out)
    if pid is not None:
        raise RptError(
            f"run folder {out} is in use by another rpt process (pid {pid}), which is training there now; --resume "
            "and --force apply only once it stops (wait for it, or stop it with Ctrl-C, which saves a checkpoint), "
            "or choose another --out"
        )


# ------------------------------------------------------------------------------ a folder named on the command line


def refuse_not_a_folder(out: Path) -> None:
    """A run folder is a folder: an ``--out`` that names a file is refused."""
    if out.exists() and not out.is_dir():
        raise RptError(f"--out {out} exists and is not a folder")


def refuse_existing_run(out: Path) -> None:
    """An existing run folder is only replaced with force: say what it holds and how to go on."""
    if RunFolder(out).finished:
        raise RptError(f"{out} already holds a finished run; choose another --out or pass --force to replace it")
    raise RptError(
        f"{out} already holds an unfinished run; choose another --out or resume it with --resume or pass --force"
    )


def check_target(cfg: TrainConfig, env: EnvSpec, allow_changed_env: bool = False) -> None:
    """Refuse the ``out`` of ``cfg`` before the lock is taken and the team is made (a quick answer): a file; with
    ``resume``, a finished run, one whose --env factory changed since it started (unless ``allow_changed_env``;
    ``env`` is the game it resumes on) and one without a checkpoint; without, a folder that holds a run, unless
    ``force``."""
    out = cfg.out
    folder = RunFolder(out)
    refuse_not_a_folder(out)
    if cfg.resume:
        if folder.finished:
            raise RptError(f"{out} holds a finished run; nothing to resume")
        check_env_fingerprint(out, env, allow_changed_env, doing="resume")
        if not folder.checkpoint_names():
            # It would start over and overwrite what the stopped run wrote: the user says so with --force.
            raise RptError(f"{out} has no checkpoint to resume from (it stopped before its first); start it over "
                           f"with: rpt train --config {folder.config} --out {out} --force")  # fmt: skip
    elif folder.holds_run and not cfg.force:
        refuse_existing_run(out)


def run_identity(run: Path) -> str:
    """``"ddqn, seed 100"``: the method and seed a run folder's config.toml records (as far as it can be read)."""
    try:
        train = tomllib.loads(RunFolder(run).config.read_text()).get("train", {})
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return "its config unreadable"
    return f"{train.get('method', '?')}, seed {train.get('seed', '?')}"


def train_command(method: str, env: EnvSpec, seed: int, out: Path, beside: Path | None = None) -> str:
    """The ``rpt train`` command that makes a run of ``method`` on ``env`` in ``out``; ``beside``: the run whose
    config.toml holds the game's [scenario] overrides, given as ``--config`` when there are any."""
    where = f"--env {env.factory}" if env.scenario is None else f"--scenario {env.scenario.name}"
    cmd = f"rpt train --method {method} {where} --seed {seed} --out {out}"
    if env.overrides and beside is not None:
        cmd += f" --config {beside / 'config.toml'}"
    return cmd


# ----------------------------------------------------------------------------------------- what a run recorded


def load_run_config(out: Path) -> TrainConfig:
    """The resolved config a run folder recorded (for --resume); nothing from paper.toml or flags. A folder another
    process trains in is refused first: its files are still being written."""
    from envs.hemac.config import ScenarioConfig
    from rpt_cli.config import ALGO_SECTIONS, NONE, TRAIN_RULES, TrainConfig, _section_config, check_types, read_toml

    refuse_live_run(out)
    path = RunFolder(out).config
    if not path.is_file():
        raise RptError(f"{out} holds no run to resume (no {path.name}); start one with: rpt train --out {out}")
    doc = read_toml(path)
    check_types(TrainConfig, doc.get("train", {}), f"{path}: [train]", TRAIN_RULES)
    check_types(ScenarioConfig, doc.get("scenario", {}), f"{path}: [scenario]")
    train: dict[str, Any] = {k: (None if v == NONE else v) for k, v in doc.get("train", {}).items()}
    for key in ("out", "force", "resume"):
        train.pop(key, None)
    hparams = {name: _section_config(name, doc[name], str(path)) for name in ALGO_SECTIONS if name in doc}
    try:
        return TrainConfig(
            **train, out=out, resume=True, hparams=hparams, scenario_overrides=dict(doc.get("scenario", {}))
        )
    except TypeError as exc:
        raise RptError(f"{path}: {exc}") from None


#: The ``team.json`` key that holds an ``--env`` run's fingerprint (:meth:`EnvSpec.fingerprint`).
ENV_FINGERPRINT = "env_fingerprint"


def recorded_fingerprint(run: Path) -> dict[str, Any] | None:
    """The env fingerprint a run recorded at training, or None (a HeMAC run, a run made before fingerprints, or
    a damaged ``team.json``, which ``rpt_cli.evaluate.load_team`` reports on its own)."""
    try:
        doc = json.loads(RunFolder(run).team.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    found = doc.get(ENV_FINGERPRINT) if isinstance(doc, dict) else None
    return found if isinstance(found, dict) else None


def record_env_fingerprint(run: Path, env: EnvSpec) -> None:
    """Add the fingerprint of ``env`` (an ``--env`` game; nothing for HeMAC) to the run's ``team.json``, as
    training records it once it has written that file. Writing it again for the same game changes nothing."""
    fingerprint = env.fingerprint()
    if fingerprint is None:
        return
    team_file = RunFolder(run).team
    doc = json.loads(team_file.read_text())
    doc[ENV_FINGERPRINT] = fingerprint
    write_atomic(team_file, json.dumps(doc, indent=2) + "\n")


def check_env_fingerprint(run: Path, env: EnvSpec, allow_changed_env: bool = False, doing: str = "evaluate") -> None:
    """Refuse in one line to ``doing`` (evaluate, resume) ``run`` on ``env`` when its factory's source or spaces
    changed since the run recorded them (:meth:`EnvSpec.check_fingerprint`), unless ``allow_changed_env``
    (``--allow-changed-env``). A run without a record passes without a word."""
    env.check_fingerprint(recorded_fingerprint(run), run, allow_changed_env, doing)


def run_env(run: Path, allow_changed_env: bool = False) -> tuple[EnvSpec, dict[str, Any]]:
    """The game a run folder was trained on (a HeMAC scenario with its overrides, or its --env factory) and its
    [train] table. An --env factory edited since the run was trained is refused unless ``allow_changed_env``
    (:func:`check_env_fingerprint`)."""
    from envs.hemac.config import ScenarioError
    from rpt_cli.vecenv import EnvSpec, scenario_env

    path = RunFolder(run).config
    if not path.is_file():
        raise RptError(f"{run} is not a run folder (no {path.name}); make one with: rpt train --out {run}")
    try:
        doc = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise RptError(f"{path} is damaged ({exc}); retrain the run") from None
    train = doc.get("train", {})
    if train.get("env") not in (None, "", "none"):
        env = EnvSpec(factory=str(train["env"]))
        check_env_fingerprint(run, env, allow_changed_env)
        return env, train
    overrides = dict(doc.get("scenario", {}))
    try:
        return scenario_env(str(train.get("scenario", "simple_fleet_2q2o")), overrides), train
    except (ScenarioError, RptError) as exc:
        raise RptError(f"{path}: {exc}") from None


def resolve_checkpoint(run: Path, checkpoint: str | None) -> tuple[Path, str | None]:
    """The folder that holds a run's policies and the checkpoint's name: ``learners/`` and None for a finished
    run's final policies, else ``checkpoints/step_N`` (``latest``, ``step_N`` or an env-step count)."""
    if checkpoint is None:
        if not RunFolder(run).finished:
            raise RptError(
                f"{run} is an unfinished run (no DONE marker); resume it with: rpt train --resume --out {run} "
                "(or evaluate a checkpoint with --checkpoint latest)"
            )
        return RunFolder(run).learners, None
    folder = RunFolder(run).checkpoints
    done = RunFolder(run).checkpoint_names()
    if not done:
        raise RptError(f"{run} has no complete checkpoint; train with --checkpoint-every N to make them")
    name = done[-1] if checkpoint == "latest" else checkpoint
    name = normalize_checkpoint(name)
    if name not in done:
        raise RptError(
            f"{run} has no checkpoint '{checkpoint}'; {did_you_mean(name, done)}available: {', '.join(done)}"
        )
    return folder / name, name


# ------------------------------------------------------------------------------- what a run writes, start to end


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to a temporary file beside ``path``, then rename it into place."""
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise RptError(f"cannot write {path}: {exc.strerror}") from None


def prepare_run_folder(out: Path, force: bool) -> None:
    """Refuse to mix two runs: an existing run folder is only replaced with force."""
    refuse_not_a_folder(out)
    if RunFolder(out).holds_run:
        if not force:
            refuse_existing_run(out)
        for child in RUN_OUTPUTS:
            p = out / child
            if p.is_dir():
                shutil.rmtree(p)
            elif p.exists():
                p.unlink()
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise RptError(f"cannot write to run folder {out}: {exc.strerror}") from None


def run_versions(cfg: TrainConfig) -> dict[str, Any]:
    """versions.json: python, the platform, the packages, the code's revision, the seed and the seeding scheme."""
    from rpt_cli.provenance import code_revision
    from rpt_cli.seeding import SCHEME

    out: dict[str, Any] = {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "seed": cfg.seed,
        "seeding": SCHEME,
    }
    for pkg in ("rpt", "torch", "stable-baselines3", "numpy", "gymnasium", "pettingzoo", "numba"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = None
    out.update(code_revision())
    return out


def start_run(
    out: Path,
    force: bool,
    *,
    config: str,
    command: str,
    versions: dict[str, Any],
    team: dict[str, Any],
    env: EnvSpec,
) -> None:
    """The files a new run writes before its first step, into a folder made ready for it (:func:`prepare_run_folder`:
    an old run's outputs go with ``force``): ``config`` (the text of config.toml), the ``command`` line,
    ``versions`` (:func:`run_versions`) and ``team`` (the team's description) as JSON, and, for an --env game
    ``env``, its fingerprint in team.json."""
    folder = RunFolder(out)
    prepare_run_folder(out, force)
    folder.config.write_text(config)
    folder.command.write_text(command + "\n")
    folder.versions.write_text(json.dumps(versions, indent=2) + "\n")
    folder.team.write_text(json.dumps(team, indent=2) + "\n")
    record_env_fingerprint(out, env)  # --env runs: the factory's source hash and spaces, in team.json


def record_resume(folder: RunFolder, command: str, env_steps: int) -> None:
    """What a resume adds to the folder once its checkpoint has loaded: its command line, below those before, and,
    in versions.json beside the revision the run started at, each revision that continued it (``resumed``: the code
    revision, whether it was dirty, the env step it went on from): a run trained over several machines and
    checkouts says which code made it."""
    from rpt_cli.provenance import code_revision

    with open(folder.command, "a") as f:
        f.write(command + "\n")
    try:
        doc = json.loads(folder.versions.read_text())
    except (OSError, ValueError):
        return  # a run from before versions.json: nothing to add to
    rev = code_revision()
    doc.setdefault("resumed", []).append(
        {"git_revision": rev["git_revision"], "git_dirty": rev["git_dirty"], "env_steps": int(env_steps)}
    )
    tmp = folder.versions.with_name(f".{folder.versions.name}.tmp")
    tmp.write_text(json.dumps(doc, indent=2) + "\n")
    os.replace(tmp, folder.versions)


def finish_run(folder: RunFolder, summary: dict[str, Any]) -> None:
    """The end of a run, once its final policies are saved: summary.json, then the DONE marker."""
    folder.summary.write_text(json.dumps(summary, indent=2) + "\n")
    folder.done.write_text("")


# ------------------------------------------------------------------------------------------------- checkpoints


def save_team(team: Team, folder: Path, *, policy_only: bool = False) -> None:
    """Every member into ``folder``; ``policy_only``: the learners as policy-only zips (SB3's members, no replay
    buffer or pending transitions: a finished run's final policies)."""
    from rpt_cli.learners.base import write_policy_zip

    folder.mkdir(parents=True, exist_ok=True)
    for m in team.members:
        suffix = ".zip" if m.trained else ".json"
        tmp = folder / f".{m.name}{suffix}.tmp"
        m.policy.save(tmp)
        # SB3's save appends .zip to names without it; find what it wrote.
        written = tmp if tmp.exists() else tmp.with_name(tmp.name + ".zip")
        if policy_only and m.trained:
            write_policy_zip(written)
        os.replace(written, folder / f"{m.name}{suffix}")


def keep_policies_only(out: Path, *, but: str | None = None) -> None:
    """Rewrite the learner zips of the run's checkpoints (all but ``but``, the latest) as policy-only, without the
    optimiser state: a run keeps what resuming needs once, in its latest checkpoint, and the policies of every
    checkpoint for its curves and for evaluating any checkpoint."""
    from rpt_cli.learners.base import is_policy_only, write_policy_zip

    folder = RunFolder(out)
    for name in folder.checkpoint_names():
        if name == but:
            continue
        for path in sorted((folder.checkpoints / name).glob("*.zip")):
            if not is_policy_only(path):
                write_policy_zip(path, optimizer=False)


def write_checkpoint(out: Path, team: Team, loop: RolloutLoop, *, resumable: str = "latest") -> Path:
    """checkpoints/step_<env steps>/: every member (with its optimiser, normaliser, RNG and buffers) and the
    loop's state. Written into a temporary folder and renamed, so a checkpoint folder is always complete."""
    from rpt_cli.team import ScriptedMember

    final = RunFolder(out).checkpoint(loop.env_steps)
    tmp = RunFolder(out).tmp_checkpoint(loop.env_steps)
    if tmp.exists():
        shutil.rmtree(tmp)
    save_team(team, tmp)
    state = loop.get_state()
    state["scripted"] = {m.name: cast(ScriptedMember, m.policy).get_state() for m in team.members if not m.trained}
    with open(RunFolder.loop_state(tmp), "wb") as f:
        pickle.dump(state, f)
        f.flush()
        os.fsync(f.fileno())
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    if resumable == "latest":
        keep_policies_only(out, but=final.name)
    return final


def latest_checkpoint(out: Path) -> Path | None:
    """The run's latest complete checkpoint folder, or None."""
    done = RunFolder(out).checkpoint_names()
    return RunFolder(out).checkpoints / done[-1] if done else None


def restore_checkpoint(ckpt: Path, team: Team, loop: RolloutLoop, device: str, pool: Any = None) -> None:
    """Load checkpoint ``ckpt`` into ``team`` (each learner, through the learner processes' ``pool`` when there is
    one; each scripted member's state) and ``loop``; a checkpoint that cannot be read is refused with the way on."""
    from rpt_cli.learners import Learner
    from rpt_cli.learners.base import is_policy_only
    from rpt_cli.team import ScriptedMember

    load = Learner.load if pool is None else pool.load
    try:
        with open(RunFolder.loop_state(ckpt), "rb") as f:
            state = pickle.load(f)
        for m in team.members:
            if m.trained:
                path = ckpt / f"{m.name}.zip"
                if path.is_file() and is_policy_only(path):
                    raise RptError(
                        f"checkpoint {ckpt} holds policies only ({path.name}): a run keeps what resuming needs in "
                        "its latest checkpoint alone, and that one is gone; start the run over with --force"
                    )
                m.policy = load(path, device=device)
            else:
                cast(ScriptedMember, m.policy).set_state(state["scripted"][m.name])
        loop.set_state(state)
    except (OSError, EOFError, pickle.UnpicklingError, KeyError, ValueError) as exc:
        raise RptError(f"checkpoint {ckpt} is damaged ({exc}); {DAMAGED_CHECKPOINT_HINT}") from None
