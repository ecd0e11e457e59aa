"""Scripted HeMAC policies: ``random``, ``brake-circle`` and ``greedy``.

Each policy acts for one role (observer or drone) on a batch of observation rows, with no per-row state, so the
same object can play any slot in any number of env copies. They are the reference points every results table
shows beside learned methods (brake-circle, which does nothing clever, scores about +108 in 2q2o over episode
seeds 0..199).

* ``random``: uniform actions from the role's action space (own seeded generator).
* ``brake-circle``: drones always action 0 (brake and request recharge), observers always action 1 (turn left),
  i.e. circle on the spot. Every episode runs its full length.
* ``greedy``: observers sweep the search area on orbits around its centroid (one radius per observer slot) and
  steer toward a target while they see it; drones fly toward the broadcast target, return to the base to charge
  when low, and keep away from the search area's edge.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from gymnasium import spaces

from envs.hemac.config import ScenarioConfig, polygon_centroid
from envs.hemac.core import action_spaces
from rpt_cli.errors import did_you_mean

SCRIPTED_POLICIES = ("random", "brake-circle", "greedy")

#: Unit direction (x, y) of drone actions 1..4 (NE, SE, NW, SW).
_DIAGONALS = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]], dtype=np.float64) / math.sqrt(2)


class ScriptedPolicy:
    """A scripted policy for one role. ``act(obs)`` maps (k, obs_dim) rows to k actions."""

    def __init__(
        self,
        name: str,
        role: str,
        action_space: spaces.Space,
        config: ScenarioConfig,
        seed: int = 0,
        slot_index: int = 0,
    ) -> None:
        if name not in SCRIPTED_POLICIES:
            hint = did_you_mean(name, SCRIPTED_POLICIES)
            raise ValueError(f"unknown scripted policy '{name}'; {hint}choices: {', '.join(SCRIPTED_POLICIES)}")
        if role not in ("observer", "drone"):
            raise ValueError(f"role must be 'observer' or 'drone', got {role!r}")
        self.name = name
        self.role = role
        self.action_space = action_space
        self.config = config
        self.slot_index = slot_index
        self.rng = np.random.default_rng(seed)
        self._discrete = isinstance(action_space, spaces.Discrete)
        self._centroid = np.array(polygon_centroid(config.search_area))
        poly = np.array(config.search_area)
        reach = np.hypot(*(poly - self._centroid).T).min()
        # Orbit radii: spread the observers between 35% and 75% of the centroid's distance to the nearest vertex.
        n = max(config.n_observers, 1)
        self._orbit = reach * (0.35 + 0.4 * (slot_index % n) / max(n - 1, 1))

    def act(self, obs: npt.NDArray[np.floating]) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        if obs.ndim == 1:
            obs = obs[None]
        k = obs.shape[0]
        if self.name == "random":
            return self._random(k)
        if self.name == "brake-circle":
            if self.role == "observer":
                return np.ones(k, np.int64)
            return self._from_choice(np.zeros(k, np.int64), obs, brake=np.ones(k, bool))
        if self.role == "observer":
            return self._greedy_observer(obs)
        return self._greedy_drone(obs)

    # ------------------------------------------------------------------ helpers
    def _random(self, k: int) -> np.ndarray:
        if self._discrete:
            return self.rng.integers(0, int(self.action_space.n), size=k)  # type: ignore[attr-defined]
        box = self.action_space
        assert isinstance(box, spaces.Box)
        return self.rng.uniform(box.low, box.high, size=(k, *box.shape)).astype(np.float32)

    def _from_choice(self, choice: np.ndarray, obs: np.ndarray, brake: np.ndarray) -> np.ndarray:
        """Discrete choice (0..4) -> the action for this space (continuous: desired velocity + recharge)."""
        if self._discrete:
            return choice.astype(np.int64)
        m = self.config.drone_max_speed
        out = np.zeros((choice.shape[0], 3), np.float32)
        move = choice > 0
        out[move, :2] = _DIAGONALS[choice[move] - 1] * m
        out[brake, 2] = 1.0
        return out

    def _greedy_observer(self, obs: np.ndarray) -> np.ndarray:
        sees = obs[:, 0] > 0
        head = obs[:, 3]
        pos = obs[:, 4:6]
        rel = pos - self._centroid
        radius = np.hypot(rel[:, 0], rel[:, 1]) + 1e-9
        radial = np.arctan2(rel[:, 1], rel[:, 0])
        # Counter-clockwise orbit: tangent heading, bent inward/outward in proportion to the radius error.
        err = np.clip((radius - self._orbit) / 60.0, -1.0, 1.0)
        desired = radial + math.pi / 2 + err * (math.pi / 3)
        toward_target = np.arctan2(obs[:, 2] - pos[:, 1], obs[:, 1] - pos[:, 0])
        desired = np.where(sees, toward_target, desired)
        diff = (desired - head + math.pi) % (2 * math.pi) - math.pi
        turn = self.config.observer_turn_rate / 2
        return np.where(diff > turn, 1, np.where(diff < -turn, 0, 2)).astype(np.int64)

    def _greedy_drone(self, obs: np.ndarray) -> np.ndarray:
        k = obs.shape[0]
        goal = obs[:, 0:2].copy()
        charge = obs[:, 2]
        base = obs[:, 3:5]
        dist = obs[:, 5:9]  # E, N, W, S clearance to the search-area edge / obstacles, capped at 50
        # The base entries are clipped at ±50, so |entry| < 50 on both axes means over the base rect itself.
        at_base = (np.abs(base[:, 0]) < 49.9) & (np.abs(base[:, 1]) < 49.9)
        low = charge < 0.4
        # Keep charging once started at the base, until nearly full.
        charging = at_base & (charge < 0.95) & (low | (charge < 0.6))
        goal = np.where(low[:, None], base, goal)
        # Push away from close edges: each close side adds a repulsion toward the open side.
        push = np.stack([dist[:, 2] - dist[:, 0], dist[:, 1] - dist[:, 3]], axis=1)
        close = dist.min(axis=1) < 30
        steer = np.where(close[:, None], goal / (np.hypot(*goal.T)[:, None] + 1e-9) + 2 * push / 50.0, goal)
        score = steer @ _DIAGONALS.T  # (k, 4)
        # Never pick a diagonal that heads into a side with little clearance.
        blocked = np.stack(
            [
                (dist[:, 0] < 20) | (dist[:, 1] < 20),  # NE
                (dist[:, 0] < 20) | (dist[:, 3] < 20),  # SE
                (dist[:, 2] < 20) | (dist[:, 1] < 20),  # NW
                (dist[:, 2] < 20) | (dist[:, 3] < 20),  # SW
            ],
            axis=1,
        )
        score = np.where(blocked, -np.inf, score)
        choice = np.argmax(score, axis=1) + 1
        near_goal = np.hypot(goal[:, 0], goal[:, 1]) < 12
        # An empty battery freezes the drone; action 0 still charges it if it stopped within reach of the base.
        brake = charging | (near_goal & ~low) | np.all(blocked, axis=1) | (charge <= 0)
        choice = np.where(brake, 0, choice)
        return self._from_choice(choice, obs, brake=brake & np.ones(k, bool))


def make_scripted(
    name: str,
    role: str,
    config: ScenarioConfig,
    action_space: spaces.Space,
    seed: int = 0,
    slot_index: int = 0,
) -> ScriptedPolicy:
    """A scripted policy by name for one role."""
    return ScriptedPolicy(name, role, action_space, config, seed=seed, slot_index=slot_index)


def scripted_slot(cfg: ScenarioConfig, name: str, role: str, index: int, seed: int = 0) -> ScriptedPolicy:
    """The scripted policy ``name`` for the ``index``-th slot of ``role``, with that slot's own generator (the
    seeding every scripted team uses, so scripted baselines play the same wherever they are built)."""
    core_obs, core_drn = action_spaces(cfg)
    space = core_obs if role == "observer" else core_drn
    return make_scripted(name, role, cfg, space, seed=scripted_slot_seed(seed, role, index), slot_index=index)


def scripted_slot_seed(seed: int, role: str, index: int) -> int:
    """The generator seed of the ``index``-th ``role`` slot of a scripted team seeded ``seed``: a child of
    ``SeedSequence(seed)`` named by role and index, so no two slots (or seeds) share a stream."""
    role_code = {"observer": 1, "drone": 2}[role]
    return int(np.random.SeedSequence(entropy=seed, spawn_key=(role_code, index)).generate_state(1, np.uint32)[0])
