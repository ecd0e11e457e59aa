"""Run whole episodes of scripted policies on the batched core, with one seed per episode.

Episode ``j`` of a run with base seed ``s`` is seeded ``s + j`` whatever the number of copies, so two runs with
the same seed meet exactly the same episodes (common random numbers).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple, Protocol

import numpy as np

from envs.hemac.config import ScenarioConfig, make_config
from envs.hemac.core import HeMACCore, action_spaces
from envs.hemac.scripted import ScriptedPolicy, make_scripted


class Actor(Protocol):
    """Anything that maps (k, obs_dim) observation rows of one slot to k actions."""

    def act(self, obs: np.ndarray) -> np.ndarray: ...


class EpisodeStats(NamedTuple):
    """Per-episode results, indexed by episode number."""

    team_return: np.ndarray
    """Sum over agents and cycles of the rewards."""
    length: np.ndarray
    """Cycles in the episode."""
    captures: np.ndarray
    """Targets captured in the episode."""
    end_reason: np.ndarray
    """End-reason bit mask (see envs.hemac.core.end_reason_name)."""


def scripted_team(
    cfg: ScenarioConfig, observer_policy: str, drone_policy: str, seed: int = 0
) -> tuple[list[ScriptedPolicy], list[ScriptedPolicy]]:
    """One scripted policy per slot (its own generator per slot)."""
    core_obs, core_drn = action_spaces(cfg)
    obs = [make_scripted(observer_policy, "observer", cfg, core_obs, seed=seed + 7919 * k, slot_index=k)
           for k in range(cfg.n_observers)]  # fmt: skip
    drn = [make_scripted(drone_policy, "drone", cfg, core_drn, seed=seed + 104729 * (k + 1), slot_index=k)
           for k in range(cfg.n_drones)]  # fmt: skip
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
    n = min(num_envs, episodes)
    core = HeMACCore(cfg, n)
    episode_of = np.arange(n)
    oo, od = core.reset(seeds=[seed + j for j in range(n)])
    next_episode = n
    ret = np.zeros(episodes)
    length = np.zeros(episodes, np.int64)
    caps = np.zeros(episodes, np.int64)
    reason = np.zeros(episodes, np.int64)
    running_ret = np.zeros(n)
    running_caps = np.zeros(n, np.int64)
    active = np.ones(n, bool)
    oa = np.zeros((n, cfg.n_observers), np.int64)
    da: np.ndarray = np.zeros((n, cfg.n_drones), np.int64)
    if not cfg.drone_discrete_actions:
        da = np.zeros((n, cfg.n_drones, 3))
    while active.any():
        for k, pol in enumerate(observers):
            oa[:, k] = pol.act(oo[:, k])
        for k, pol in enumerate(drones):
            da[:, k] = pol.act(od[:, k])
        res = core.step(oa, da, auto_reset=False)
        running_ret += np.where(active, res.rewards.sum(axis=1), 0.0)
        running_caps += np.where(active, res.captures.sum(axis=1), 0)
        ended = active & (res.terminated | res.truncated)
        if ended.any():
            for i in np.flatnonzero(ended):
                j = episode_of[i]
                ret[j], length[j], caps[j], reason[j] = (
                    running_ret[i], res.episode_length[i], running_caps[i], res.end_reason[i]
                )  # fmt: skip
            running_ret[ended] = 0.0
            running_caps[ended] = 0
            seeds: list[int | None] = [None] * n
            restart = np.zeros(n, bool)
            for i in np.flatnonzero(ended):
                if next_episode < episodes:
                    episode_of[i] = next_episode
                    seeds[i] = seed + next_episode
                    restart[i] = True
                    next_episode += 1
                else:
                    active[i] = False
            if restart.any():
                oo, od = core.reset(seeds=seeds, mask=restart)
        else:
            oo, od = res.observer_obs, res.drone_obs
    return EpisodeStats(ret, length, caps, reason)
