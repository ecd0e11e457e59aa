"""``rpt train``: build the env and the method's team, run the rollout loop for the budget, and write a run folder
that explains itself.

Run folder::

    config.toml     the resolved config (paper.toml + user file + flags)
    command.txt     the command line
    versions.json   python, packages, git revision, seed
    team.json       slots, members, pools and target policies
    episodes.csv    one row per finished episode (columns: see EPISODE_COLUMNS_DOC)
    updates.csv     one row per learner update, with its diagnostics (columns: see UPDATE_COLUMNS_DOC)
    checkpoints/    step_<env steps>/<member>.zip every checkpoint_every env steps
    eval_during_training.csv   periodic evaluation (every eval_every env steps): self-play and ZSC summaries
    learners/       <member>.zip at the end (SB3's format: stable_baselines3.PPO.load reads them)
    DONE            written last; a folder without it is an unfinished run
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import json
import os
import pickle
import platform
import shutil
import signal
import sys
import time
from collections import deque
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch

from rpt_cli.config import TrainConfig, config_to_toml
from rpt_cli.errors import RptError, TrainingInterrupted
from rpt_cli.evaluate import CURVE_COLUMNS, checkpoint_names
from rpt_cli.learners.base import UpdateRecord
from rpt_cli.provenance import code_revision
from rpt_cli.rollout import EpisodeRecord, RolloutLoop
from rpt_cli.rotation import RotationScheduler
from rpt_cli.runfolder import RUN_OUTPUTS, RunFolder
from rpt_cli.seeding import SCHEME, rotation_seed
from rpt_cli.tblog import TensorBoardLog, require_tensorboard
from rpt_cli.team import Member, ScriptedMember, Team, build_team, check_method, copies_for_horizon, pool_size
from rpt_cli.vecenv import EnvSpec, VecMultiAgentEnv, load_factory, scenario_env, scenario_factory

EPISODE_COLUMNS_DOC = """\
episode            index of the episode in the run, in the order episodes finished
copy               env copy that played it
env_steps          env steps of the whole run when it finished (all copies)
length             cycles in the episode
team_return        sum of every agent's rewards over the episode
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
#: How often (env steps) the learners' update records are collected into updates.csv, besides every checkpoint
#: and the end. Records of learners in worker processes come back then, not with every update, so that updates
#: stay pipelined; the file's content does not depend on it.
UPDATES_EVERY = 8192


@dataclass
class TrainResult:
    out: Path
    env_steps: int
    episodes: int
    seconds: float


def env_spec(cfg: TrainConfig) -> EnvSpec:
    """The game of a config: its --env factory, or what its scenario name makes (a HeMAC preset with overrides,
    or a factory-made game such as ``lever_game``: ``rpt_cli.vecenv.scenario_env``)."""
    if cfg.env:
        load_factory(cfg.env)  # a bad --env is refused before anything is made
        return EnvSpec(factory=cfg.env)
    return scenario_env(cfg.scenario, cfg.scenario_overrides)


def resolve_scenario(cfg: TrainConfig) -> TrainConfig:
    """The config with a factory-made scenario (``--scenario lever_game``) written as its ``--env`` factory, so
    that the run folder's config.toml names the factory and every command that loads the run plays that game."""
    factory = None if cfg.env else scenario_factory(cfg.scenario)
    if factory is None:
        return cfg
    scenario_env(cfg.scenario, cfg.scenario_overrides)  # refuses [scenario] overrides
    return dataclasses.replace(cfg, env=factory)


def make_vec_env(cfg: TrainConfig) -> tuple[VecMultiAgentEnv, EnvSpec]:
    """The vectorised env of a config, and its game."""
    spec = env_spec(cfg)
    return spec.make(cfg.num_envs), spec


def resolve_device(device: str) -> str:
    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device == "cuda" and not torch.cuda.is_available():
        raise RptError("--device cuda was asked for but torch sees no CUDA device; use --device cpu or auto")
    return device


def versions(cfg: TrainConfig) -> dict[str, Any]:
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


