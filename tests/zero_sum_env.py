"""A tiny mixed-motive PettingZoo ParallelEnv for the tests: two heroes against a villain, zero-sum.

Each of 4 steps, a hero that plays action 1 earns +1, and the villain loses what the heroes earn together; the
villain's own action changes nothing. So over an episode ``hero_0 + hero_1 = -villain_0``: the team return of
every agent is 0 whatever they do, the heroes' return is the number of 1s they played, and the villain's is its
negative. Observations are the step count and a seeded noise draw.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

LENGTH = 4


class ZeroSumEnv(ParallelEnv):  # type: ignore[misc]
    metadata: ClassVar[dict[str, Any]] = {"name": "zero_sum_v0"}

    def __init__(self) -> None:
        self.possible_agents = ["hero_0", "hero_1", "villain_0"]
        self.agents: list[str] = []
        self._t = 0
        self._rng = np.random.default_rng()

    def observation_space(self, agent: str) -> spaces.Box:
        return spaces.Box(-10.0, 10.0, (2,), np.float32)

    def action_space(self, agent: str) -> spaces.Discrete:
        return spaces.Discrete(2)

    def _obs(self) -> np.ndarray:
        return np.array([self._t, self._rng.uniform(-1, 1)], np.float32)

    def reset(self, seed: int | None = None, options: Any = None) -> tuple[dict, dict]:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.agents = list(self.possible_agents)
        self._t = 0
        return {a: self._obs() for a in self.agents}, {a: {} for a in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        self._t += 1
        heroes = float(actions["hero_0"]) + float(actions["hero_1"])
        rew = {"hero_0": float(actions["hero_0"]), "hero_1": float(actions["hero_1"]), "villain_0": -heroes}
        done = self._t == LENGTH
        obs = {a: self._obs() for a in self.agents}
        term = {a: False for a in self.agents}
        trunc = {a: done for a in self.agents}
        infos: dict[str, dict] = {a: {} for a in self.agents}
        if done:
            self.agents = []
        return obs, rew, term, trunc, infos


def make() -> ZeroSumEnv:
    return ZeroSumEnv()
