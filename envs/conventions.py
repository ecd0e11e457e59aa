"""Two cooperative games where zero-shot coordination is known to fail: rpt's positive control.

In each game every optimal joint policy rests on an arbitrary convention (which lever, which token names which
state). Teams trained apart settle on conventions independently, so pairing players from different teams (ZSC,
cross-play) scores far below self-play. A ZSC study that cannot show that gap here cannot show it anywhere.

Both are PettingZoo ``ParallelEnv``s with flat ``Box`` observations and ``Discrete`` actions, and every episode is
a function of ``reset(seed=...)`` and the actions (``self.np_random`` is the only generator; a seedless reset
continues the seeded stream).

The lever game (``lever_game``, ``LeverGame``; Hu et al. 2020, "Other-Play for Zero-Shot Coordination", sec. 3)
=============================================================================================================

=================  ==================================================================================
agents             ``left_0``, ``right_0`` (roles ``left``, ``right``)
observation        ``Box(0, 1, (1,), float32)``, always ``[1.0]``: the players learn nothing from it
action             ``Discrete(10)``: the lever pulled
reward             both: ``LEVER_PAYOFFS[a]`` if both pull lever ``a``, else 0.0; levers 0-8 pay 1.0,
                   lever 9 (the last) pays 0.9
episode end        after one step, by termination
=================  ==================================================================================

Nine levers pay the best; nothing tells them apart, so which one a team pulls is its convention. The 0.9 lever
is the only one players can find without having met (Other-Play's answer).

The Lewis signalling game (``lewis_game``, ``LewisGame``; Lewis 1969, "Convention")
================================================================================

A sender sees a state and sends a token; a receiver sees the token and acts. Moves are simultaneous in a
Parallel env, so an episode is two steps:

==========  ======================================================  ===============================================
step        ``sender_0``                                            ``receiver_0``
==========  ======================================================  ===============================================
1           sees the state; its action is the token                 sees no token; its action is ignored
2           sees the state; its action is ignored                   sees the token; its action is the act
==========  ======================================================  ===============================================

=================  ==================================================================================
agents             ``sender_0``, ``receiver_0`` (roles ``sender``, ``receiver``)
observation        both ``Box(0, 1, (4,), float32)``: sender ``[one-hot state (3), phase]``, receiver
                   ``[one-hot token (3), phase]``; phase is 0.0 at step 1 and 1.0 at step 2
                   (the receiver's token part is all 0 at step 1); the final observation is step 2's
action             both ``Discrete(3)``: the token (sender, step 1), the act (receiver, step 2)
state              one of 3, uniform, drawn from ``self.np_random`` at reset
reward             both: 0.0 at step 1; at step 2, 1.0 if the act equals the state, else 0.0
episode end        after two steps, by termination
=================  ==================================================================================

Any of the 3! bijections from states to tokens (with the receiver's inverse) pays 1.0; which one is the team's
convention. A random receiver (or sender) earns 1/3.

Both declare ``metadata["return_bounds"] = (0.0, 1.0)``, the range of one player's episode return: rpt's
intervals are clipped to it, and a sample with no variance gets an exact bounded interval instead of none.

Version history: v0, first version.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

#: What both lever-game players are paid when they pull the same lever, by lever (Hu et al. 2020, fig. 1).
LEVER_PAYOFFS: tuple[float, ...] = (1.0,) * 9 + (0.9,)
N_LEVERS = len(LEVER_PAYOFFS)

#: States, tokens and acts of the Lewis game.
N_STATES = 3
#: Steps in a Lewis episode: the sender's token, then the receiver's act.
LEWIS_STEPS = 2


def lever_reward(left: int, right: int) -> float:
    """What each lever-game player is paid for the pair of levers pulled."""
    return LEVER_PAYOFFS[left] if left == right else 0.0


def lewis_reward(state: int, act: int) -> float:
    """What each Lewis-game player is paid when the receiver acts ``act`` on ``state``."""
    return 1.0 if act == state else 0.0


class _TwoPlayerGame(ParallelEnv):
    """What both games share: two fixed agents, cached spaces, the owned generator, and the episode's bookkeeping."""

    possible_agents: list[str]
    _observation_space: spaces.Box
    _action_space: spaces.Discrete

    def __init__(self) -> None:
        self.agents: list[str] = []
        self.np_random, _ = seeding.np_random(None)

    def observation_space(self, agent: str) -> spaces.Box:
        return self._observation_space

    def action_space(self, agent: str) -> spaces.Discrete:
        return self._action_space

    def _seed(self, seed: int | None) -> None:
        if seed is not None:
            self.np_random, _ = seeding.np_random(seed)
        self.agents = list(self.possible_agents)

    def _check(self, actions: dict[str, Any]) -> dict[str, int]:
        """The live agents' actions as ints; a missing or out-of-space action is refused."""
        if not self.agents:
            raise ValueError("step() called on a finished episode; call reset() first")
        out = {}
        for a in self.agents:
            if a not in actions:
                raise ValueError(f"no action for agent '{a}'; every live agent acts at every step")
            act = int(actions[a])
            if not self._action_space.contains(act):
                raise ValueError(f"action {actions[a]!r} of '{a}' is outside {self._action_space}")
            out[a] = act
        return out

    def _end(self, obs: dict[str, np.ndarray], reward: float, done: bool) -> tuple[dict, dict, dict, dict, dict]:
        agents = list(self.agents)
        rew = {a: reward for a in agents}
        term = {a: done for a in agents}
        trunc = {a: False for a in agents}
        infos: dict[str, dict[str, Any]] = {a: {} for a in agents}
        if done:
            self.agents = []
        return obs, rew, term, trunc, infos


