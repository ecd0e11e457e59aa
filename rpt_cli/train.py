"""``rpt train``: build the env and the method's team, run the rollout loop for the budget, and write a run folder
that explains itself. The loop tells its events (finished episodes, update records, evaluations, checkpoints) to
the sinks in ``rpt_cli/sinks.py``, which write the files that grow as the run goes.

Run folder::

    config.toml     the resolved config (paper.toml + user file + flags)
    command.txt     the command line
    versions.json   python, packages, git revision, seed
    team.json       slots, members, pools and target policies
    episodes.csv    one row per finished episode (columns: sinks.EPISODE_COLUMNS_DOC)
    updates.csv     one row per learner update, with its diagnostics (columns: sinks.UPDATE_COLUMNS_DOC)
    checkpoints/    step_<env steps>/<member>.zip every checkpoint_every env steps
    eval_during_training.csv   periodic evaluation (every eval_every env steps): self-play and ZSC summaries
    learners/       <member>.zip at the end (SB3's format: stable_baselines3.PPO.load reads them)
    DONE            written last; a folder without it is an unfinished run
"""

from __future__ import annotations

import dataclasses
import json
import os
import pickle
import platform
import shutil
import signal
import sys
import time
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any, cast

import torch

from rpt_cli.config import TrainConfig, check_eval_partner, config_to_toml, refuse_live_run
from rpt_cli.errors import RptError, TrainingInterrupted
from rpt_cli.evaluate import checkpoint_names
from rpt_cli.learners.backend import proof
from rpt_cli.learners.hparams import DQNConfig, default_config
from rpt_cli.provenance import code_revision
from rpt_cli.rollout import RolloutLoop
from rpt_cli.rotation import RotationScheduler
from rpt_cli.runfolder import DAMAGED_CHECKPOINT_HINT, RUN_OUTPUTS, RunFolder
from rpt_cli.seeding import SCHEME, rotation_seed
from rpt_cli.sides import check_team_roles
from rpt_cli.sinks import UPDATE_COLUMNS as UPDATE_COLUMNS  # re-exported: tests/test_updates.py imports both
from rpt_cli.sinks import UPDATE_COLUMNS_DOC as UPDATE_COLUMNS_DOC
from rpt_cli.sinks import EpisodesCsv, EvalCsv, ProgressBar, ResumePlan, Sink, TensorBoardSink, UpdatesCsv, resume_plan
from rpt_cli.store import format_duration, machine_factor, train_seconds
from rpt_cli.tblog import require_tensorboard
from rpt_cli.team import ScriptedMember, Team, build_team, check_method, copies_for_horizon, pool_size
from rpt_cli.vecenv import EnvSpec, VecMultiAgentEnv, load_factory, scenario_env, scenario_factory

#: How often (env steps) the learners' update records are collected into updates.csv, besides every checkpoint
#: and the end. Records of learners in worker processes come back then, not with every update, so that updates
#: stay pipelined; the file's content does not depend on it.
UPDATES_EVERY = 8192

#: The progress bar by the name tests/test_tensorboard.py imports it.
_Progress = ProgressBar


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


def record_resume(folder: RunFolder, env_steps: int) -> None:
    """versions.json keeps, beside the revision a run started at, each revision that continued it (``resumed``:
    the code revision, whether it was dirty, the env step it went on from): a run trained over several machines
    and checkouts says which code made it."""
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

    @property
    def rows(self) -> int:
        """Rows of eval_during_training.csv per evaluation: self-play, and ZSC with the partner if there is one."""
        return 1 if self.partner is None else 2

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


def write_checkpoint(out: Path, team: Team, loop: RolloutLoop, *, resumable: str = "latest") -> Path:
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
    if resumable == "latest":
        keep_policies_only(out, but=final.name)
    return final


def latest_checkpoint(out: Path) -> Path | None:
    done = checkpoint_names(out)
    return RunFolder(out).checkpoints / done[-1] if done else None


def restore_checkpoint(ckpt: Path, team: Team, loop: RolloutLoop, device: str, pool: Any = None) -> None:
    from rpt_cli.learners import Learner
    from rpt_cli.learners.base import is_policy_only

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


