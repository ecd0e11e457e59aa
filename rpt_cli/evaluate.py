"""Evaluation of trained runs on fixed episode seeds (common random numbers): self-play, zero-shot coordination
with a held-out partner, and cross-play between runs.

Every evaluation with seed ``s`` plays episode ``j`` on episode seed ``s + j``, for every method, every partner
and every scripted baseline, so two evaluations with the same seed meet exactly the same episodes and can be
compared episode by episode (paired tests remove most of HeMAC's episode-to-episode variance). In ZSC the slot
whose policy is replaced in episode ``j`` is also a function of ``s`` alone, so every method meets the partner in
the same slots on the same episodes.

A team's *target policies* are evaluated: the learner each slot trained (for RPT the slot's PPO member, for
shared PPO the role's shared policy, for a scripted run the scripted policy).
"""

from __future__ import annotations

import difflib
import json
import os
import re
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from envs.hemac.config import ScenarioConfig, ScenarioError, make_config
from envs.hemac.core import action_spaces, end_reason_name, observation_spaces
from envs.hemac.episodes import Actor, EpisodeStats, run_team_episodes, scripted_slot
from envs.hemac.scripted import SCRIPTED_POLICIES
from rpt_cli.errors import RptError
from rpt_cli.learners import Learner
from rpt_cli.provenance import code_revision
from rpt_cli.seeding import SCHEME, SeedTree
from rpt_cli.vecenv import slot_role

EVAL_DIR = "eval"
#: A run's checkpoint folders, ``checkpoints/step_<env steps>/``; one is complete once its loop state is written.
CHECKPOINTS = "checkpoints"
LOOP_STATE = "loop_state.pkl"
SLOT_CHOICES = ("all", "drones", "observers")
#: Algorithms whose evaluation policy is the greedy one (argmax of Q) in every condition: self-play, ZSC,
#: cross-play and the curves. Their ε-greedy behaviour is a training device, not the policy.
VALUE_BASED = ("dqn", "ddqn")


def action_mode(target: Any, deterministic: bool) -> str:
    """How a slot's target policy acts in an evaluation: ``scripted``, ``greedy`` (DQN-family, always),
    ``deterministic`` (an actor-critic's most likely action) or ``sampled``."""
    if isinstance(target, str):
        return "scripted"
    if getattr(target, "algo", None) in VALUE_BASED:
        return "greedy"
    return "deterministic" if deterministic else "sampled"


class LearnedActor:
    """A learner's policy as an actor: ``predict`` with the normaliser frozen, nothing recorded."""

    def __init__(self, learner: Any, deterministic: bool) -> None:
        self.learner = learner
        self.deterministic = deterministic

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.asarray(self.learner.predict(obs, deterministic=self.deterministic))


@dataclass
class TeamPolicies:
    """The target policy of every slot of one team (a run, a checkpoint of a run, live learners or a scripted
    policy), with what is needed to label its results."""

    label: str
    """Method name (``ippo``, ``rpt``, ``scripted:greedy``...)."""
    method: str
    scenario: ScenarioConfig
    slots: list[str]
    targets: list[Any]
    """Per slot: a learner (anything with ``predict``/``seed_eval``) or a scripted policy's name."""
    run: Path | None = None
    run_seed: int | None = None
    checkpoint: str | None = None
    scenario_overrides: dict[str, Any] = field(default_factory=dict)

    @property
    def target_agent_steps(self) -> int | None:
        """Agent steps of slot 0's target policy, per slot it plays (the x axis of the paper's Figures 2-3:
        IPPO's and shared PPO's equal the env steps, RPT's are about a third of them)."""
        first = self.targets[0]
        if isinstance(first, str):
            return None
        plays = sum(1 for t in self.targets if t is first)
        return int(first.agent_steps) // plays

    def action_modes(self, deterministic: bool) -> dict[str, str]:
        """Slot -> how its target policy acts in an evaluation with this ``deterministic`` flag."""
        return {slot: action_mode(t, deterministic) for slot, t in zip(self.slots, self.targets, strict=True)}

    def actors(self, deterministic: bool, seed: int, side: str = "team") -> list[Actor]:
        """One actor per slot; learners' evaluation generators restart from the evaluation seed tree's ``side``
        child (each learner once): ``team`` for the evaluated team, ``partner`` for a ZSC partner or a
        cross-play guest, so a policy met by itself is never in lock-step. DQN-family policies act greedily."""
        seed = seed if side == "team" else SeedTree.eval(seed).child(side).int32()
        seeded: set[int] = set()
        out: list[Actor] = []
        for slot, target in zip(self.slots, self.targets, strict=True):
            if isinstance(target, str):
                # Seeded as every scripted team is, so it plays exactly as the scripted baselines do.
                out.append(scripted_slot(self.scenario, target, slot_role(slot), int(slot.rsplit("_", 1)[1]), seed))
            else:
                if id(target) not in seeded:
                    target.seed_eval(seed)
                    seeded.add(id(target))
                out.append(LearnedActor(target, action_mode(target, deterministic) != "sampled"))
        return out


