"""The HeMAC-only episode runner that evaluation used before it played through the rollout loop, kept in the
tests as an oracle: ``tests/test_evaluate.py`` checks the loop against it episode for episode, and the env's
reference-figure checks (``tests/test_fidelity.py``) use it as a lean scripted-policy runner on the batched core
(no auto-reset, one actor per (slot, choice), episode ``j`` on seed ``episode_seeds[j]``)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple, Protocol

import numpy as np
import numpy.typing as npt

from envs.hemac.config import ScenarioConfig, make_config
from envs.hemac.core import HeMACCore
from envs.hemac.scripted import ScriptedPolicy, scripted_slot


class Actor(Protocol):
    def act(self, obs: np.ndarray) -> np.ndarray: ...


class EpisodeStats(NamedTuple):
    """Per-episode results, indexed by episode number; ``end_reason`` is the core's bit mask
    (``envs.hemac.core.end_reason_name``), ``slot_returns`` (episodes, n_agents) in agent order."""

    team_return: np.ndarray
    length: np.ndarray
    captures: np.ndarray
    end_reason: np.ndarray
    slot_returns: np.ndarray


def scripted_team(
    cfg: ScenarioConfig, observer_policy: str, drone_policy: str, seed: int = 0
) -> tuple[list[ScriptedPolicy], list[ScriptedPolicy]]:
    """One scripted policy per slot (its own generator per slot)."""
    obs = [scripted_slot(cfg, observer_policy, "observer", k, seed) for k in range(cfg.n_observers)]
    drn = [scripted_slot(cfg, drone_policy, "drone", k, seed) for k in range(cfg.n_drones)]
    return obs, drn


def run_scripted_episodes(
    scenario: str | ScenarioConfig,
    policy: str | tuple[str, str],
    episodes: int,
    seed: int = 0,
    num_envs: int = 64,
) -> EpisodeStats:
    """Play ``episodes`` episodes with a scripted policy (one name, or (observer, drone) names)."""
    cfg = make_config(scenario) if isinstance(scenario, str) else scenario
    obs_name, drn_name = (policy, policy) if isinstance(policy, str) else policy
    observers, drones = scripted_team(cfg, obs_name, drn_name, seed=seed)
    return run_episodes(cfg, observers, drones, episodes, seed=seed, num_envs=num_envs)


def run_episodes(
    cfg: ScenarioConfig,
    observers: Sequence[Actor],
    drones: Sequence[Actor],
    episodes: int,
    seed: int = 0,
    num_envs: int = 64,
) -> EpisodeStats:
    """Play ``episodes`` episodes, one actor per slot (scripted or learned), episode ``j`` seeded ``seed + j``."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    slot_actors = [[a] for a in [*observers, *drones]]
    return run_team_episodes(cfg, slot_actors, None, [seed + j for j in range(episodes)], num_envs=num_envs)


def run_team_episodes(
    cfg: ScenarioConfig,
    slot_actors: Sequence[Sequence[Actor]],
    choice: npt.ArrayLike | None,
    episode_seeds: Sequence[int],
    num_envs: int = 64,
) -> EpisodeStats:
    """Play one episode per entry of ``episode_seeds``, where slot ``k`` of episode ``j`` is played by
    ``slot_actors[k][choice[j, k]]`` (``choice`` None: the first actor of every slot).

    Slots are in agent order (observers, then drones). Each step, every actor acts once on the rows of the copies
    that use it, so a team mixing policies from several runs (zero-shot and cross-play evaluation) is stepped in one
    batched core.
    """
    episodes = len(episode_seeds)
    if episodes < 1:
        raise ValueError("at least one episode is needed")
    n_agents = cfg.n_agents
    if len(slot_actors) != n_agents:
        raise ValueError(f"{len(slot_actors)} slots of actors for {n_agents} agents")
    pick = np.zeros((episodes, n_agents), np.int64) if choice is None else np.asarray(choice, np.int64)
    if pick.shape != (episodes, n_agents):
        raise ValueError(f"choice must have shape {(episodes, n_agents)}, got {pick.shape}")
    for k, actors in enumerate(slot_actors):
        if pick[:, k].min() < 0 or pick[:, k].max() >= len(actors):
            raise ValueError(f"choice for slot {k} indexes outside its {len(actors)} actors")
    n = min(num_envs, episodes)
    core = HeMACCore(cfg, n)
    no = cfg.n_observers
    episode_of = np.arange(n)
    current = pick[:n].copy()
    oo, od = core.reset(seeds=[int(episode_seeds[j]) for j in range(n)])
    next_episode = n
    ret = np.zeros(episodes)
    slot_ret = np.zeros((episodes, n_agents))
    length = np.zeros(episodes, np.int64)
    caps = np.zeros(episodes, np.int64)
    reason = np.zeros(episodes, np.int64)
    running = np.zeros((n, n_agents))
    running_caps = np.zeros(n, np.int64)
    active = np.ones(n, bool)
    oa = np.zeros((n, no), np.int64)
    da: np.ndarray = np.zeros((n, cfg.n_drones), np.int64)
    if not cfg.drone_discrete_actions:
        da = np.zeros((n, cfg.n_drones, 3))
    while active.any():
        for k, actors in enumerate(slot_actors):
            obs, act = (oo[:, k], oa[:, k]) if k < no else (od[:, k - no], da[:, k - no])
            if len(actors) == 1:
                act[:] = actors[0].act(obs)
                continue
            for c, actor in enumerate(actors):
                rows = np.flatnonzero(current[:, k] == c)
                if len(rows):
                    act[rows] = actor.act(obs[rows])
        res = core.step(oa, da, auto_reset=False)
        running += np.where(active[:, None], res.rewards, 0.0)
        running_caps += np.where(active, res.captures.sum(axis=1), 0)
        ended = active & (res.terminated | res.truncated)
        if ended.any():
            for i in np.flatnonzero(ended):
                j = episode_of[i]
                slot_ret[j] = running[i]
                ret[j], length[j], caps[j], reason[j] = (
                    running[i].sum(), res.episode_length[i], running_caps[i], res.end_reason[i]
                )  # fmt: skip
            running[ended] = 0.0
            running_caps[ended] = 0
            seeds: list[int | None] = [None] * n
            restart = np.zeros(n, bool)
            for i in np.flatnonzero(ended):
                if next_episode < episodes:
                    episode_of[i] = next_episode
                    current[i] = pick[next_episode]
                    seeds[i] = int(episode_seeds[next_episode])
                    restart[i] = True
                    next_episode += 1
                else:
                    active[i] = False
            if restart.any():
                oo, od = core.reset(seeds=seeds, mask=restart)
        else:
            oo, od = res.observer_obs, res.drone_obs
    return EpisodeStats(ret, length, caps, reason, slot_ret)