class RunLock:
    """One writer per run folder: an exclusive ``flock`` on ``<out>/.rpt.lock`` for the whole run. The kernel
    drops it when the process ends, however it ends, so a killed run never leaves a stale lock."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.created = False
        self._file: Any = None

    def __enter__(self) -> RunLock:
        import fcntl

        if self.out.exists() and not self.out.is_dir():
            raise RptError(f"--out {self.out} exists and is not a folder")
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


def refuse_existing_run(out: Path) -> None:
    """An existing run folder is only replaced with force: say what it holds and how to go on."""
    if RunFolder(out).finished:
        raise RptError(f"{out} already holds a finished run; choose another --out or pass --force to replace it")
    raise RptError(
        f"{out} already holds an unfinished run; choose another --out or resume it with --resume or pass --force"
    )


def prepare_run_folder(out: Path, force: bool) -> None:
    """Refuse to mix two runs: an existing run folder is only replaced with force."""
    if out.exists() and not out.is_dir():
        raise RptError(f"--out {out} exists and is not a folder")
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


def episode_columns(team: Team) -> list[str]:
    cols = ["episode", "copy", "env_steps", "length", "team_return", "captures", "end_reason"]
    cols += [f"member_{s}" for s in team.slots]
    cols += [f"return_{s}" for s in team.slots]
    cols += [f"agent_steps_{m.name}" for m in team.trained_members]
    return cols


def episode_row(rec: EpisodeRecord, team: Team) -> list[Any]:
    row: list[Any] = [rec.episode, rec.copy, rec.env_steps, rec.length, round(rec.team_return, 6), rec.captures]
    row.append(rec.end_reason)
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


def save_team(team: Team, folder: Path) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for m in team.members:
        suffix = ".zip" if m.trained else ".json"
        tmp = folder / f".{m.name}{suffix}.tmp"
        m.policy.save(tmp)
        # SB3's save appends .zip to names without it; find what it wrote.
        written = tmp if tmp.exists() else tmp.with_name(tmp.name + ".zip")
        os.replace(written, folder / f"{m.name}{suffix}")


class TrainingEvaluator:
    """Periodic evaluation of the live target policies (self-play, and ZSC with a partner), on the same
    episode seeds every time. It reads the learners through ``predict`` with their own evaluation generators,
    so training draws exactly what it would without it."""

    def __init__(self, cfg: TrainConfig, team: Team) -> None:
        from rpt_cli.evaluate import check_partner, load_team, scripted_team, train_command

        self.cfg, self.team = cfg, team
        self.partner: Team | None = None
        spec = cfg.eval_partner
        if spec:
            if spec.startswith("scripted:"):
                self.partner = scripted_team(spec.split(":", 1)[1], team.env)
            else:
                path = Path(spec)
                if not RunFolder(path).finished:
                    raise RptError(
                        f"eval_partner {path} is not a finished run; train it first, e.g. "
                        f"{train_command('ddqn', team, 0, path)}"
                    )
                self.partner = load_team(path)
            check_partner(team, self.partner)

    def evaluate(self, env_steps: int) -> list[list[Any]]:
        from rpt_cli.evaluate import curve_row, selfplay, zsc

        cfg = self.cfg
        team = self.team
        frames = [("selfplay", "", selfplay(team, cfg.eval_episodes, cfg.eval_seed, cfg.eval_deterministic))]
        if self.partner is not None:
            df = zsc(team, self.partner, cfg.eval_episodes, cfg.eval_seed, cfg.eval_deterministic)
            frames.append(("zsc", self.partner.label, df))
        return [
            curve_row(env_steps, team, condition, partner, df, cfg.eval_seed, cfg.eval_deterministic)
            for condition, partner, df in frames
        ]


#: A step count no run reaches: the next checkpoint or evaluation of a run that makes none.
NEVER = sys.maxsize

#: Runs at least this long (env steps) use learner processes when learner_processes is -1 (auto).
AUTO_PROCESSES_MIN_STEPS = 200_000


def write_checkpoint(out: Path, team: Team, loop: RolloutLoop) -> Path:
    """checkpoints/step_<env steps>/: every member (with its optimiser, normaliser, RNG and buffers) and the
    loop's state. Written into a temporary folder and renamed, so a checkpoint folder is always complete."""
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
    return final


def latest_checkpoint(out: Path) -> Path | None:
    done = checkpoint_names(out)
    return RunFolder(out).checkpoints / done[-1] if done else None


def restore_checkpoint(ckpt: Path, team: Team, loop: RolloutLoop, device: str, pool: Any = None) -> None:
    from rpt_cli.learners import Learner

    load = Learner.load if pool is None else pool.load
    try:
        with open(RunFolder.loop_state(ckpt), "rb") as f:
            state = pickle.load(f)
        for m in team.members:
            if m.trained:
                m.policy = load(ckpt / f"{m.name}.zip", device=device)
            else:
                cast(ScriptedMember, m.policy).set_state(state["scripted"][m.name])
        loop.set_state(state)
    except (OSError, EOFError, pickle.UnpicklingError, KeyError, ValueError) as exc:
        raise RptError(
            f"checkpoint {ckpt} is damaged ({exc}); delete that folder to resume from the one before"
        ) from None