def run_scenario(run: Path) -> tuple[ScenarioConfig, dict[str, Any], dict[str, Any]]:
    """The scenario a run folder was trained on, its overrides and its [train] table."""
    path = run / "config.toml"
    if not path.is_file():
        raise RptError(f"{run} is not a run folder (no config.toml); make one with: rpt train --out {run}")
    try:
        doc = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise RptError(f"{path} is damaged ({exc}); retrain the run") from None
    train = doc.get("train", {})
    if train.get("env") not in (None, "none"):
        raise RptError(f"{run} was trained on --env {train['env']}; rpt evaluates HeMAC runs only")
    overrides = dict(doc.get("scenario", {}))
    try:
        scenario = make_config(str(train.get("scenario", "simple_fleet_2q2o")), **overrides)
    except ScenarioError as exc:
        raise RptError(f"{path}: {exc}") from None
    return scenario, overrides, train


def checkpoint_names(run: Path) -> list[str]:
    """The run's complete checkpoints, oldest first (step numbers are zero-padded, so names sort by step)."""
    folder = Path(run) / CHECKPOINTS
    if not folder.is_dir():
        return []
    return sorted(p.name for p in folder.glob("step_*") if (p / LOOP_STATE).is_file())


def _resolve_checkpoint(run: Path, checkpoint: str | None) -> tuple[Path, str | None]:
    if checkpoint is None:
        if not (run / "DONE").exists():
            raise RptError(
                f"{run} is an unfinished run (no DONE marker); resume it with: rpt train --resume --out {run} "
                "(or evaluate a checkpoint with --checkpoint latest)"
            )
        return run / "learners", None
    folder = run / CHECKPOINTS
    done = checkpoint_names(run)
    if not done:
        raise RptError(f"{run} has no complete checkpoint; train with --checkpoint-every N to make them")
    name = done[-1] if checkpoint == "latest" else checkpoint
    digits = name.removeprefix("step_")
    if digits.isdigit():
        name = f"step_{int(digits):010d}"  # "500", "step_500" and "step_0000000500" name one checkpoint
    if name not in done:
        near = difflib.get_close_matches(name, done, n=1)
        hint = f"did you mean '{near[0]}'? " if near else ""
        raise RptError(f"{run} has no checkpoint '{checkpoint}'; {hint}available: {', '.join(done)}")
    return folder / name, name


