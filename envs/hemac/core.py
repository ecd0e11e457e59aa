"""The batched core: N copies of one HeMAC scenario held in arrays and stepped together.

The rules themselves live in :mod:`envs.hemac._kernels` (compiled with numba); this module owns the arrays,
converts actions, and exposes a typed step result. The PettingZoo facade is this core with one copy.

Randomness: copy ``i`` owns a 64-bit generator. ``reset(seeds=...)`` seeds it; an auto-reset continues the same
stream, so copy ``i`` seeded with ``s`` plays exactly the episodes that ``parallel_env().reset(seed=s)``
followed by seedless resets plays.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from gymnasium import spaces

from envs.hemac import _kernels as K
from envs.hemac.config import (
    OBSERVER_OBS_DIM,
    ROAD_EDGES,
    ROAD_NODES,
    ScenarioConfig,
    make_config,
    polygon_centroid,
)

FloatArray = npt.NDArray[np.float64]
Float32Array = npt.NDArray[np.float32]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

#: Discrete drone action -> (desired vx, desired vy, recharge request) (SPEC.md section 6).
DRONE_ACTION_TABLE = np.array(
    [
        [0.0, 0.0, 1.0],  # 0: brake and request recharge
        [10.0, 10.0, 0.0],  # 1: north-east
        [10.0, -10.0, 0.0],  # 2: south-east
        [-10.0, 10.0, 0.0],  # 3: north-west
        [-10.0, -10.0, 0.0],  # 4: south-west
    ],
    dtype=np.float64,
)

END_REASONS: dict[int, str] = {
    K.END_DRONE_OUT_OF_MAP: "drone_out_of_map",
    K.END_DRONE_OUT_OF_SEARCH_AREA: "drone_out_of_search_area",
    K.END_DRONE_OBSTACLE: "drone_obstacle_collision",
    K.END_OBSERVER_OUT_OF_MAP: "observer_out_of_map",
    K.END_TIME_LIMIT: "time_limit",
}


def end_reason_name(mask: int) -> str:
    """'' while running; otherwise the reasons joined by '+', e.g. 'drone_out_of_search_area'."""
    return "+".join(name for bit, name in END_REASONS.items() if mask & bit)


class StepResult(NamedTuple):
    """What one batched step returns; the first axis is the copy."""

    observer_obs: Float32Array
    """(N, n_observers, 11) observations after the step (after the auto-reset for copies that ended)."""
    drone_obs: Float32Array
    """(N, n_drones, 9 + 2 n_drones)."""
    rewards: Float32Array
    """(N, n_agents) per-agent rewards of the cycle, agent order (observers then drones)."""
    terminated: BoolArray
    """(N,) the episode ended by a rule violation (every agent at once)."""
    truncated: BoolArray
    """(N,) the episode reached max_cycles."""
    captures: IntArray
    """(N, n_drones) targets captured by each drone this cycle."""
    end_reason: IntArray
    """(N,) bit mask of why the episode ended (0 while running); see :func:`end_reason_name`."""
    episode_length: IntArray
    """(N,) cycles in the episode that just ended (0 while running)."""
    final_observer_obs: Float32Array
    """(N, n_observers, 11) last observation of an episode that ended this step (valid where it ended)."""
    final_drone_obs: Float32Array
    """(N, n_drones, D) likewise for drones."""


def pack_params(cfg: ScenarioConfig) -> FloatArray:
    """The scenario's numbers in the kernels' parameter vector."""
    p = np.zeros(K.N_PARAMS, dtype=np.float64)
    cx, cy = polygon_centroid(cfg.search_area)
    values = {
        K.P_W: cfg.area_width,
        K.P_H: cfg.area_height,
        K.P_DT: cfg.time_factor,
        K.P_MAXC: cfg.max_cycles,
        K.P_OBS_SPEED: cfg.observer_speed,
        K.P_OBS_TURN: cfg.observer_turn_rate,
        K.P_OBS_HALF_FOV: cfg.observer_hfov / 2,
        K.P_OBS_RANGE: cfg.observer_sensing_range,
        K.P_OBS_HALF: cfg.observer_size / 2,
        K.P_T_SPEED: cfg.target_speed,
        K.P_T_HALF: cfg.target_size / 2,
        K.P_T_NOISE: cfg.target_heading_noise,
        K.P_D_THRUST: cfg.drone_max_thrust,
        K.P_D_MAXCHG: cfg.drone_max_charge,
        K.P_D_SIZE: cfg.drone_size,
        K.P_D_CAPT: cfg.drone_capture_radius,
        K.P_D_DRAG: cfg.drone_drag,
        K.P_D_WIND: cfg.drone_wind_std,
        K.P_D_LAG: cfg.drone_lag,
        K.P_CHG_DIST: cfg.charging_distance,
        K.P_CHG_RATE: cfg.charge_rate,
        K.P_CAPT_RECHG: cfg.capture_recharge,
        K.P_BASE_HALF: cfg.base_size / 2,
        K.P_R_CAPT: cfg.capture_reward,
        K.P_R_MAP: cfg.out_of_map_penalty,
        K.P_R_AREA: cfg.out_of_search_area_penalty,
        K.P_R_OBST: cfg.obstacle_penalty,
        K.P_CLIP: cfg.obs_clip,
        K.P_RCAP: cfg.drone_range_cap,
        K.P_COMM: cfg.observer_comm_range,
        K.P_MIN_OB: cfg.min_obstacles,
        K.P_MAX_OB: cfg.max_obstacles,
        K.P_OB_MIN_SIZE: cfg.obstacle_min_size,
        K.P_OB_MAX_SIZE: cfg.obstacle_max_size,
        K.P_CX: cx,
        K.P_CY: cy,
    }
    for k, v in values.items():
        p[k] = float(v)
    return p


def road_segments(cfg: ScenarioConfig) -> FloatArray:
    """Road segments (x0, y0, x1, y1) in the world frame. The graph's nodes are world coordinates, used as they
    are, with no y flip (SPEC.md section 2)."""
    if not cfg.roads:
        return np.zeros((0, 4), dtype=np.float64)
    segs = [(*ROAD_NODES[a], *ROAD_NODES[b]) for a, b in ROAD_EDGES]
    return np.array(segs, dtype=np.float64)


def observation_spaces(cfg: ScenarioConfig) -> tuple[spaces.Box, spaces.Box]:
    """(observer, drone) observation spaces (SPEC.md sections 5, 6)."""
    obs = spaces.Box(-10000.0, 10000.0, (OBSERVER_OBS_DIM,), np.float32)
    drn = spaces.Box(-10000.0, 10000.0, (cfg.drone_obs_dim,), np.float32)
    return obs, drn


def action_spaces(cfg: ScenarioConfig) -> tuple[spaces.Discrete, spaces.Discrete | spaces.Box]:
    """(observer, drone) action spaces. Observers are always Discrete(5) (SPEC.md section 5)."""
    drone: spaces.Discrete | spaces.Box
    if cfg.drone_discrete_actions:
        drone = spaces.Discrete(5)
    else:
        m = cfg.drone_max_speed
        drone = spaces.Box(-m, m, (3,), np.float32)
    return spaces.Discrete(5), drone


class HeMACCore:
    """N copies of a HeMAC scenario, stepped together with one compiled call per step."""

    def __init__(self, config: ScenarioConfig | str = "simple_fleet_2q2o", num_envs: int = 1) -> None:
        cfg = make_config(config) if isinstance(config, str) else config
        if not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        self.config = cfg
        self.num_envs = n = num_envs
        no, nd, nt = cfg.n_observers, cfg.n_drones, cfg.n_targets
        self.n_observers, self.n_drones, self.n_agents = no, nd, cfg.n_agents
        self.agents = cfg.agents
        self.observer_observation_space, self.drone_observation_space = observation_spaces(cfg)
        self.observer_action_space, self.drone_action_space = action_spaces(cfg)

        self._prm = pack_params(cfg)
        self._poly = np.array(cfg.search_area, dtype=np.float64)
        xs, ys = self._poly[:, 0], self._poly[:, 1]
        self._bbox = np.array([xs.min(), ys.min(), xs.max(), ys.max()], dtype=np.float64)
        self._roads = road_segments(cfg)
        mo = max(cfg.max_obstacles, 1)

        f8 = np.float64
        self.rng = np.zeros(n, dtype=np.uint64)
        self.base = np.zeros((n, 2), f8)
        self.obstacles = np.zeros((n, mo, 4), f8)
        self.n_obstacles = np.zeros(n, np.int64)
        self.observer_pos = np.zeros((n, no, 2), f8)
        self.observer_heading = np.zeros((n, no), f8)
        self.observer_estimate = np.zeros((n, no, 2), f8)
        self.observer_has_estimate = np.zeros((n, no), np.bool_)
        self.drone_pos = np.zeros((n, nd, 2), f8)
        self.drone_vel = np.zeros((n, nd, 2), f8)
        self.drone_acc = np.zeros((n, nd, 2), f8)
        self.drone_charge = np.zeros((n, nd), f8)
        self.drone_charging = np.zeros((n, nd), np.bool_)
        self.target_pos = np.zeros((n, nt, 2), f8)
        self.target_heading = np.zeros((n, nt), f8)
        self.comm = np.zeros((n, 2), f8)
        self.frame = np.zeros(n, np.int64)
        #: index of the target each observer sees now (-1: none), refreshed with every observation
        self.observer_sees = np.full((n, no), -1, np.int64)

        self._obs_o = np.zeros((n, no, OBSERVER_OBS_DIM), np.float32)
        self._obs_d = np.zeros((n, nd, cfg.drone_obs_dim), np.float32)
        self._final_o = np.zeros_like(self._obs_o)
        self._final_d = np.zeros_like(self._obs_d)
        self._rewards = np.zeros((n, cfg.n_agents), np.float64)
        self._captures = np.zeros((n, nd), np.int64)
        self._reasons = np.zeros(n, np.int64)
        self._lengths = np.zeros(n, np.int64)
        self._drone_act = np.zeros((n, nd, 3), np.float64)
        self._observer_act = np.zeros((n, no), np.int64)
        self._seeded = False

    # ------------------------------------------------------------------ helpers
    def _state(self) -> tuple[object, ...]:
        return (
            self.rng, self._prm, self._poly, self._bbox, self._roads, self.base, self.obstacles, self.n_obstacles,
            self.observer_pos, self.observer_heading, self.observer_estimate, self.observer_has_estimate,
            self.drone_pos, self.drone_vel, self.drone_acc, self.drone_charge, self.drone_charging,
            self.target_pos, self.target_heading, self.comm, self.frame,
        )  # fmt: skip

    # ------------------------------------------------------------------ API
    def reset(
        self,
        seeds: int | Sequence[int | None] | npt.NDArray[np.integer] | None = None,
        mask: npt.ArrayLike | None = None,
    ) -> tuple[Float32Array, Float32Array]:
        """Start new episodes in the copies selected by ``mask`` (all by default).

        ``seeds``: one int (copy i gets ``seed + i``), a sequence with one seed (or None) per copy, or None. A
        copy given no seed continues its own stream; a copy never seeded draws its seed from OS entropy.
        Returns (observer_obs, drone_obs) views of the current observations.
        """
        n = self.num_envs
        sel = np.ones(n, np.bool_) if mask is None else np.asarray(mask, dtype=np.bool_).reshape(n)
        seed_arr = np.zeros(n, np.uint64)
        use = np.zeros(n, np.bool_)
        if seeds is not None:
            if isinstance(seeds, int | np.integer):
                seeds = [int(seeds) + k for k in range(n)]
            seq = list(seeds)
            if len(seq) != n:
                raise ValueError(f"reset got {len(seq)} seeds for {n} copies")
            for k, s in enumerate(seq):
                if s is not None:
                    if int(s) < 0:
                        raise ValueError(f"seeds must be non-negative integers, got {s}")
                    seed_arr[k] = np.uint64(int(s) % (1 << 64))
                    use[k] = True
        if not self._seeded:
            # Copies that were never seeded get entropy from the OS (as gymnasium does for seed=None).
            entropy = np.random.SeedSequence().generate_state(n, dtype=np.uint64)
            fresh = ~use
            seed_arr[fresh] = entropy[fresh]
            use[fresh] = True
            # Copies outside the mask get their entropy now too, so none is ever left on the zero state.
            self.rng[~sel] = entropy[~sel]
            self._seeded = True
        # numba types jitted functions as Dispatcher, whose __call__ mypy sees as taking no arguments
        K.reset_many(  # type: ignore[call-arg]
            sel, seed_arr, use & sel, *self._state(), self._obs_o, self._obs_d, self.observer_sees
        )
        return self._obs_o, self._obs_d

    @staticmethod
    def _discrete(acts: np.ndarray, who: str) -> np.ndarray:
        """Integer actions in 0..4; floats only when they hold whole numbers; NaN, complex and others refused."""
        if acts.dtype.kind == "b" or acts.dtype.kind not in "iuf":
            raise ValueError(f"{who} actions must be integers in 0..4, got an array of {acts.dtype}")
        if acts.dtype.kind == "f":
            if not np.all(np.isfinite(acts)) or not np.all(np.equal(np.mod(acts, 1), 0)):
                raise ValueError(f"{who} actions must be integers in 0..4, got non-integral or non-finite values")
            acts = acts.astype(np.int64)
        if acts.size and (acts.min() < 0 or acts.max() > 4):
            raise ValueError(f"{who} actions must be in 0..4, got values in [{acts.min()}, {acts.max()}]")
        return acts

    def drone_actions_to_commands(self, drone_actions: npt.ArrayLike) -> FloatArray:
        """(N, n_drones) discrete or (N, n_drones, 3) continuous actions -> (vx, vy, recharge) commands."""
        acts = np.asarray(drone_actions)
        n, nd = self.num_envs, self.n_drones
        if self.config.drone_discrete_actions:
            return DRONE_ACTION_TABLE[self._discrete(acts.reshape(n, nd), "discrete drone")]
        if acts.dtype.kind not in "iuf":
            raise ValueError(f"continuous drone actions must be real numbers, got an array of {acts.dtype}")
        acts = acts.reshape(n, nd, 3).astype(np.float64)
        if not np.all(np.isfinite(acts)):
            raise ValueError("continuous drone actions must be finite")
        m = self.config.drone_max_speed
        # The batched core clips to the action box (learners' samples may exceed it); the facade refuses instead.
        return np.clip(acts, -m, m)

    def step(
        self, observer_actions: npt.ArrayLike, drone_actions: npt.ArrayLike, auto_reset: bool = True
    ) -> StepResult:
        """Advance every copy by one cycle.

        ``observer_actions``: (N, n_observers) integers in 0..4. ``drone_actions``: (N, n_drones) integers in
        0..4 (discrete) or (N, n_drones, 3) floats (continuous). Returned arrays are owned by the core and
        overwritten by the next call: copy what you keep.
        """
        n = self.num_envs
        oa = np.asarray(observer_actions)
        if self.n_observers:
            self._observer_act[:] = self._discrete(oa.reshape(n, self.n_observers), "observer")
        self._drone_act[:] = self.drone_actions_to_commands(drone_actions)
        K.step_many(  # type: ignore[call-arg]
            self._observer_act, self._drone_act, auto_reset, *self._state(), self._rewards, self._captures,
            self._reasons, self._obs_o, self._obs_d, self.observer_sees, self._final_o, self._final_d,
            self._lengths,
        )  # fmt: skip
        reasons = self._reasons
        truncated = reasons == K.END_TIME_LIMIT
        terminated = (reasons != 0) & ~truncated
        return StepResult(
            self._obs_o,
            self._obs_d,
            self._rewards.astype(np.float32),
            terminated,
            truncated,
            self._captures,
            reasons,
            self._lengths,
            self._final_o,
            self._final_d,
        )

    _STATE_FIELDS = (
        "rng", "base", "obstacles", "n_obstacles", "observer_pos", "observer_heading", "observer_estimate",
        "observer_has_estimate", "drone_pos", "drone_vel", "drone_acc", "drone_charge", "drone_charging",
        "target_pos", "target_heading", "comm", "frame", "observer_sees", "_obs_o", "_obs_d",
    )  # fmt: skip

    def get_state(self) -> dict[str, object]:
        """Every array of every copy (generators included), for exact checkpoints."""
        state: dict[str, object] = {name: getattr(self, name).copy() for name in self._STATE_FIELDS}
        state["seeded"] = self._seeded
        return state

    def set_state(self, state: dict[str, object]) -> None:
        """Restore :meth:`get_state`; shapes must match this core's scenario and copy count."""
        for name in self._STATE_FIELDS:
            value = np.asarray(state[name])
            target = getattr(self, name)
            if value.shape != target.shape:
                raise ValueError(f"saved env state '{name}' has shape {value.shape}, this env has {target.shape}")
            target[...] = value
        self._seeded = bool(state["seeded"])

    def snapshot(self, i: int = 0) -> dict[str, object]:
        """Plain-Python copy of copy ``i``'s state, for rendering and tests."""
        no = int(self.n_obstacles[i])
        return {
            "frame": int(self.frame[i]),
            "base": tuple(self.base[i]),
            "obstacles": [tuple(r) for r in self.obstacles[i, :no]],
            "observer_pos": self.observer_pos[i].copy(),
            "observer_heading": self.observer_heading[i].copy(),
            "observer_sees": self.observer_sees[i].copy(),
            "drone_pos": self.drone_pos[i].copy(),
            "drone_vel": self.drone_vel[i].copy(),
            "drone_charge": self.drone_charge[i].copy(),
            "drone_charging": self.drone_charging[i].copy(),
            "target_pos": self.target_pos[i].copy(),
            "target_heading": self.target_heading[i].copy(),
            "comm": tuple(self.comm[i]),
        }


__all__ = [
    "DRONE_ACTION_TABLE",
    "END_REASONS",
    "HeMACCore",
    "StepResult",
    "action_spaces",
    "end_reason_name",
    "observation_spaces",
]
