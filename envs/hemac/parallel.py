"""HeMAC Simple Fleet as a PettingZoo Parallel environment (``hemac_simple_fleet_v0``).

Agents (cycle order): ``observer_0 .. observer_{No-1}``, then ``drone_0 .. drone_{Nd-1}``. One ``step`` is one
cycle: every observer acts, then every drone, and every target moves once after each agent's turn.

Observers — observation Box(±10000, (11,)): [+1000 if a target is in view else −1000, the target's x, y (0, 0
when unseen), heading, x, y, 0 × 5]; action Discrete(5): 0 turn right 18°, 1 turn left 18°, 2-4 straight.

Drones — observation Box(±10000, (9 + 2 Nd,)): [broadcast − own x, y (clipped ±50), charge / max_charge,
base − own x, y (clipped ±50), distance to the search-area edge or an obstacle in the E, N, W, S half-planes
(capped at 50), then every drone − own x, y in agent order (self = 0, 0)]; action Discrete(5): 0 brake and
recharge, 1 NE, 2 SE, 3 NW, 4 SW — or, with ``drone_discrete_actions=False``, Box(±max_speed, (3,)) read as
[desired vx, desired vy, recharge if > 0].

Rewards per cycle: each agent's individual term (−20 leaving the map; drones −10 leaving the search area, −20 per
obstacle hit) plus the team term, +10 per capture, paid to every agent. Any violation terminates the episode for
every agent; truncation at ``max_cycles`` (600). ``infos[agent]``: ``captures`` (this cycle; drones),
``charge`` (drones), ``team_captures``, ``end_reason`` ('' while running) and ``episode_length`` (at the end).

Arguments: ``scenario`` (preset name or :class:`ScenarioConfig`), ``render_mode`` (None or "rgb_array"), and
any scenario field as a keyword override (e.g. ``drone_discrete_actions=False``).

Seeding: ``reset(seed=s)`` makes the episode fully reproducible; a seedless reset continues the stream.

Version history: v0 — first release (rules of the HeMAC reference, with the decisions of envs/hemac/SPEC.md section 13).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils import parallel_to_aec

from envs.hemac.config import ScenarioConfig, make_config
from envs.hemac.core import HeMACCore, end_reason_name

AgentID = str


class HeMACParallelEnv(ParallelEnv[AgentID, np.ndarray, Any]):
    """One copy of the batched core behind PettingZoo's Parallel API."""

    metadata = {  # noqa: RUF012 - PettingZoo reads a class attribute dict
        "name": "hemac_simple_fleet_v0",
        "render_modes": ["rgb_array"],
        "render_fps": 15,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        scenario: str | ScenarioConfig = "simple_fleet_2q2o",
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.config = make_config(scenario, **overrides)
        self.render_mode = render_mode
        self.core = HeMACCore(self.config, num_envs=1)
        self.possible_agents = list(self.config.agents)
        self.agents: list[AgentID] = []
        no = self.config.n_observers
        self._observers = self.possible_agents[:no]
        self._drones = self.possible_agents[no:]
        self._obs_spaces: dict[AgentID, spaces.Space[Any]] = {}
        self._act_spaces: dict[AgentID, spaces.Space[Any]] = {}
        for a in self._observers:
            self._obs_spaces[a] = self.core.observer_observation_space
            self._act_spaces[a] = self.core.observer_action_space
        for a in self._drones:
            self._obs_spaces[a] = self.core.drone_observation_space
            self._act_spaces[a] = self.core.drone_action_space
        self._oa = np.zeros((1, no), np.int64)
        discrete = self.config.drone_discrete_actions
        self._da = np.zeros((1, len(self._drones)), np.int64) if discrete else np.zeros((1, len(self._drones), 3))
        self._discrete = discrete
        n_state = no * self.core.observer_observation_space.shape[0] + len(self._drones) * self.config.drone_obs_dim
        self.state_space = spaces.Box(-10000.0, 10000.0, (n_state,), np.float32)

    def observation_space(self, agent: AgentID) -> spaces.Space[Any]:
        return self._obs_spaces[agent]

    def action_space(self, agent: AgentID) -> spaces.Space[Any]:
        return self._act_spaces[agent]

    def _obs_dict(self, oo: np.ndarray, od: np.ndarray) -> dict[AgentID, np.ndarray]:
        out = {a: oo[0, k].copy() for k, a in enumerate(self._observers)}
        out.update({a: od[0, k].copy() for k, a in enumerate(self._drones)})
        return out

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[AgentID, np.ndarray], dict[AgentID, dict[str, Any]]]:
        oo, od = self.core.reset(seeds=None if seed is None else [seed])
        self.agents = list(self.possible_agents)
        charge = self.core.drone_charge[0]
        infos: dict[AgentID, dict[str, Any]] = {a: {} for a in self._observers}
        for k, a in enumerate(self._drones):
            infos[a] = {"charge": float(charge[k])}
        return self._obs_dict(oo, od), infos

    def _check_action(self, agent: AgentID, action: Any) -> None:
        space = self._act_spaces[agent]
        if isinstance(space, spaces.Box):
            try:
                raw = np.asarray(action)
            except ValueError:
                raw = None  # ragged nesting
            if raw is None or raw.dtype.kind not in "iuf" or raw.shape != space.shape:
                raise ValueError(f"action {action!r} for {agent} is outside its action space {space}")
            with np.errstate(over="ignore"):
                ok = bool(np.all(np.isfinite(raw))) and space.contains(raw.astype(space.dtype))
        else:
            ok = space.contains(action)
        if not ok:
            raise ValueError(f"action {action!r} for {agent} is outside its action space {space}")

    def step(self, actions: dict[AgentID, Any]) -> tuple[
        dict[AgentID, np.ndarray],
        dict[AgentID, float],
        dict[AgentID, bool],
        dict[AgentID, bool],
        dict[AgentID, dict[str, Any]],
    ]:  # fmt: skip
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"step() is missing actions for {missing}")
        for k, a in enumerate(self._observers):
            act = actions[a]
            self._check_action(a, act)
            self._oa[0, k] = int(act)
        for k, a in enumerate(self._drones):
            act = actions[a]
            self._check_action(a, act)
            if self._discrete:
                self._da[0, k] = int(act)
            else:
                self._da[0, k] = np.asarray(act, dtype=np.float64)
        res = self.core.step(self._oa, self._da, auto_reset=False)
        obs = self._obs_dict(res.observer_obs, res.drone_obs)
        rew = {a: float(res.rewards[0, k]) for k, a in enumerate(self.possible_agents)}
        term = bool(res.terminated[0])
        trunc = bool(res.truncated[0])
        reason = end_reason_name(int(res.end_reason[0]))
        team = int(res.captures[0].sum())
        infos: dict[AgentID, dict[str, Any]] = {}
        for a in self._observers:
            infos[a] = {"team_captures": team, "end_reason": reason}
        for k, a in enumerate(self._drones):
            infos[a] = {
                "captures": int(res.captures[0, k]),
                "charge": float(self.core.drone_charge[0, k]),
                "team_captures": team,
                "end_reason": reason,
            }
        if term or trunc:
            length = int(res.episode_length[0])
            for a in self.possible_agents:
                infos[a]["episode_length"] = length
        terminations = dict.fromkeys(self.possible_agents, term)
        truncations = dict.fromkeys(self.possible_agents, trunc)
        if term or trunc:
            self.agents = []
        return obs, rew, terminations, truncations, infos

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return None
        from envs.hemac.render import render_frame

        return render_frame(self.config, self.core.snapshot(0))

    def close(self) -> None:
        pass

    def state(self) -> np.ndarray:
        """A global state for centralised critics: every agent's observation, concatenated in agent order."""
        oo, od = self.core._obs_o, self.core._obs_d
        return np.concatenate([oo[0].ravel(), od[0].ravel()]).astype(np.float32)


def parallel_env(
    scenario: str | ScenarioConfig = "simple_fleet_2q2o", render_mode: str | None = None, **overrides: Any
) -> HeMACParallelEnv:
    """The Parallel environment (``hemac_simple_fleet_v0``)."""
    return HeMACParallelEnv(scenario, render_mode=render_mode, **overrides)


def env(scenario: str | ScenarioConfig = "simple_fleet_2q2o", render_mode: str | None = None, **overrides: Any) -> Any:
    """The AEC form, through PettingZoo's own converter."""
    return parallel_to_aec(parallel_env(scenario, render_mode=render_mode, **overrides))