def load_team(run: Path, checkpoint: str | None = None, device: str = "cpu") -> TeamPolicies:
    """The target policies of a finished run (``learners/``) or of one of its checkpoints (``latest``,
    ``step_N`` or an env-step count)."""
    run = Path(run)
    if not run.is_dir():
        raise RptError(f"no run folder at {run}; make one with: rpt train --out {run}")
    team_file = run / "team.json"
    if not team_file.is_file():
        raise RptError(f"{run} is not a run folder (no team.json); make one with: rpt train --out {run}")
    try:
        team = json.loads(team_file.read_text())
        slots, names, method = list(team["slots"]), list(team["targets"]), str(team["method"])
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise RptError(f"{team_file} is damaged ({exc}); retrain the run") from None
    scenario, overrides, train = run_scenario(run)
    folder, ckpt_name = _resolve_checkpoint(run, checkpoint)
    if slots != scenario.agents:
        raise RptError(f"{run}: team slots {slots} do not match scenario {scenario.name}'s agents {scenario.agents}")
    cache: dict[str, Any] = {}
    for name in names:
        if name in cache:
            continue
        scripted = folder / f"{name}.json"
        if scripted.is_file():
            cache[name] = str(json.loads(scripted.read_text())["scripted"])
        else:
            path = folder / f"{name}.zip"
            if not path.is_file():
                raise RptError(f"{run}: target policy {path.name} is missing from {folder}; retrain the run")
            cache[name] = Learner.load(path, device=device)
    targets = [cache[name] for name in names]
    policies = TeamPolicies(
        label=method,
        method=method,
        scenario=scenario,
        slots=slots,
        targets=targets,
        run=run,
        run_seed=int(train.get("seed", 0)),
        checkpoint=ckpt_name,
        scenario_overrides=overrides,
    )
    check_spaces(policies, str(run))
    return policies


def scripted_team(name: str, scenario: ScenarioConfig) -> TeamPolicies:
    """A scripted policy in every slot."""
    if name not in SCRIPTED_POLICIES:
        near = difflib.get_close_matches(name, SCRIPTED_POLICIES, n=1)
        hint = f"did you mean 'scripted:{near[0]}'? " if near else ""
        raise RptError(f"unknown scripted policy '{name}'; {hint}choices: {', '.join(SCRIPTED_POLICIES)}")
    return TeamPolicies(
        label=f"scripted:{name}",
        method=f"scripted:{name}",
        scenario=scenario,
        slots=list(scenario.agents),
        targets=[name] * scenario.n_agents,
    )


def check_spaces(team: TeamPolicies, where: str) -> None:
    """Every learned target acts in its slot's spaces."""
    obs_spaces = observation_spaces(team.scenario)
    act_spaces = action_spaces(team.scenario)
    for slot, target in zip(team.slots, team.targets, strict=True):
        if isinstance(target, str):
            continue
        role = 0 if slot_role(slot) == "observer" else 1
        if target.observation_space != obs_spaces[role] or target.action_space != act_spaces[role]:
            raise RptError(
                f"{where}: the policy for {slot} observes {target.observation_space} and acts in "
                f"{target.action_space}, but {team.scenario.name} gives that slot {obs_spaces[role]} and "
                f"{act_spaces[role]}"
            )


def check_partner(team: TeamPolicies, partner: TeamPolicies) -> None:
    """The partner was made for the same scenario (so every slot's spaces agree)."""
    if partner.scenario != team.scenario:
        where = partner.run or partner.label
        raise RptError(
            f"partner {where} was trained on scenario {partner.scenario.name}"
            f"{' with overrides ' + str(partner.scenario_overrides) if partner.scenario_overrides else ''}, but "
            f"{team.run or team.label} on {team.scenario.name}"
            f"{' with overrides ' + str(team.scenario_overrides) if team.scenario_overrides else ''}; "
            "use a partner trained on the same scenario"
        )
    check_spaces(partner, f"partner {partner.run or partner.label}")


def train_command(method: str, team: TeamPolicies, seed: int, out: Path) -> str:
    """The ``rpt train`` command that makes a partner run for ``team``'s scenario."""
    cmd = f"rpt train --method {method} --scenario {team.scenario.name} --seed {seed} --out {out}"
    if team.scenario_overrides and team.run is not None:
        cmd += f" --config {team.run / 'config.toml'}"
    return cmd


