"""A tiny heterogeneous PettingZoo ParallelEnv for the tests: a convention game.

Each step the ``speaker_0`` sees a target out of three (one-hot) and sends one of three messages; the next step
the ``listener_0`` sees that message (one-hot, plus a bias input) and guesses one of four answers (the targets and
a "pass"). A right guess pays both agents +1, a wrong one -1, a pass 0. Which message means which target is an
arbitrary convention: teams trained apart need not share it. Episodes last 8 steps; ``reset(seed)`` fixes the
targets, so an episode is a function of its seed and the actions.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

LENGTH = 8


class ConventionEnv(ParallelEnv):  # type: ignore[misc]
    metadata: ClassVar[dict[str, Any]] = {"name": "convention_v0"}

    def __init__(self) -> None:
        self.possible_agents = ["speaker_0", "listener_0"]
        self.agents: list[str] = []
        self._rng = np.random.default_rng()
        self._t = 0
        self._target = 0
        self._message = -1

    def observation_space(self, agent: str) -> spaces.Box:
        return spaces.Box(0.0, 1.0, (3,) if agent == "speaker_0" else (4,), np.float32)

    def action_space(self, agent: str) -> spaces.Discrete:
        return spaces.Discrete(3 if agent == "speaker_0" else 4)

    def _obs(self) -> dict[str, np.ndarray]:
        speaker = np.zeros(3, np.float32)
        speaker[self._target] = 1.0
        listener = np.zeros(4, np.float32)
        listener[3] = 1.0
        if self._message >= 0:
            listener[self._message] = 1.0
        return {"speaker_0": speaker, "listener_0": listener}

    def reset(self, seed: int | None = None, options: Any = None) -> tuple[dict, dict]:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.agents = list(self.possible_agents)
        self._t = 0
        self._message = -1
        self._target = int(self._rng.integers(3))
        return self._obs(), {a: {} for a in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        guess = int(actions["listener_0"])
        reward = 0.0
        if self._message >= 0 and guess < 3:
            reward = 1.0 if guess == self._previous else -1.0
        self._previous = self._target
        self._message = int(actions["speaker_0"])
        self._target = int(self._rng.integers(3))
        self._t += 1
        obs = self._obs()
        done = self._t >= LENGTH
        rew = {a: reward for a in self.agents}
        term = {a: False for a in self.agents}
        trunc = {a: done for a in self.agents}
        infos: dict[str, dict] = {a: {} for a in self.agents}
        if done:
            self.agents = []
        return obs, rew, term, trunc, infos


def make() -> ConventionEnv:
    return ConventionEnv()
