"""``rpt render``: one episode as a GIF, with a one-line summary: of a scripted policy on a HeMAC scenario, or of
a trained run's policies (self-play or a ZSC pairing) on any env it was trained on."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pettingzoo.utils.env import AECEnv, ParallelEnv

from envs.hemac.config import ScenarioError, get_preset
from envs.hemac.parallel import parallel_env
from envs.hemac.render import render_frame, save_gif
from envs.hemac.scripted import SCRIPTED_POLICIES, make_scripted, scripted_slot_seed
from rpt_cli.errors import RptError, did_you_mean
from rpt_cli.vecenv import HeMACVecEnv, scenario_factory


@dataclass(frozen=True)
class RenderConfig:
    """What ``rpt render`` draws."""

    scenario: str = "simple_fleet_2q2o"
    """Scenario preset name."""
    policy: str = "brake-circle"
    """Scripted policy for every slot."""
    out: Path | None = None
    """GIF path (default: ``<scenario>.gif``); refused if it exists unless force, or if its folder is missing."""
    seed: int = 0
    """Episode seed."""
    max_frames: int = 600
    """Stop after this many cycles."""
    every: int = 2
    """Keep one frame in this many."""
    force: bool = False
    """Overwrite an existing file."""


def gif_name(game: str) -> Path:
    """The default GIF of a game: ``<scenario>.gif``, or for an ``--env module:factory`` the module's name and the
    factory's (``simple_adversary_v3-parallel_env.gif``, ``my_envs-spread.gif``): a PettingZoo module's factory is
    most often ``parallel_env``, which alone would name every game alike."""
    if ":" not in game:
        return Path(f"{game}.gif")
    module, factory = game.rsplit(":", 1)
    stem = Path(module).stem if module.endswith(".py") else module.rsplit(".", 1)[-1]
    return Path(f"{stem}-{factory}.gif")


def run_gif_name(run: Path) -> Path:
    """The default GIF of a trained run: named after the game its config.toml records (read as text, so that the
    output path is checked before torch is imported); a run folder without one gets ``episode.gif`` (and is
    refused when it is loaded)."""
    import tomllib

    from rpt_cli.runfolder import RunFolder

    try:
        train = tomllib.loads(RunFolder(run).config.read_text()).get("train", {})
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return Path("episode.gif")
    env = train.get("env")
    return gif_name(str(env) if env not in (None, "", "none") else str(train.get("scenario", "simple_fleet_2q2o")))


def _check_gif_path(out: Path, force: bool) -> None:
    """Before any work (and before torch is imported): refuse an existing file (without force), another suffix than
    .gif, or an output folder that is missing or no folder."""
    if out.exists() and not force:
        raise RptError(f"{out} already exists; pass --force to overwrite it or choose another --out")
    if out.suffix.lower() != ".gif":
        raise RptError(f"--out must end in .gif, got '{out}'")
    if not out.parent.exists():
        raise RptError(f"output folder {out.parent} does not exist; create it or choose another --out")
    if not out.parent.is_dir():
        raise RptError(f"output folder {out.parent} is not a folder; choose another --out")


def _write_gif(frames: list[np.ndarray], out: Path) -> None:
    """The GIF written whole (a temporary file renamed)."""
    tmp = out.with_name(out.name + ".tmp")
    try:
        save_gif(frames, str(tmp), fps=15)
        tmp.replace(out)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise RptError(f"cannot write {out}: {exc.strerror}") from None


def render_episode(cfg: RenderConfig) -> str:
    """Play and draw one episode; returns its summary line."""
    factory = scenario_factory(cfg.scenario)
    if factory is not None:
        raise RptError(f"scenario {cfg.scenario} (--env {factory}) draws no frames; it cannot be rendered")
    try:
        get_preset(cfg.scenario)
    except ScenarioError as exc:
        raise RptError(str(exc)) from None
    if cfg.policy not in SCRIPTED_POLICIES:
        raise RptError(f"unknown policy '{cfg.policy}'; choices: {', '.join(SCRIPTED_POLICIES)}")
    out = cfg.out if cfg.out is not None else gif_name(cfg.scenario)
    _check_gif_path(out, cfg.force)
    env = parallel_env(cfg.scenario, render_mode="rgb_array")
    policies = {}
    for agent in env.possible_agents:
        role = "observer" if agent.startswith("observer") else "drone"
        idx = int(agent.rsplit("_", 1)[1])
        policies[agent] = make_scripted(
            cfg.policy,
            role,
            env.config,
            env.action_space(agent),
            seed=scripted_slot_seed(cfg.seed, role, idx),
            slot_index=idx,
        )
    obs, _ = env.reset(seed=cfg.seed)
    frames = [env.render()]
    team_return = 0.0
    captures = 0
    reason = ""
    cycles = 0
    while env.agents and cycles < cfg.max_frames:
        actions = {a: policies[a].act(obs[a][None])[0] for a in env.agents}
        obs, rew, _, _, infos = env.step(actions)
        cycles += 1
        team_return += sum(rew.values())
        captures += infos[env.possible_agents[-1]]["team_captures"]
        reason = infos[env.possible_agents[-1]]["end_reason"]
        if cycles % cfg.every == 0 or not env.agents:
            frames.append(env.render())
    _write_gif([np.asarray(f) for f in frames if f is not None], out)
    ended = reason or f"stopped at --max-frames {cfg.max_frames}"
    return (
        f"{cfg.scenario} policy={cfg.policy} seed={cfg.seed}: team_return={team_return:.1f} "
        f"captures={captures} cycles={cycles} end={ended} frames={len(frames)} -> {out}"
    )


# ------------------------------------------------------------------------------------------ a trained team


@dataclass(frozen=True)
class RunRenderConfig:
    """What ``rpt render RUN`` plays: the run's target policies in self-play, or with a partner's policy in one
    slot (the ZSC pairing), on one episode seed, as ``rpt eval``/``rpt zsc`` would play that episode."""

    run: Path
    out: Path | None = None
    """GIF path (default: ``<scenario>.gif`` or ``<factory>.gif``, the game the run was trained on)."""
    checkpoint: str | None = None
    partner_run: Path | None = None
    swap: str | None = None
    """The slot the partner plays; default: the slot ``rpt zsc --seed SEED`` swaps in its first episode."""
    seed: int = 0
    deterministic: bool = False
    partner_deterministic: bool | None = None
    max_frames: int = 600
    every: int = 2
    force: bool = False
    allow_changed_env: bool = False
    """Play a run (and partner) whose --env factory changed since training."""


def _legend(frame: np.ndarray, lines: list[str]) -> np.ndarray:
    """The frame with a strip of text lines below it (agents, their policies, the swapped slot)."""
    from PIL import Image, ImageDraw

    img = Image.fromarray(np.asarray(frame, np.uint8))
    strip = 12 * len(lines) + 6
    out = Image.new("RGB", (img.width, img.height + strip), (15, 15, 15))
    out.paste(img, (0, 0))
    draw = ImageDraw.Draw(out)
    for i, line in enumerate(lines):
        draw.text(
            (4, img.height + 3 + 12 * i), line, fill=(240, 240, 240) if "<- partner" not in line else (250, 200, 60)
        )
    return np.asarray(out)


def _frame_of(loop: Any) -> np.ndarray | None:
    env = loop.env
    if isinstance(env, HeMACVecEnv):
        return render_frame(env.config, env.core.snapshot(0))
    copy = env.envs[0]
    # PettingZoo's base classes define render() as raising NotImplementedError: an env (under any wrappers, which
    # all pass render on) that keeps theirs has no frames. Asked of the class, not by catching the error, so a
    # NotImplementedError from inside an env's own render() is not mistaken for "no frames".
    if type(getattr(copy, "unwrapped", copy)).render in (ParallelEnv.render, AECEnv.render):
        return None
    frame = copy.render()
    return None if frame is None else np.asarray(frame)


def render_run(cfg: RunRenderConfig) -> str:
    """Play and draw one episode of a trained run (and partner); returns the episode's summary line, the same
    numbers ``rpt eval`` (or ``rpt zsc``) give for episode seed ``cfg.seed`` as their first episode."""
    out = cfg.out if cfg.out is not None else run_gif_name(cfg.run)
    _check_gif_path(out, cfg.force)
    from rpt_cli.evaluate import check_partner, evaluation_loop, load_team, zsc_swaps
    from rpt_cli.rollout import EpisodePlan

    if cfg.swap is not None and cfg.partner_run is None:
        raise RptError("--swap names the slot a partner plays; give the partner with --partner-run")
    team = load_team(cfg.run, cfg.checkpoint, allow_changed_env=cfg.allow_changed_env)
    partner = None
    choice = np.zeros((1, len(team.slots)), np.int64)
    swapped = ""
    if cfg.partner_run is not None:
        partner = load_team(cfg.partner_run, allow_changed_env=cfg.allow_changed_env)
        check_partner(team, partner)
        if cfg.swap is None:
            k = int(zsc_swaps(cfg.seed, 1, list(range(len(team.slots))))[0])
        elif cfg.swap in team.slots:
            k = team.slots.index(cfg.swap)
        else:
            raise RptError(f"unknown --swap slot '{cfg.swap}'; {did_you_mean(cfg.swap, team.slots)}"
                           f"slots: {', '.join(team.slots)}")  # fmt: skip
        choice[0, k] = 1
        swapped = team.slots[k]
    plan = EpisodePlan(np.array([cfg.seed]), choice)
    loop = evaluation_loop(team, plan, cfg.seed, cfg.deterministic, partner, cfg.partner_deterministic, num_envs=1,
                           render_mode="rgb_array")  # fmt: skip
    legend = []
    for k, slot in enumerate(team.slots):
        m = (partner if swapped == slot and partner is not None else team).target(k)
        who = f"{partner.label} partner" if swapped == slot and partner is not None else team.label
        legend.append(f"{slot}: {m.name} ({who}){'  <- partner' if swapped == slot else ''}")
    frames: list[np.ndarray] = []
    cycles = 0
    records: list[Any] = []
    while not loop.finished and cycles < cfg.max_frames:
        if cycles % cfg.every == 0:
            frame = _frame_of(loop)
            if frame is None:
                raise RptError(f"{team.env.describe()} gives no rgb_array frames; it cannot be rendered")
            frames.append(_legend(frame, legend))
        records += loop.step()
        cycles += 1
    _write_gif(frames, out)
    pairing = f" with {partner.label} ({cfg.partner_run}) in {swapped}" if partner is not None else ""
    if not records:
        return (f"{team.label} ({cfg.run}){pairing} seed={cfg.seed}: stopped at --max-frames {cfg.max_frames} "
                f"frames={len(frames)} -> {out}")  # fmt: skip
    rec = records[0]
    caps = f" captures={rec.captures}" if team.env.is_hemac else ""
    return (
        f"{team.label} ({cfg.run}){pairing} seed={cfg.seed}: team_return={rec.team_return:.1f}{caps} "
        f"length={rec.length} end={rec.end_reason} frames={len(frames)} -> {out}"
    )