def resolve_partner(
    spec: str,
    team: TeamPolicies,
    partner_run: Path | None = None,
    partner_seed: int = 0,
    device: str = "cpu",
) -> TeamPolicies:
    """The held-out partner: ``scripted:NAME``, or a method name whose run is ``partner_run`` (default: the
    sibling folder ``<method>_seed<partner_seed>`` next to the evaluated run, as ``rpt train`` names it)."""
    from rpt_cli.team import check_method

    if spec.startswith("scripted:"):
        if partner_run is not None:
            raise RptError("--partner-run is for learned partners; a scripted partner needs no run")
        check_method(spec)
        return scripted_team(spec.split(":", 1)[1], team.scenario)
    check_method(spec)
    if partner_run is None:
        base = team.run.parent if team.run is not None else Path("runs")
        partner_run = base / f"{spec}_seed{partner_seed}"
    if not (partner_run / "team.json").is_file() or not (partner_run / "DONE").exists():
        state = "is unfinished" if (partner_run / "team.json").is_file() else "does not exist"
        raise RptError(
            f"partner run {partner_run} {state}; make it with: {train_command(spec, team, partner_seed, partner_run)}"
        )
    partner = load_team(partner_run, device=device)
    if partner.method != spec:
        raise RptError(f"partner run {partner_run} holds a {partner.method} run, not {spec}; pass the right --partner")
    check_partner(team, partner)
    return partner


def episode_seeds(seed: int, episodes: int) -> list[int]:
    """The episode seeds of an evaluation: ``seed``, ``seed + 1``, ..."""
    if episodes < 1:
        raise RptError(f"episodes must be at least 1, got {episodes}")
    if seed < 0:
        raise RptError(f"the evaluation seed must be non-negative, got {seed}")
    return [seed + j for j in range(episodes)]


def swap_candidates(scenario: ScenarioConfig, which: str) -> list[int]:
    """The slot indices ZSC may swap: every slot, the drones' or the observers'."""
    if which not in SLOT_CHOICES:
        near = difflib.get_close_matches(which, SLOT_CHOICES, n=1)
        hint = f"did you mean '{near[0]}'? " if near else ""
        raise RptError(f"unknown --slots '{which}'; {hint}choices: {', '.join(SLOT_CHOICES)}")
    agents = scenario.agents
    if which == "all":
        return list(range(len(agents)))
    role = "drone" if which == "drones" else "observer"
    return [k for k, a in enumerate(agents) if slot_role(a) == role]


def zsc_swaps(seed: int, episodes: int, candidates: Sequence[int]) -> np.ndarray:
    """The slot swapped in each episode: uniform over ``candidates``, a function of the evaluation seed only."""
    rng = SeedTree.eval(seed).child("zsc-swaps").generator()
    return np.asarray(candidates, np.int64)[rng.integers(len(candidates), size=episodes)]


def _frame(
    stats: EpisodeStats,
    seeds: Sequence[int],
    slots: Sequence[str],
    swapped: Sequence[str],
    partner: str,
    modes: dict[str, str],
    partner_modes: dict[str, str] | None = None,
) -> pd.DataFrame:
    """One row per episode; ``mode_<slot>`` is how the policy in that slot acted (the partner's mode in the
    swapped slot)."""
    df = pd.DataFrame(
        {
            "episode": np.arange(len(seeds)),
            "episode_seed": np.asarray(seeds, np.int64),
            "swapped_slot": list(swapped),
            "partner": partner,
            "team_return": np.round(stats.team_return, 6),
            "length": stats.length,
            "captures": stats.captures,
            "end_reason": [end_reason_name(int(r)) for r in stats.end_reason],
        }
    )
    for k, slot in enumerate(slots):
        df[f"return_{slot}"] = np.round(stats.slot_returns[:, k], 6)
    swapped_arr = np.asarray(swapped, dtype=object)
    for slot in slots:
        col = np.full(len(seeds), modes[slot], dtype=object)
        if partner_modes is not None:
            col[swapped_arr == slot] = partner_modes[slot]
        df[f"mode_{slot}"] = col
    return df