class LeverGame(_TwoPlayerGame):
    """The lever game (Hu et al. 2020): see the module docstring."""

    metadata: ClassVar[dict[str, Any]] = {"name": "lever_game_v0", "render_modes": [], "return_bounds": (0.0, 1.0)}

    def __init__(self) -> None:
        super().__init__()
        self.possible_agents = ["left_0", "right_0"]
        self._observation_space = spaces.Box(0.0, 1.0, (1,), np.float32)
        self._action_space = spaces.Discrete(N_LEVERS)

    def _obs(self) -> dict[str, np.ndarray]:
        return {a: np.ones(1, np.float32) for a in self.possible_agents}

    def reset(self, seed: int | None = None, options: Any = None) -> tuple[dict, dict]:
        # Nothing is drawn: an episode is its two actions. The generator is still seeded, for the API's sake.
        self._seed(seed)
        return self._obs(), {a: {} for a in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        acts = self._check(actions)
        return self._end(self._obs(), lever_reward(acts["left_0"], acts["right_0"]), done=True)


class LewisGame(_TwoPlayerGame):
    """The Lewis signalling game in two simultaneous steps: see the module docstring."""

    metadata: ClassVar[dict[str, Any]] = {"name": "lewis_game_v0", "render_modes": [], "return_bounds": (0.0, 1.0)}

    def __init__(self) -> None:
        super().__init__()
        self.possible_agents = ["sender_0", "receiver_0"]
        self._observation_space = spaces.Box(0.0, 1.0, (N_STATES + 1,), np.float32)
        self._action_space = spaces.Discrete(N_STATES)
        self.state = 0
        self.token = -1
        """The sender's token, -1 until it is sent."""
        self._t = 0

    def _obs(self) -> dict[str, np.ndarray]:
        phase = 1.0 if self.token >= 0 else 0.0  # 1.0 once the token is sent: step 2, and the final observation
        sender = np.zeros(N_STATES + 1, np.float32)
        sender[self.state] = 1.0
        sender[N_STATES] = phase
        receiver = np.zeros(N_STATES + 1, np.float32)
        if self.token >= 0:
            receiver[self.token] = 1.0
        receiver[N_STATES] = phase
        return {"sender_0": sender, "receiver_0": receiver}

    def reset(self, seed: int | None = None, options: Any = None) -> tuple[dict, dict]:
        self._seed(seed)
        self.state = int(self.np_random.integers(N_STATES))
        self.token = -1
        self._t = 0
        return self._obs(), {a: {} for a in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        acts = self._check(actions)
        self._t += 1
        if self._t == 1:
            self.token = acts["sender_0"]  # the receiver's action is ignored
            return self._end(self._obs(), 0.0, done=False)
        # Step 2: the sender's action is ignored; the final observation is step 2's.
        return self._end(self._obs(), lewis_reward(self.state, acts["receiver_0"]), done=self._t >= LEWIS_STEPS)


def lever_game() -> LeverGame:
    """The lever game, as ``--env envs.conventions:lever_game`` or ``--scenario lever_game``."""
    return LeverGame()


def lewis_game() -> LewisGame:
    """The Lewis signalling game, as ``--env envs.conventions:lewis_game`` or ``--scenario lewis_game``."""
    return LewisGame()


#: The ``--scenario`` names these games answer to, and their ``--env`` factories.
SCENARIO_FACTORIES: dict[str, str] = {
    "lever_game": "envs.conventions:lever_game",
    "lewis_game": "envs.conventions:lewis_game",
}
