"""``rpt render``: one episode of a scripted policy as a GIF, with a one-line summary."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from envs.hemac.config import ScenarioError, get_preset
from envs.hemac.parallel import parallel_env
from envs.hemac.render import save_gif
from envs.hemac.scripted import SCRIPTED_POLICIES, make_scripted, scripted_slot_seed
from rpt_cli.errors import RptError


@dataclass(frozen=True)
class RenderConfig:
    """What ``rpt render`` draws."""

    scenario: str = "simple_fleet_2q2o"
    """Scenario preset name."""
    policy: str = "brake-circle"
    """Scripted policy for every slot."""
    out: Path = Path("hemac.gif")
    """GIF path; refused if it exists unless force."""
    seed: int = 0
    """Episode seed."""
    max_frames: int = 600
    """Stop after this many cycles."""
    every: int = 2
    """Keep one frame in this many."""
    force: bool = False
    """Overwrite an existing file."""


def render_episode(cfg: RenderConfig) -> str:
    """Play and draw one episode; returns its summary line."""
    try:
        get_preset(cfg.scenario)
    except ScenarioError as exc:
        raise RptError(str(exc)) from None
    if cfg.policy not in SCRIPTED_POLICIES:
        raise RptError(f"unknown policy '{cfg.policy}'; choices: {', '.join(SCRIPTED_POLICIES)}")
    if cfg.out.exists() and not cfg.force:
        raise RptError(f"{cfg.out} already exists; pass --force to overwrite it or choose another --out")
    if cfg.out.suffix.lower() != ".gif":
        raise RptError(f"--out must end in .gif, got '{cfg.out}'")
    if not cfg.out.parent.exists():
        raise RptError(f"output folder {cfg.out.parent} does not exist")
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
    tmp = cfg.out.with_name(cfg.out.name + ".tmp")
    try:
        save_gif([np.asarray(f) for f in frames if f is not None], str(tmp), fps=15)
        tmp.replace(cfg.out)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise RptError(f"cannot write {cfg.out}: {exc.strerror}") from None
    ended = reason or f"stopped at --max-frames {cfg.max_frames}"
    return (
        f"{cfg.scenario} policy={cfg.policy} seed={cfg.seed}: team_return={team_return:.1f} "
        f"captures={captures} cycles={cycles} end={ended} frames={len(frames)} -> {cfg.out}"
    )


__all__ = ["RenderConfig", "render_episode"]