def selfplay(
    team: TeamPolicies, episodes: int, seed: int = 0, deterministic: bool = False, num_envs: int = 64
) -> pd.DataFrame:
    """Self-play of the team's target policies, one row per episode."""
    seeds = episode_seeds(seed, episodes)
    slot_actors = [[a] for a in team.actors(deterministic, seed)]
    stats = run_team_episodes(team.scenario, slot_actors, None, seeds, num_envs=num_envs)
    return _frame(stats, seeds, team.slots, [""] * episodes, "", team.action_modes(deterministic))


def zsc(
    team: TeamPolicies,
    partner: TeamPolicies,
    episodes: int,
    seed: int = 0,
    deterministic: bool = False,
    partner_deterministic: bool | None = None,
    slots: str = "all",
    num_envs: int = 64,
) -> pd.DataFrame:
    """Zero-shot coordination: in each episode one slot, drawn uniformly from ``slots``, is played by the
    partner's policy for that slot; the others by the team's target policies. ``swapped_slot`` records it.
    The partner's actor-critic policies act as the team's do unless ``partner_deterministic`` says otherwise;
    its DQN-family policies act greedily, as everywhere."""
    check_partner(team, partner)
    seeds = episode_seeds(seed, episodes)
    swapped = zsc_swaps(seed, episodes, swap_candidates(team.scenario, slots))
    own = team.actors(deterministic, seed)
    # The partner's generators get their own stream, so a partner evaluated against itself is not in lock-step.
    pdet = deterministic if partner_deterministic is None else partner_deterministic
    theirs = partner.actors(pdet, seed, "partner")
    choice = np.zeros((episodes, team.scenario.n_agents), np.int64)
    choice[np.arange(episodes), swapped] = 1
    stats = run_team_episodes(team.scenario, [[a, b] for a, b in zip(own, theirs, strict=True)], choice, seeds,
                              num_envs=num_envs)  # fmt: skip
    swapped_names = [team.slots[k] for k in swapped]
    modes = team.action_modes(deterministic)
    return _frame(stats, seeds, team.slots, swapped_names, partner.label, modes, partner.action_modes(pdet))


def crossplay_pair(
    host: TeamPolicies,
    guest: TeamPolicies,
    episodes: int,
    seed: int = 0,
    deterministic: bool = False,
    num_envs: int = 64,
) -> pd.DataFrame:
    """For every slot: the guest's policy in that slot among the host's policies, on the same episode seeds.
    The rows of all slots are played in one batch; ``swapped_slot`` says which slot the guest played."""
    check_partner(host, guest)
    seeds = episode_seeds(seed, episodes)
    n_slots = host.scenario.n_agents
    own = host.actors(deterministic, seed)
    theirs = guest.actors(deterministic, seed, "partner")
    choice = np.zeros((n_slots * episodes, n_slots), np.int64)
    for k in range(n_slots):
        choice[k * episodes : (k + 1) * episodes, k] = 1
    all_seeds = seeds * n_slots
    stats = run_team_episodes(host.scenario, [[a, b] for a, b in zip(own, theirs, strict=True)], choice, all_seeds,
                              num_envs=num_envs)  # fmt: skip
    swapped = [s for s in host.slots for _ in range(episodes)]
    modes, guest_modes = host.action_modes(deterministic), guest.action_modes(deterministic)
    df = _frame(stats, all_seeds, host.slots, swapped, guest.label, modes, guest_modes)
    df["episode"] = np.tile(np.arange(episodes), n_slots)
    return df


# ------------------------------------------------------------------------------------ evaluation over training

#: Columns of eval_during_training.csv and of the eval/over_training_*.csv files made from checkpoints.
CURVE_COLUMNS = [
    "env_steps", "target_agent_steps", "condition", "partner", "episodes", "seed", "deterministic",
    "mean", "std", "se", "ci_low", "ci_high",
]  # fmt: skip