def evaluation_steps(every: int, copies: int, upto: int) -> list[int]:
    """The env steps at which the training loop makes its periodic evaluations (every ``every`` env steps), up to
    ``upto``: at the start, then at the first loop step (a multiple of ``copies``) at or after each multiple of
    ``every``, one evaluation per step however many multiples it passed. The final evaluation is not counted."""
    steps: list[int] = []
    due = 0
    while (at := -(-due // copies) * copies) <= upto:
        steps.append(at)
        due = (at // every + 1) * every
    return steps


def expected_own_steps(team: Team, budget: int) -> dict[str, int]:
    """About how many transitions (own steps) each trained member records in a run of ``budget`` env steps: every
    env step of a copy gives each slot one, to the member playing it, and a slot's pool members play it in turns
    drawn uniformly (RPT: a third of its episodes each). Agents that leave their episode early give fewer."""
    return {m.name: round(budget * sum(1 / len(team.pools[k]) for k in m.slots)) for m in team.trained_members}


def idle_learner_warnings(cfg: TrainConfig, team: Team, budget: int) -> list[str]:
    """One warning line per algorithm whose DQN-family learners the budget leaves short of their learning_starts:
    they record transitions and act epsilon-greedily, but never update (rpt_cli.learners.hparams.DQNConfig)."""
    own = expected_own_steps(team, budget)
    short: dict[tuple[str, int, int], list[str]] = {}
    for m in team.trained_members:
        conf = cfg.hparams.get(m.algo) or default_config(m.algo)
        if not isinstance(conf, DQNConfig):
            continue
        starts = conf.learning_starts
        if own[m.name] <= starts:
            short.setdefault((m.algo, own[m.name], starts), []).append(m.name)
    lines = []
    for (algo, steps, starts), names in short.items():
        one = len(names) == 1
        lines.append(
            f"warning: {algo} learner{'' if one else 's'} {', '.join(names)} get{'s' if one else ''} about "
            f"{steps:,} own steps{'' if one else ' each'} but learning_starts is {starts:,}: "
            f"{'it' if one else 'they'} will never update (lower [{algo}] learning_starts or raise --timesteps)"
        )
    return lines


def budget_line(cfg: TrainConfig, team: Team, env_steps: int, factor: float | None) -> str:
    """The line rpt train prints before its first step: the budget, the env steps left of it when a run resumes
    from ``env_steps``, and an estimate of the time they take on this machine: the cost model
    (:func:`rpt_cli.store.train_seconds`, measured on one machine) times ``factor``, how many times longer this
    machine takes (:func:`rpt_cli.store.machine_factor`); None (a GPU run: the model and the probe are CPU's): no
    estimate. The model is of HeMAC with the paper's networks, learners in the training process and a core to
    itself: other games, networks and loads take other times."""
    budget = cfg.timesteps * pool_size(team)
    n = len(team.members)
    policies = f"{n} polic{'y' if n == 1 else 'ies'}"
    line = f"budget: {cfg.timesteps:,} steps per policy ({cfg.method}, {policies}: {budget:,} env steps)"
    left = max(budget - env_steps, 0)
    if env_steps:
        line += f", {left:,} left"
    if factor is None:
        return f"{line}; no time estimate for a GPU run (the cost model is measured on CPU)"
    episodes = 0
    if cfg.eval_every:
        # The evaluations still to make: the periodic ones after env_steps (a new run's first at step 0), and the
        # final one unless the last periodic one falls on the budget.
        steps = evaluation_steps(cfg.eval_every, cfg.num_envs, budget)
        first = env_steps + 1 if env_steps else 0
        due = sum(s >= first for s in steps) + (steps[-1] < budget)
        episodes = due * cfg.eval_episodes * (2 if cfg.eval_partner else 1)
    seconds = factor * train_seconds(cfg.method, cfg.timesteps * left / budget, len(team.slots), episodes)
    return f"{line}; about {format_duration(seconds)} on this machine (estimate)"


def recorded_config(cfg: TrainConfig) -> TrainConfig:
    """The config as a run records it in config.toml: a factory-made scenario as its --env factory, the env copies
    derived from the horizon, and the roles --team names checked and in the game's order."""
    cfg = resolve_copies(resolve_scenario(cfg))
    if cfg.team:
        cfg = dataclasses.replace(cfg, team=check_team_roles(cfg.team, env_spec(cfg).slots))
    return cfg


def run(
    cfg: TrainConfig, progress: bool = True, command: str | None = None, allow_changed_env: bool = False
) -> TrainResult:
    """Train ``cfg.method`` and write the run folder; with ``cfg.resume``, continue it from its last
    checkpoint so that the result is the one an uninterrupted run would have written. Refused first: an ``out``
    another rpt process is training in, and an ``eval_partner`` run that cannot serve yet. ``allow_changed_env``:
    resume a run whose --env factory changed since it started."""
    check_method(cfg.method)
    refuse_live_run(cfg.out)
    check_eval_partner(cfg)
    cfg = recorded_config(cfg)
    out = cfg.out
    if cfg.resume:
        if RunFolder(out).finished:
            raise RptError(f"{out} holds a finished run; nothing to resume")
        from rpt_cli.evaluate import check_env_fingerprint

        check_env_fingerprint(out, env_spec(cfg), allow_changed_env, doing="resume")
        if not RunFolder(out).checkpoint_names():
            # It would start over and overwrite what the stopped run wrote: the user says so with --force.
            raise RptError(f"{out} has no checkpoint to resume from (it stopped before its first); start it over "
                           f"with: rpt train --config {RunFolder(out).config} --out {out} --force")  # fmt: skip
    elif RunFolder(out).holds_run and not cfg.force:
        refuse_existing_run(out)  # before the lock and the team are made: a quick answer
    with RunLock(out):
        return _run_locked(cfg, progress, command)


def _run_locked(cfg: TrainConfig, progress: bool, command: str | None) -> TrainResult:
    # Small networks: one intra-op thread is fastest (see TrainConfig.torch_threads). Set before any learner
    # exists: the orthogonal weight initialisation's last bits depend on the thread count.
    torch.set_num_threads(cfg.torch_threads)
    proof.set_mode(cfg.fast_path)
    env, spec = make_vec_env(cfg)
    device = resolve_device(cfg.device)
    processes = cfg.learner_processes
    if processes < 0:
        long_run = cfg.timesteps * (3 if cfg.method == "rpt" else 1) >= AUTO_PROCESSES_MIN_STEPS
        processes = 2 if long_run and (os.cpu_count() or 1) >= 2 and device == "cpu" else 0
    if processes:
        from rpt_cli.learners.remote import LearnerPool

        with LearnerPool(processes, cfg.torch_threads, cfg.fast_path) as pool:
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
    team.env, team.run, team.run_seed, team.team_roles = spec, out, cfg.seed, cfg.team
    evaluator = TrainingEvaluator(cfg, team) if cfg.eval_every else None
    if cfg.tensorboard:
        require_tensorboard()  # refused before anything is written
    if not cfg.resume:
        prepare_run_folder(out, cfg.force)
        folder.config.write_text(config_to_toml(cfg))
        folder.command.write_text((command or " ".join(["rpt", *sys.argv[1:]])) + "\n")
        folder.versions.write_text(json.dumps(versions(cfg), indent=2) + "\n")
        folder.team.write_text(json.dumps(team.describe(), indent=2) + "\n")
        from rpt_cli.evaluate import record_env_fingerprint

        record_env_fingerprint(out, spec)  # --env runs: the factory's source hash and spaces, in team.json

    scheduler = RotationScheduler([len(p) for p in team.pools], seed=rotation_seed(cfg.seed))
    loop = RolloutLoop(env, team, scheduler, seed=cfg.seed, training=True)
    ckpt = latest_checkpoint(out) if cfg.resume else None
    plan = None
    if ckpt is not None:
        restore_checkpoint(ckpt, team, loop, device, pool)
        plan = _resume_plan(cfg, folder, team, loop, ckpt, evaluator)
    if cfg.diagnostics:
        # After the restore: a loaded learner starts with its diagnostics off.
        for m in team.trained_members:
            m.policy.enable_diagnostics()
    budget = cfg.timesteps * pool_size(team)
    # After every refusal, before the first step: what the run will do, and about how long it takes here.
    print(budget_line(cfg, team, loop.env_steps, None if device != "cpu" else machine_factor()), file=sys.stderr)
    if cfg.resume:
        # Recorded once the checkpoint has loaded and the files it continues are checked: a refused resume leaves
        # the folder as it was.
        with open(folder.command, "a") as f:
            f.write((command or " ".join(["rpt", *sys.argv[1:]])) + "\n")
        record_resume(folder, loop.env_steps)
    else:
        for line in idle_learner_warnings(cfg, team, budget):
            print(line, file=sys.stderr)
    if plan is not None and ckpt is not None:
        for note in plan.notes():
            print(f"resume from {ckpt.name}: {note}", file=sys.stderr)
    sinks, evals = _open_sinks(cfg, folder, team, loop, plan, progress=progress, budget=budget)

    every = cfg.checkpoint_every
    # NEVER: the last step may overshoot the budget (it is not always a multiple of num_envs), so "after the
    # budget" is no stand-in for "never".
    next_ckpt = (loop.env_steps // every + 1) * every if every else NEVER
    next_updates = (loop.env_steps // UPDATES_EVERY + 1) * UPDATES_EVERY
    next_eval = NEVER
    last_eval = -1
    if evals is not None:
        # Due next: the first multiple of eval_every after the last evaluation made (0 in a new run). A resume from
        # a checkpoint that a signal asked for at a step an evaluation was due makes that evaluation first.
        last_eval = evals.last_env_steps
        next_eval = (last_eval // cfg.eval_every + 1) * cfg.eval_every if last_eval >= 0 else 0
    t0 = time.perf_counter()

    def evaluate() -> None:
        nonlocal last_eval
        assert evaluator is not None
        rows = evaluator.evaluate(loop.env_steps)
        for sink in sinks:
            sink.on_evaluation(rows)
        last_eval = loop.env_steps

    def collect_updates() -> None:
        # Diagnostics off: no records, and no wait for the learners in worker processes.
        records = loop.take_updates() if cfg.diagnostics else []
        for sink in sinks:
            sink.on_updates(records)

    def checkpoint() -> None:
        # The checkpoint records how many update rows exist: every update made so far is in them.
        collect_updates()
        for sink in sinks:
            sink.on_checkpoint()
        write_checkpoint(out, team, loop, resumable=cfg.resumable_checkpoints)

    try:
        with _StopSignals() as stop:
            if loop.env_steps >= next_eval:
                evaluate()
                while next_eval <= loop.env_steps:
                    next_eval += cfg.eval_every
            while loop.env_steps < budget:
                episodes = loop.step()
                for sink in sinks:
                    sink.on_episodes(loop.env_steps, episodes)
                if stop.requested:
                    # Between two steps the loop is at a clean cut: checkpoint it and leave.
                    checkpoint()
                    raise TrainingInterrupted(
                        f"{stop.requested} at env step {loop.env_steps:,}: checkpoint saved; continue with: "
                        f"rpt train --resume --out {out}"
                    )
                # An evaluation that falls due with a checkpoint is made first, so the checkpoint covers it.
                if loop.env_steps >= next_eval:
                    evaluate()
                    while next_eval <= loop.env_steps:
                        next_eval += cfg.eval_every
                if loop.env_steps >= next_ckpt:
                    checkpoint()
                    next_ckpt += every
                elif loop.env_steps >= next_updates:
                    collect_updates()
                while next_updates <= loop.env_steps:
                    next_updates += UPDATES_EVERY
            collect_updates()
        if evaluator is not None and last_eval != loop.env_steps:
            evaluate()
    finally:
        for sink in sinks:
            sink.close()
    latest_only = cfg.resumable_checkpoints == "latest"
    save_team(team, folder.learners, policy_only=latest_only)
    if latest_only:
        keep_policies_only(out)
    seconds = time.perf_counter() - t0
    folder.summary.write_text(json.dumps(run_summary(cfg, team, loop, ckpt, seconds), indent=2) + "\n")
    folder.done.write_text("")
    return TrainResult(out, loop.env_steps, loop.episodes, seconds)


def _resume_plan(
    cfg: TrainConfig, folder: RunFolder, team: Team, loop: RolloutLoop, ckpt: Path, evaluator: TrainingEvaluator | None
) -> ResumePlan:
    """What the run resumed from ``ckpt`` (the loop holds its state) keeps of each CSV file it continues, checked
    before anything is written (``rpt_cli.sinks.resume_plan``)."""
    if loop.updates is None:
        # A checkpoint made before updates.csv existed does not know its rows: the file starts anew.
        loop.updates = 0
        updates = None
    else:
        updates = loop.updates if cfg.diagnostics else None
    evaluations = None if evaluator is None else evaluation_steps(cfg.eval_every, loop.n, loop.env_steps)
    rows = 1 if evaluator is None else evaluator.rows
    return resume_plan(folder, team, ckpt, loop.env_steps, loop.episodes, updates, evaluations, rows)


def _open_sinks(
    cfg: TrainConfig,
    folder: RunFolder,
    team: Team,
    loop: RolloutLoop,
    plan: ResumePlan | None,
    progress: bool,
    budget: int,
) -> tuple[list[Sink], EvalCsv | None]:
    """The sinks of a run (and its eval_during_training.csv, whose last evaluation the loop needs). On a resume
    (``plan``: the cuts of its files, ``_resume_plan``), each keeps what the checkpoint knows of."""
    sinks: list[Sink] = [EpisodesCsv(folder, team, plan.episodes if plan is not None else None)]
    if cfg.diagnostics:
        sinks.append(UpdatesCsv(folder, team, plan.updates if plan is not None else None))
    evals = None
    if cfg.eval_every:
        evals = EvalCsv(folder.eval_during_training, plan.evaluations if plan is not None else None)
        sinks.append(evals)
    if cfg.tensorboard:
        sinks.append(TensorBoardSink(folder.tensorboard, team, resumed_at=loop.env_steps if plan is not None else None))
    sinks.append(ProgressBar(progress, budget, team, loop.env_steps))
    return sinks, evals


def run_summary(cfg: TrainConfig, team: Team, loop: RolloutLoop, ckpt: Path | None, seconds: float) -> dict[str, Any]:
    """summary.json: the run's totals, written at its end."""
    return {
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