def _truncate_eval_csv(path: Path, env_steps: int) -> int:
    """Keep the periodic evaluations made up to the checkpoint (the resumed run makes the later ones again);
    returns the env steps of the last one kept (-1: none)."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    keep = rows[:1] + [r for r in rows[1:] if r and int(r[0]) <= env_steps]
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as f:
        csv.writer(f).writerows(keep)
    os.replace(tmp, path)
    return int(keep[-1][0]) if len(keep) > 1 else -1


def _truncate_csv(path: Path, rows: int) -> None:
    """Keep the header and the first ``rows`` episode rows (those the checkpoint knows about)."""
    with open(path, newline="") as f:
        lines = f.readlines()
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("".join(lines[: rows + 1]))
    os.replace(tmp, path)


def env_slots(cfg: TrainConfig) -> list[str]:
    """The agent slots of the config's env (HeMAC scenario or --env factory), without stepping it."""
    return env_spec(cfg).slots


def resolve_copies(cfg: TrainConfig) -> TrainConfig:
    """The config with ``num_envs`` derived from ``horizon`` (when set) for its method and env."""
    if not cfg.horizon:
        return cfg
    algo = "a2c" if cfg.method == "a2c" else "ppo"
    n_steps = int(getattr(cfg.hparams.get(algo), "n_steps", 512))
    copies = copies_for_horizon(cfg.method, env_slots(cfg), n_steps, cfg.horizon)
    return dataclasses.replace(cfg, num_envs=copies)


def run(cfg: TrainConfig, progress: bool = True, command: str | None = None) -> TrainResult:
    """Train ``cfg.method`` and write the run folder; with ``cfg.resume``, continue it from its last
    checkpoint so that the result is the one an uninterrupted run would have written."""
    check_method(cfg.method)
    cfg = resolve_copies(resolve_scenario(cfg))
    out = cfg.out
    if cfg.resume:
        if RunFolder(out).finished:
            raise RptError(f"{out} holds a finished run; nothing to resume")
    elif RunFolder(out).holds_run and not cfg.force:
        refuse_existing_run(out)  # before the lock and the team are made: a quick answer
    with RunLock(out):
        return _run_locked(cfg, progress, command)


def _run_locked(cfg: TrainConfig, progress: bool, command: str | None) -> TrainResult:
    # Small networks: one intra-op thread is fastest (see TrainConfig.torch_threads). Set before any learner
    # exists: the orthogonal weight initialisation's last bits depend on the thread count.
    torch.set_num_threads(cfg.torch_threads)
    env, spec = make_vec_env(cfg)
    device = resolve_device(cfg.device)
    processes = cfg.learner_processes
    if processes < 0:
        long_run = cfg.timesteps * (3 if cfg.method == "rpt" else 1) >= AUTO_PROCESSES_MIN_STEPS
        processes = 2 if long_run and (os.cpu_count() or 1) >= 2 and device == "cpu" else 0
    if processes:
        from rpt_cli.learners.remote import LearnerPool

        with LearnerPool(processes, cfg.torch_threads) as pool:
            return _train(cfg, env, spec, device, command, progress, pool)
    return _train(cfg, env, spec, device, command, progress, None)