def curve_row(
    env_steps: int, team: TeamPolicies, condition: str, partner: str, df: pd.DataFrame, seed: int, det: bool
) -> list[Any]:
    """One point of an evaluation-over-training curve."""
    from rpt_cli.stats import summarize

    s = summarize([df["team_return"].to_numpy()], n_boot=2000)
    return [
        env_steps, team.target_agent_steps, condition, partner, len(df), seed, det,
        round(s.mean, 4), round(s.std, 4), round(s.se, 4), round(s.ci_low, 4), round(s.ci_high, 4),
    ]  # fmt: skip


def over_training(
    run: Path,
    condition: str,
    episodes: int,
    seed: int = 0,
    deterministic: bool = False,
    partner: TeamPolicies | None = None,
    partner_deterministic: bool | None = None,
    slots: str = "all",
    num_envs: int = 64,
) -> pd.DataFrame:
    """Evaluate every checkpoint of a run, and its final policies when it finished, on the same episodes:
    one row per point (the columns of eval_during_training.csv)."""
    names = checkpoint_names(run)
    points: list[tuple[int, str | None]] = [(int(n.split("_", 1)[1]), n) for n in names]
    if (Path(run) / "DONE").exists():
        summary = json.loads((Path(run) / "summary.json").read_text())
        final = int(summary["env_steps"])
        points = [p for p in points if p[0] != final] + [(final, None)]
    if not points:
        raise RptError(f"{run} has no complete checkpoint and is unfinished; nothing to evaluate")
    rows = []
    for env_steps, name in points:
        team = load_team(run, name)
        if condition == "selfplay":
            df, label = selfplay(team, episodes, seed, deterministic, num_envs=num_envs), ""
        else:
            assert partner is not None
            df = zsc(team, partner, episodes, seed, deterministic, partner_deterministic, slots, num_envs=num_envs)
            label = partner.label
        rows.append(curve_row(env_steps, team, condition, label, df, seed, deterministic))
    return pd.DataFrame(rows, columns=CURVE_COLUMNS)


def default_curve_path(run: Path, condition: str, deterministic: bool, partner: str | None, slots: str) -> Path:
    """``RUN/eval/over_training_<stem>.csv``."""
    return Path(run) / EVAL_DIR / f"over_training_{eval_stem(condition, deterministic, partner, slots)}.csv"


def write_curve(df: pd.DataFrame, meta: dict[str, Any], csv_path: Path, force: bool = False) -> tuple[Path, Path]:
    """An evaluation-over-training CSV and its sidecar (``kind`` rpt-eval-curve)."""
    return write_eval(df, {"kind": "rpt-eval-curve", **meta}, csv_path, force)


# ---------------------------------------------------------------------------------------------- output files


def label_for(spec: str) -> str:
    """A file-name-safe tag for a partner or checkpoint ('scripted:greedy' -> 'scripted-greedy')."""
    return re.sub(r"[^A-Za-z0-9._-]+", "-", spec).strip("-")


def eval_stem(condition: str, deterministic: bool, partner: str | None = None, slots: str = "all") -> str:
    """The name an evaluation's files share: ``selfplay_<mode>`` or ``zsc_<partner>_<slots>_<mode>``."""
    mode = "deterministic" if deterministic else "stochastic"
    return f"selfplay_{mode}" if condition == "selfplay" else f"zsc_{label_for(partner or '')}_{slots}_{mode}"


def default_eval_path(
    team: TeamPolicies, condition: str, deterministic: bool, partner: str | None = None, slots: str = "all"
) -> Path:
    """``RUN/eval/selfplay_<mode>[@checkpoint].csv`` or ``RUN/eval/zsc_<partner>_<slots>_<mode>[@checkpoint].csv``."""
    assert team.run is not None
    stem = eval_stem(condition, deterministic, partner, slots)
    if team.checkpoint:
        stem += f"@{team.checkpoint}"
    return team.run / EVAL_DIR / f"{stem}.csv"


