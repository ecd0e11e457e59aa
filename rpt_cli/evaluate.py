"""Evaluation of a run's target policies on fixed episode seeds (common random numbers).

Episode ``j`` of an evaluation with seed ``s`` is seeded ``s + j`` for every method and every scripted
baseline, so scores are paired episode by episode.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from envs.hemac.config import make_config
from envs.hemac.core import action_spaces
from envs.hemac.episodes import EpisodeStats, run_episodes
from envs.hemac.scripted import make_scripted
from rpt_cli.errors import RptError
from rpt_cli.learners import Learner


class LearnedActor:
    """A learner's policy as an actor: ``predict`` with the normaliser frozen, nothing recorded."""

    def __init__(self, learner: Learner, deterministic: bool) -> None:
        self.learner = learner
        self.deterministic = deterministic

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.asarray(self.learner.predict(obs, deterministic=self.deterministic))


def load_targets(run: Path, learners_dir: str = "learners") -> tuple[dict[str, Any], list[Any]]:
    """The run's team description and, per slot, its target policy (a Learner, or a scripted policy's name)."""
    team_file = run / "team.json"
    if not team_file.is_file():
        raise RptError(f"{run} is not a run folder (no team.json); make one with: rpt train --out {run}")
    team = json.loads(team_file.read_text())
    folder = run / learners_dir
    if not folder.is_dir():
        raise RptError(f"{run} has no {learners_dir}/ (unfinished run?); finish or rerun rpt train --out {run}")
    cache: dict[str, Any] = {}
    targets = []
    for name in team["targets"]:
        if name not in cache:
            scripted = folder / f"{name}.json"
            cache[name] = json.loads(scripted.read_text())["scripted"] if scripted.is_file() else (
                Learner.load(folder / f"{name}.zip")
            )  # fmt: skip
        targets.append(cache[name])
    return team, targets


def evaluate_run(
    run: Path, episodes: int = 200, seed: int = 0, deterministic: bool = True, learners_dir: str = "learners"
) -> EpisodeStats:
    """Self-play of the run's target policies over episodes seeded seed, seed + 1, ..."""
    _, targets = load_targets(run, learners_dir)
    train = tomllib.loads((run / "config.toml").read_text())
    scenario = make_config(train["train"]["scenario"], **train.get("scenario", {}))
    actors: list[Any] = []
    for k, (slot, target) in enumerate(zip(scenario.agents, targets, strict=False)):
        if isinstance(target, str):
            role, index = slot.rsplit("_", 1)
            space = action_spaces(scenario)[0 if role == "observer" else 1]
            actors.append(make_scripted(target, role, scenario, space, seed=seed + 7919 * k, slot_index=int(index)))
        else:
            actors.append(LearnedActor(target, deterministic))
    n_obs = scenario.n_observers
    if len(targets) != scenario.n_agents:
        raise RptError(f"{run} has {len(targets)} slots; scenario {scenario.name} has {scenario.n_agents}")
    return run_episodes(scenario, actors[:n_obs], actors[n_obs:], episodes, seed=seed)