def _train(
    cfg: TrainConfig, env: VecMultiAgentEnv, spec: EnvSpec, device: str, command: str | None, progress: bool, pool: Any
) -> TrainResult:
    out = cfg.out
    folder = RunFolder(out)
    team = build_team(
        cfg.method,
        env.slots,
        env.observation_spaces,
        env.action_spaces,
        seed=cfg.seed,
        hparams=cfg.hparams,
        device=device,
        scenario=spec.scenario,
        learner_pool=pool,
    )
    team.env, team.run, team.run_seed = spec, out, cfg.seed
    evaluator = TrainingEvaluator(cfg, team) if cfg.eval_every else None
    if cfg.tensorboard:
        require_tensorboard()  # refused before anything is written
    if not cfg.resume:
        prepare_run_folder(out, cfg.force)
        folder.config.write_text(config_to_toml(cfg))
        folder.command.write_text((command or " ".join(["rpt", *sys.argv[1:]])) + "\n")
        folder.versions.write_text(json.dumps(versions(cfg), indent=2) + "\n")
        folder.team.write_text(json.dumps(team.describe(), indent=2) + "\n")
        folder.episodes_doc.write_text(EPISODE_COLUMNS_DOC)

    scheduler = RotationScheduler([len(p) for p in team.pools], seed=rotation_seed(cfg.seed))
    loop = RolloutLoop(env, team, scheduler, seed=cfg.seed, training=True)
    ckpt = latest_checkpoint(out) if cfg.resume else None
    if ckpt is not None:
        restore_checkpoint(ckpt, team, loop, device, pool)
    if cfg.diagnostics:
        # After the restore: a loaded learner starts with its diagnostics off.
        for m in team.trained_members:
            m.policy.enable_diagnostics()
        folder.updates_doc.write_text(UPDATE_COLUMNS_DOC)
    if cfg.resume:
        # Recorded once the checkpoint has loaded: a refused resume leaves the folder as it was.
        with open(folder.command, "a") as f:
            f.write((command or " ".join(["rpt", *sys.argv[1:]])) + "\n")
    csv_path = folder.episodes
    if ckpt is not None and csv_path.is_file():
        _truncate_csv(csv_path, loop.episodes)
    budget = cfg.timesteps * pool_size(team)
    every = cfg.checkpoint_every
    # NEVER: the last step may overshoot the budget (it is not always a multiple of num_envs), so "after the
    # budget" is no stand-in for "never".
    next_ckpt = (loop.env_steps // every + 1) * every if every else NEVER
    recent: deque[float] = deque(maxlen=100)
    t0 = time.perf_counter()
    appending = ckpt is not None and csv_path.is_file()
    updates_path = folder.updates
    # A checkpoint made before updates.csv existed does not know its rows (loop.updates None): start the file anew.
    updates_appending = appending and updates_path.is_file() and loop.updates is not None
    if updates_appending:
        _truncate_csv(updates_path, cast(int, loop.updates))
    else:
        loop.updates = 0
    next_updates = (loop.env_steps // UPDATES_EVERY + 1) * UPDATES_EVERY
    eval_path = folder.eval_during_training
    eval_file = None
    next_eval = NEVER
    last_eval = -1
    if evaluator is not None:
        eval_appending = ckpt is not None and eval_path.is_file()
        if eval_appending:
            last_eval = _truncate_eval_csv(eval_path, loop.env_steps)
        eval_file = open(eval_path, "a" if eval_appending else "w", newline="")
        eval_writer = csv.writer(eval_file)
        if not eval_appending:
            eval_writer.writerow(CURVE_COLUMNS)
        next_eval = (loop.env_steps // cfg.eval_every + 1) * cfg.eval_every if ckpt is not None else 0

    # A resumed run's writer purges the points the interrupted process wrote after the checkpoint (TensorBoard drops
    # steps >= purge_step; those at the checkpoint's step were written before it).
    purge = loop.env_steps + 1 if ckpt is not None else None
    tb = TensorBoardLog(folder.tensorboard, team, purge) if cfg.tensorboard else None

    def periodic_eval() -> None:
        nonlocal last_eval
        assert evaluator is not None and eval_file is not None
        rows = evaluator.evaluate(loop.env_steps)
        eval_writer.writerows(rows)
        eval_file.flush()
        if tb is not None:
            tb.evaluation([dict(zip(CURVE_COLUMNS, row, strict=True)) for row in rows])
        last_eval = loop.env_steps

    try:
        with (
            open(csv_path, "a" if appending else "w", newline="") as fcsv,
            (
                open(updates_path, "a" if updates_appending else "w", newline="")
                if cfg.diagnostics
                else contextlib.nullcontext()
            ) as fupd,
            _Progress(progress, budget, team) as bar,
            _StopSignals() as stop,
            tb if tb is not None else contextlib.nullcontext(),
        ):
            writer = csv.writer(fcsv)
            if not appending:
                writer.writerow(episode_columns(team))
            upd_writer = csv.writer(fupd) if fupd is not None else None
            if upd_writer is not None and not updates_appending:
                upd_writer.writerow(UPDATE_COLUMNS)

            def write_updates(sync: bool) -> None:
                """The update records made so far into updates.csv (and TensorBoard); ``sync``: on disk too (a
                checkpoint follows)."""
                # Diagnostics off: no records, and no wait for the learners in worker processes.
                records = loop.take_updates() if cfg.diagnostics else []
                if upd_writer is not None and fupd is not None:
                    upd_writer.writerows(update_row(m, r, team) for m, r in records)
                    fupd.flush()
                    if sync:
                        os.fsync(fupd.fileno())
                bar.learner_stats(records)
                if tb is not None:
                    tb.updates(records)
                    if sync:
                        tb.flush()  # every point up to a checkpoint is on disk before it

            bar.update(loop.env_steps, recent)
            if loop.env_steps >= next_eval:
                periodic_eval()
                next_eval += cfg.eval_every
            while loop.env_steps < budget:
                for rec in loop.step():
                    writer.writerow(episode_row(rec, team))
                    recent.append(rec.team_return)
                    if tb is not None:
                        tb.episode(rec)
                if stop.requested:
                    # Between two steps the loop is at a clean cut: checkpoint it and leave.
                    fcsv.flush()
                    os.fsync(fcsv.fileno())
                    write_updates(sync=True)
                    if eval_file is not None:
                        eval_file.flush()
                        eval_file.close()
                    bar.__exit__(None)
                    write_checkpoint(out, team, loop)
                    raise TrainingInterrupted(
                        f"{stop.requested} at env step {loop.env_steps:,}: checkpoint saved; continue with: "
                        f"rpt train --resume --out {out}"
                    )
                # An evaluation that falls due with a checkpoint is made first, so the checkpoint covers it.
                if loop.env_steps >= next_eval:
                    periodic_eval()
                    while next_eval <= loop.env_steps:
                        next_eval += cfg.eval_every
                if loop.env_steps >= next_ckpt:
                    fcsv.flush()
                    os.fsync(fcsv.fileno())
                    # The checkpoint records how many update rows exist: every update made so far is in them.
                    write_updates(sync=True)
                    write_checkpoint(out, team, loop)
                    next_ckpt += every
                elif loop.env_steps >= next_updates:
                    write_updates(sync=False)
                while next_updates <= loop.env_steps:
                    next_updates += UPDATES_EVERY
                bar.update(loop.env_steps, recent)
            fcsv.flush()
            write_updates(sync=True)
        if eval_file is not None:
            if last_eval != loop.env_steps:
                periodic_eval()
            os.fsync(eval_file.fileno())
            eval_file.close()
    finally:
        if eval_file is not None and not eval_file.closed:
            eval_file.close()
    save_team(team, folder.learners)
    seconds = time.perf_counter() - t0
    summary = {
        "env_steps": loop.env_steps,
        "episodes": loop.episodes,
        "seconds": round(seconds, 3),
        "resumed_from": str(ckpt.name) if ckpt is not None else None,
        "agent_steps": {m.name: int(m.policy.agent_steps) for m in team.trained_members},
        "updates": {m.name: int(m.policy.n_updates) for m in team.trained_members},
        # The rollout horizon each on-policy learner had (consecutive own steps per stream between update cuts).
        "horizon": {
            m.name: getattr(m.policy, "horizon_stats", None)
            for m in team.trained_members
            if m.policy.algo in ("ppo", "a2c")
        },
        "num_envs": cfg.num_envs,
    }
    folder.summary.write_text(json.dumps(summary, indent=2) + "\n")
    folder.done.write_text("")
    return TrainResult(out, loop.env_steps, loop.episodes, seconds)


class _StopSignals:
    """Ctrl-C (SIGINT) or SIGTERM asks the training loop to stop at the next step boundary, where it saves a
    checkpoint; a second Ctrl-C stops at once."""

    def __init__(self) -> None:
        self.requested: str | None = None
        self._old: dict[int, Any] = {}

    def _handler(self, signum: int, frame: object) -> None:
        if self.requested is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.requested = "interrupted" if signum == signal.SIGINT else "terminated"

    def __enter__(self) -> _StopSignals:
        import threading

        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


class _Progress:
    """A rich progress bar: env steps, recent team return, per learner its agent steps and latest entropy or ε (seen
    as the run collects update records, every 8,192 env steps), ETA."""

    def __init__(self, enabled: bool, total: int, team: Team) -> None:
        self.enabled = enabled
        self.total = total
        self.team = team
        self._last = 0.0
        self._closed = False
        self._stats: dict[str, str] = {}

    def __enter__(self) -> _Progress:
        if self.enabled:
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
            self.progress.__enter__()
            self.task = self.progress.add_task("train", total=self.total, info="")
        return self

    def learner_stats(self, records: list[tuple[Member, UpdateRecord]]) -> None:
        """Keep each learner's latest entropy (PPO, A2C) or epsilon (DQN family) from its update records."""
        for member, record in records:
            if record.entropy is not None:
                self._stats[member.name] = f"H={record.entropy:.2f}"
            elif record.epsilon is not None:
                self._stats[member.name] = f"eps={record.epsilon:.2f}"

    def update(self, steps: int, recent: deque[float]) -> None:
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

    def __exit__(self, *exc: object) -> None:
        if self.enabled and not self._closed:
            self._closed = True
            self.progress.__exit__(None, None, None)