def refuse_overwrite(paths: Sequence[Path], force: bool) -> None:
    """Refuse to replace existing result files unless ``force``; check the folder is writable."""
    existing = [p for p in paths if p.exists()]
    if existing and not force:
        raise RptError(f"{existing[0]} already exists; pass --force to replace it or --out to write elsewhere")
    for p in paths:
        folder = p.parent
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RptError(f"cannot create {folder}: {exc.strerror}") from None
        if not os.access(folder, os.W_OK):
            raise RptError(f"cannot write to {folder}: permission denied")


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to a temporary file beside ``path``, then rename it into place."""
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise RptError(f"cannot write {path}: {exc.strerror}") from None


def versions() -> dict[str, Any]:
    """Packages, the code's revision and the seeding scheme, as recorded in every evaluation's sidecar."""
    out: dict[str, Any] = {}
    for pkg in ("rpt", "torch", "stable-baselines3", "numpy"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = None
    out["seeding"] = SCHEME
    out.update(code_revision())
    return out


def eval_meta(
    team: TeamPolicies,
    df: pd.DataFrame,
    *,
    condition: str,
    seed: int,
    deterministic: bool,
    partner: TeamPolicies | None = None,
    partner_deterministic: bool | None = None,
    slots: str | None = None,
    command: str | None = None,
) -> dict[str, Any]:
    """What an evaluation file records about how it was made, with its summary statistics."""
    from rpt_cli.stats import summarize

    summary = summarize([df["team_return"].to_numpy()]).as_dict()
    meta: dict[str, Any] = {
        "kind": "rpt-eval",
        "condition": condition,
        "run": str(team.run.resolve()) if team.run else None,
        "method": team.method,
        "run_seed": team.run_seed,
        "checkpoint": team.checkpoint,
        "target_agent_steps": team.target_agent_steps,
        "scenario": team.scenario.name,
        "scenario_overrides": team.scenario_overrides,
        "episodes": len(df),
        "seed": seed,
        "deterministic": deterministic,
        "partner": partner.label if partner else None,
        "partner_run": str(partner.run.resolve()) if partner and partner.run else None,
        "partner_deterministic": partner_deterministic,
        "action_modes": team.action_modes(deterministic),
        "partner_action_modes": (
            partner.action_modes(deterministic if partner_deterministic is None else partner_deterministic)
            if partner
            else None
        ),
        "slots": slots,
        "command": command,
        "versions": versions(),
        "summary": summary,
    }
    if condition == "zsc":
        meta["per_slot"] = {
            slot: summarize([g["team_return"].to_numpy()]).as_dict() for slot, g in df.groupby("swapped_slot")
        }
    return meta


def write_eval(df: pd.DataFrame, meta: dict[str, Any], csv_path: Path, force: bool = False) -> tuple[Path, Path]:
    """The per-episode CSV and its JSON sidecar (same name, .json)."""
    json_path = csv_path.with_suffix(".json")
    refuse_overwrite([csv_path, json_path], force)
    write_atomic(csv_path, df.to_csv(index=False))
    write_atomic(json_path, json.dumps(meta, indent=2, default=str) + "\n")
    return csv_path, json_path


def read_eval(csv_path: Path) -> tuple[pd.DataFrame, dict[str, Any]]:
    """An evaluation file and its sidecar."""
    json_path = csv_path.with_suffix(".json")
    try:
        meta = json.loads(json_path.read_text())
        df = pd.read_csv(csv_path, keep_default_na=False)
    except (OSError, json.JSONDecodeError, pd.errors.ParserError) as exc:
        raise RptError(f"cannot read evaluation {csv_path} ({exc}); rerun the evaluation with --force") from None
    if meta.get("kind") != "rpt-eval" or "team_return" not in df.columns:
        raise RptError(f"{csv_path} is not an rpt evaluation file")
    return df, meta
