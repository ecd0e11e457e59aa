"""Fuzz the HeMAC env: long random runs over every preset and both drone action modes, plus out-of-space probes.

Usage:
    python experiments/fuzz_env.py [--steps CYCLES] [--facade-steps N] [--copies 64] [--seed 0]
                                   [--presets NAME ...] [--modes discrete continuous] [--json PATH] [--strict]

For every preset of ``envs.hemac.PRESETS`` and both ``drone_discrete_actions`` settings it runs three phases.

* Batched core (``HeMACCore`` with ``--copies`` copies, auto-reset on): ``--steps`` cycles in all (copies x
  steps, rounded up to whole steps) of uniform random in-space actions (Box: uniform within the bounds, some
  entries exactly at a bound or at 0; integer and float32/float64 encodings alternate), with forced resets of
  random copies and random seeds drawn over the whole accepted range [0, 2**64) (edges such as 2**63 - 1 and
  2**64 - 1 included; a negative seed is refused). Every step checks: no exception and no warning; every
  observation, reward and final observation finite; observations inside the observation space (counted, a
  finding rather than a failure); episode lengths consistent with the cycles played and never above max_cycles;
  a copy reset with seed s starts exactly as a fresh one-copy core reset with s.
* PettingZoo facade (``parallel_env``): ``--facade-steps`` steps of ``action_space(agent).sample()`` actions (a
  few re-encoded as other in-space forms: Python ints, 0-d arrays, lists, float64, exact bounds; all must be
  accepted), reset on episode end (mostly seedless, sometimes with a random seed), the same checks.
* Out-of-space probes. Facade: for every agent, bad actions must raise ValueError naming the agent and leave the
  env's state untouched. The *required* kinds are Discrete -1, n, 2.5, None and Box NaN, ±inf, wrong shapes,
  a scalar, values outside the bounds; *extra* kinds (one float32 ulp above the bound, overflow, complex,
  strings, ragged lists, numpy ints, huge ints, ...) are reported apart. Core: bad batched actions and seeds must
  raise ValueError and leave the state untouched (out-of-bounds continuous drone actions are clipped by design
  and are not probed).

Everything is deterministic given ``--seed`` (timings aside). Prints a Markdown table; ``--json PATH`` writes
the figures, the first findings of each kind with a reproduction, and the probe messages. Exit status 1 if any
exception, warning, NaN/inf, length or seed inconsistency, or required facade probe that was accepted or refused
without a clear error; with ``--strict`` also out-of-bounds observations, extra probes and core probes.

The function :func:`fuzz` runs one (preset, mode) and returns its figures as a dict (used by tests/test_fuzz.py).
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
import traceback
import warnings
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from envs.hemac import PRESETS, HeMACCore, end_reason_name, make_config, parallel_env

#: The seeds the core accepts are the non-negative integers; they are reduced modulo 2**64 (so [0, 2**64) is the
#: whole range). These edges are drawn on purpose.
EDGE_SEEDS = (0, 1, 2**31 - 1, 2**32, 2**53 + 1, 2**63 - 1, 2**63, 2**64 - 2, 2**64 - 1)
SEED_RANGE = 2**64

#: How often the core fuzz forces resets (probability per step) and what share of the copies it resets.
FORCED_RESET_P = 0.02
FORCED_RESET_SHARE = 1 / 8
#: Probability that a Box action entry is replaced by exactly -bound, +bound or 0 (the recharge threshold).
BOUND_P = 0.02
#: Probability that a facade action is re-encoded as another in-space form.
REENCODE_P = 0.05
#: Share of episodes played by the "survivor" policy (observers circle, drones brake and request a recharge, with
#: 2 % random actions) in the core and in the facade: random play ends every episode long before max_cycles, so
#: these are what reach the time limit (truncation) and long-episode states (empty batteries, recharging).
SURVIVOR_P_CORE = 0.05
SURVIVOR_P_FACADE = 0.02
SURVIVOR_EPS = 0.02
#: Most findings kept per kind and per (preset, mode).
MAX_FINDINGS = 5


# ---------------------------------------------------------------------------------------------- helpers


def _stream(seed: int, preset: str, discrete: bool, phase: str) -> np.random.Generator:
    """An independent, reproducible generator per (seed, preset, mode, phase)."""
    key = [seed, zlib.crc32(preset.encode()), int(discrete), zlib.crc32(phase.encode())]
    return np.random.default_rng(np.random.SeedSequence(key))


def _draw_seed(rng: np.random.Generator) -> int:
    """A seed over the whole accepted range: small ints, the edges, or uniform in [0, 2**64)."""
    u = rng.random()
    if u < 0.3:
        return int(rng.integers(0, 1000))
    if u < 0.6:
        return EDGE_SEEDS[int(rng.integers(len(EDGE_SEEDS)))]
    return int(rng.integers(0, SEED_RANGE, dtype=np.uint64))


class _Tally:
    """Counters plus the first few findings of each kind (with where they happened)."""

    def __init__(self, repro: str) -> None:
        self.counts: dict[str, int] = {}
        self.findings: list[dict[str, Any]] = []
        self._per_kind: dict[str, int] = {}
        self.repro = repro

    def add(self, kind: str, n: int = 1, /, **where: Any) -> None:
        if n <= 0:
            return
        self.counts[kind] = self.counts.get(kind, 0) + n
        if self._per_kind.get(kind, 0) < MAX_FINDINGS:
            self._per_kind[kind] = self._per_kind.get(kind, 0) + 1
            self.findings.append({"kind": kind, "count": n, **where, "repro": self.repro})


def _bad_values(x: np.ndarray, low: np.ndarray, high: np.ndarray) -> tuple[int, int]:
    """(non-finite values, finite values outside [low, high]) of x; low/high broadcast on the last axis."""
    if x.size == 0:
        return 0, 0
    fin = np.isfinite(x)
    if fin.all() and x.min() >= low.max() and x.max() <= high.min():
        return 0, 0  # fast path: inside the tightest bounds
    nonfinite = int(x.size - np.count_nonzero(fin))
    oob = int(np.count_nonzero(fin & ((x < low) | (x > high))))
    return nonfinite, oob


def _states_equal(a: dict[str, object], b: dict[str, object]) -> bool:
    return a.keys() == b.keys() and all(np.array_equal(np.asarray(a[k]), np.asarray(b[k])) for k in a)


def _warning_text(w: warnings.WarningMessage) -> str:
    return f"{w.category.__name__}: {w.message} ({Path(w.filename).name}:{w.lineno})"


# ---------------------------------------------------------------------------------------------- batched core


def _core_actions(
    rng: np.random.Generator, step: int, survivor: np.ndarray, no: int, nd: int, discrete: bool, m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Uniform random in-space actions; copies flagged ``survivor`` circle and brake (2 % random)."""
    n = survivor.shape[0]
    keep_o = survivor[:, None] & (rng.random((n, no)) >= SURVIVOR_EPS)
    keep_d = survivor[:, None] & (rng.random((n, nd)) >= SURVIVOR_EPS)
    oa = np.where(keep_o, 1, rng.integers(0, 5, (n, no)))
    if step % 3 == 1:
        oa = oa.astype(np.int32)
    if discrete:
        da = np.where(keep_d, 0, rng.integers(0, 5, (n, nd)))
        if step % 3 == 2:
            da = da.astype(np.uint8)
        return oa, da
    da = rng.uniform(-m, m, (n, nd, 3))
    r = rng.random((n, nd, 3))
    da[r < BOUND_P] = m
    da[(r >= BOUND_P) & (r < 2 * BOUND_P)] = -m
    da[(r >= 2 * BOUND_P) & (r < 3 * BOUND_P)] = 0.0
    da[keep_d] = (0.0, 0.0, m)
    if step % 2:
        da = da.astype(np.float32)
    return oa, da


def _fuzz_core(cfg: Any, cycles: int, copies: int, rng: np.random.Generator, tally: _Tally) -> dict[str, Any]:
    n = copies
    steps = max(1, math.ceil(cycles / n))
    maxc = cfg.max_cycles
    no, nd = cfg.n_observers, cfg.n_drones
    core = HeMACCore(cfg, num_envs=n)
    witness = HeMACCore(cfg, num_envs=1)
    o_low, o_high = core.observer_observation_space.low, core.observer_observation_space.high
    d_low, d_high = core.drone_observation_space.low, core.drone_observation_space.high
    m = cfg.drone_max_speed
    t = np.zeros(n, np.int64)  # cycles played in each copy's current episode
    survivor = np.zeros(n, np.bool_)  # copies whose current episode the survivor policy plays
    out: dict[str, Any] = {"steps": 0, "cycles": 0, "episodes": 0, "forced_resets": 0, "seed_checks": 0, "captures": 0}
    end_reasons: dict[str, int] = {}
    max_len = 0

    def check_obs(oo: np.ndarray, od: np.ndarray, what: str, step: int) -> None:
        for arr, lo, hi, role in ((oo, o_low, o_high, "observer"), (od, d_low, d_high, "drone")):
            if arr.size == 0:
                continue
            nonfin, oob = _bad_values(arr, lo, hi)
            if nonfin:
                bad = np.argwhere(~np.isfinite(arr))[0].tolist()
                tally.add("nonfinite", nonfin, phase="core", where=f"{role} {what}", step=step, index=bad)
            if oob:
                bad = np.argwhere(np.isfinite(arr) & ((arr < lo) | (arr > hi)))[0].tolist()
                value = float(arr[tuple(bad)])
                tally.add(
                    "obs_out_of_bounds", oob, phase="core", where=f"{role} {what}", step=step, index=bad, value=value
                )

    def forced_reset(step: int) -> None:
        mask = rng.random(n) < FORCED_RESET_SHARE
        if not mask.any():
            mask[int(rng.integers(n))] = True
        form = rng.random()
        expected: dict[int, int] = {}
        seeds: Any
        if form < 0.1:
            seeds = None  # every selected copy continues its own stream
        elif form < 0.2:
            base = _draw_seed(rng)  # one int: copy i gets base + i (reduced modulo 2**64)
            seeds = base
            expected = {int(i): (base + int(i)) % SEED_RANGE for i in np.flatnonzero(mask)}
        elif form < 0.3:
            # a uint64 array with one seed per copy (the unselected copies' seeds are ignored)
            arr = np.array([_draw_seed(rng) for _ in range(n)], np.uint64)
            seeds = arr
            expected = {int(i): int(arr[i]) for i in np.flatnonzero(mask)}
        else:
            # a list: a seed or None (continue the stream) per selected copy, None for the others
            seq: list[int | None] = [None] * n
            for i in np.flatnonzero(mask):
                if rng.random() < 0.85:
                    seed_i = _draw_seed(rng)
                    seq[i] = seed_i
                    expected[int(i)] = seed_i
            seeds = seq
        oo, od = core.reset(seeds=seeds, mask=mask)
        check_obs(oo[mask], od[mask], "obs after forced reset", step)
        for j, seed_j in expected.items():
            out["seed_checks"] += 1
            wo, wd = witness.reset(seeds=[seed_j])
            if not (np.array_equal(wo[0], oo[j]) and np.array_equal(wd[0], od[j])):
                tally.add("seed_mismatch", phase="core", step=step, copy=j, seed=str(seed_j))
        t[mask] = 0
        survivor[mask] = rng.random(int(mask.sum())) < SURVIVOR_P_CORE
        out["forced_resets"] += int(mask.sum())

    step = -1
    try:
        oo, od = core.reset(seeds=[_draw_seed(rng) for _ in range(n)])
        check_obs(oo, od, "obs after first reset", -1)
        survivor[:] = rng.random(n) < SURVIVOR_P_CORE
        for step in range(steps):
            oa, da = _core_actions(rng, step, survivor, no, nd, cfg.drone_discrete_actions, m)
            res = core.step(oa, da, auto_reset=True)
            t += 1
            out["steps"] += 1
            out["cycles"] += n
            out["captures"] += int(res.captures.sum())
            check_obs(res.observer_obs, res.drone_obs, "obs", step)
            if not np.isfinite(res.rewards).all():
                bad = np.argwhere(~np.isfinite(res.rewards))[0].tolist()
                nonfin = int(np.count_nonzero(~np.isfinite(res.rewards)))
                tally.add("nonfinite", nonfin, phase="core", where="reward", step=step, index=bad)
            if np.any(res.terminated & res.truncated):
                tally.add("length_violation", phase="core", step=step, detail="terminated and truncated at once")
            ended = res.terminated | res.truncated
            running = ~ended
            if np.any(res.episode_length[running] != 0):
                tally.add("length_violation", phase="core", step=step, detail="episode_length != 0 while running")
            if np.any(t[running] >= maxc):
                i = int(np.flatnonzero(running & (t >= maxc))[0])
                tally.add("length_violation", phase="core", step=step, copy=i, detail=f"running at cycle {t[i]}")
            if ended.any():
                idx = np.flatnonzero(ended)
                check_obs(res.final_observer_obs[idx], res.final_drone_obs[idx], "final obs", step)
                lengths = res.episode_length[idx]
                if np.any(lengths != t[idx]) or np.any(lengths > maxc) or np.any(lengths < 1):
                    k = int(np.flatnonzero((lengths != t[idx]) | (lengths > maxc) | (lengths < 1))[0])
                    i = int(idx[k])
                    tally.add(
                        "length_violation", phase="core", step=step, copy=i,
                        detail=f"episode_length {int(res.episode_length[i])}, cycles played {int(t[i])}, max {maxc}",
                    )  # fmt: skip
                trunc_bad = res.truncated & (t != maxc)
                if trunc_bad.any():
                    i = int(np.flatnonzero(trunc_bad)[0])
                    tally.add("length_violation", phase="core", step=step, copy=i, detail=f"truncated at {t[i]}")
                max_len = max(max_len, int(lengths.max()))
                for r in res.end_reason[idx]:
                    name = end_reason_name(int(r))
                    end_reasons[name] = end_reasons.get(name, 0) + 1
                out["episodes"] += len(idx)
                t[idx] = 0
                survivor[idx] = rng.random(len(idx)) < SURVIVOR_P_CORE
            if rng.random() < FORCED_RESET_P:
                forced_reset(step)
    except Exception as ex:  # a crash is the finding: record it with where it happened
        tally.add("exception", phase="core", step=step, error=f"{type(ex).__name__}: {ex}", tb=traceback.format_exc())
    out["max_episode_length"] = max_len
    out["end_reasons"] = dict(sorted(end_reasons.items()))
    return out


# ---------------------------------------------------------------------------------------------- facade


def _reencode(space: spaces.Space[Any], x: Any, rng: np.random.Generator) -> Any:
    """The same (or a bound) in-space action in another form the facade must accept."""
    k = int(rng.integers(4))
    if isinstance(space, spaces.Discrete):
        if k == 0:
            return int(x)
        if k == 1:
            return np.array(int(x))  # 0-d integer array
        if k == 2:
            return np.int32(x)
        return int(space.start) + int(space.n) - 1  # the last action
    assert isinstance(space, spaces.Box)
    if k == 0:
        return np.asarray(x, np.float64)
    if k == 1:
        return [float(v) for v in x]
    return (space.low if k == 2 else space.high).copy()


def _survivor_action(sp: spaces.Space[Any]) -> Any:
    """Brake and request a recharge."""
    if isinstance(sp, spaces.Discrete):
        return 0
    assert isinstance(sp, spaces.Box)
    return np.array([0.0, 0.0, float(sp.high[2])], np.float32)


def _fuzz_facade(cfg: Any, steps: int, rng: np.random.Generator, tally: _Tally) -> dict[str, Any]:
    e = parallel_env(cfg)
    maxc = cfg.max_cycles
    agents = list(e.possible_agents)
    seeded: set[int] = set()
    for a in agents:
        sp = e.action_space(a)
        if id(sp) not in seeded:  # observers share one space object, drones another
            sp.seed(int(rng.integers(0, 2**63)))
            seeded.add(id(sp))
    out: dict[str, Any] = {"steps": 0, "episodes": 0, "captures": 0}
    end_reasons: dict[str, int] = {}
    max_len = 0

    def check_obs(obs: dict[str, np.ndarray], what: str, step: int) -> None:
        if set(obs) != set(agents):
            tally.add("api_violation", phase="facade", step=step, detail=f"{what} keys {sorted(obs)}")
        for a, x in obs.items():
            sp = e.observation_space(a)
            assert isinstance(sp, spaces.Box)
            if x.shape != sp.shape or x.dtype != sp.dtype:
                tally.add("api_violation", phase="facade", step=step, detail=f"{a} {what} {x.shape} {x.dtype}")
            nonfin, oob = _bad_values(x, sp.low, sp.high)
            if nonfin:
                tally.add("nonfinite", nonfin, phase="facade", where=f"{a} {what}", step=step)
            if oob:
                tally.add("obs_out_of_bounds", oob, phase="facade", where=f"{a} {what}", step=step)

    survive = {a: 1 if k < cfg.n_observers else _survivor_action(e.action_space(a)) for k, a in enumerate(agents)}
    step = -1
    ep_len = 0
    try:
        obs, _ = e.reset(seed=_draw_seed(rng))
        check_obs(obs, "obs after reset", -1)
        survivor = rng.random() < SURVIVOR_P_FACADE
        for step in range(steps):
            acts: dict[str, Any] = {}
            for a in e.agents:
                sp = e.action_space(a)
                x = sp.sample()
                if survivor and rng.random() >= SURVIVOR_EPS:
                    x = survive[a]
                acts[a] = _reencode(sp, x, rng) if rng.random() < REENCODE_P else x
            obs, rew, term, trunc, infos = e.step(acts)
            ep_len += 1
            out["steps"] += 1
            check_obs(obs, "obs", step)
            bad_r = [a for a, r in rew.items() if not math.isfinite(r)]
            if bad_r:
                tally.add("nonfinite", len(bad_r), phase="facade", where=f"reward of {bad_r}", step=step)
            tv, rv = set(term.values()), set(trunc.values())
            if len(tv) != 1 or len(rv) != 1 or set(term) != set(agents) or set(trunc) != set(agents):
                tally.add("api_violation", phase="facade", step=step, detail="terminations/truncations differ")
            done_t, done_r = any(term.values()), any(trunc.values())
            out["captures"] += sum(int(infos[a].get("captures", 0)) for a in agents)
            if done_t and done_r:
                tally.add("length_violation", phase="facade", step=step, detail="terminated and truncated at once")
            if done_t or done_r:
                lens = {int(infos[a].get("episode_length", -1)) for a in agents}
                if lens != {ep_len} or ep_len > maxc or (done_r and ep_len != maxc) or e.agents:
                    tally.add(
                        "length_violation", phase="facade", step=step,
                        detail=f"episode_length {sorted(lens)}, cycles played {ep_len}, max {maxc}, agents {e.agents}",
                    )  # fmt: skip
                reason = str(infos[agents[0]].get("end_reason", ""))
                end_reasons[reason] = end_reasons.get(reason, 0) + 1
                max_len = max(max_len, ep_len)
                out["episodes"] += 1
                ep_len = 0
                obs, _ = e.reset(seed=_draw_seed(rng) if rng.random() < 0.2 else None)
                check_obs(obs, "obs after reset", step)
                survivor = rng.random() < SURVIVOR_P_FACADE
            elif ep_len >= maxc or e.agents != agents:
                tally.add("length_violation", phase="facade", step=step, detail=f"running at cycle {ep_len}")
    except Exception as ex:
        tally.add("exception", phase="facade", step=step, error=f"{type(ex).__name__}: {ex}", tb=traceback.format_exc())
    out["max_episode_length"] = max_len
    out["end_reasons"] = dict(sorted(end_reasons.items()))
    return out


# ---------------------------------------------------------------------------------------------- probes

Probe = tuple[str, bool, Callable[[Any], Any]]

#: (kind, required, bad action from the agent's space). Required kinds are the acceptance item's list.
DISCRETE_PROBES: list[Probe] = [
    ("-1", True, lambda sp: int(sp.start) - 1),
    ("n", True, lambda sp: int(sp.start) + int(sp.n)),
    ("float 2.5", True, lambda sp: 2.5),
    ("None", True, lambda sp: None),
    ("integral float 1.0", False, lambda sp: 1.0),
    ("np.float32(1)", False, lambda sp: np.float32(1)),
    ("np.int64(n)", False, lambda sp: np.int64(int(sp.start) + int(sp.n))),
    ("int 2**70", False, lambda sp: 2**70),
    ("str '1'", False, lambda sp: "1"),
    ("array of shape (1,)", False, lambda sp: np.array([1])),
    ("complex 1+1j", False, lambda sp: 1 + 1j),
]


def _box_with(sp: spaces.Box, index: int, value: float) -> np.ndarray:
    x = np.zeros(sp.shape, np.float64)
    x.flat[index] = value
    return x


BOX_PROBES: list[Probe] = [
    ("NaN", True, lambda sp: _box_with(sp, 0, math.nan)),
    ("+inf", True, lambda sp: _box_with(sp, 1, math.inf)),
    ("-inf", True, lambda sp: _box_with(sp, 2, -math.inf)),
    ("shape (2,)", True, lambda sp: np.zeros(2)),
    ("shape (4,)", True, lambda sp: np.zeros(4)),
    ("shape (1, 3)", True, lambda sp: np.zeros((1, 3))),
    ("scalar", True, lambda sp: 0.0),
    ("above high", True, lambda sp: _box_with(sp, 0, float(sp.high.flat[0]) + 1.0)),
    ("below low", True, lambda sp: _box_with(sp, 1, float(sp.low.flat[1]) - 1.0)),
    ("far above high (1e6)", True, lambda sp: _box_with(sp, 2, 1e6)),
    (
        "one float32 ulp above high",
        False,
        lambda sp: np.where(np.arange(sp.shape[0]) == 0, np.nextafter(sp.high, np.float32(np.inf)), 0).astype(
            np.float32
        ),
    ),
    ("None", False, lambda sp: None),
    ("1e39 (overflows float32)", False, lambda sp: _box_with(sp, 0, 1e39)),
    ("complex (imaginary part 1)", False, lambda sp: np.zeros(sp.shape) + 1j),
    ("strings", False, lambda sp: ["a"] * sp.shape[0]),
    ("ragged list", False, lambda sp: [[0.0], [0.0, 0.0], [0.0]]),
    ("list with None", False, lambda sp: [None] * sp.shape[0]),
]


def _valid_action(sp: spaces.Space[Any]) -> Any:
    return 2 if isinstance(sp, spaces.Discrete) else np.zeros(sp.shape, np.float32)


def _classify(ex: BaseException | None, needle: str | None) -> str:
    if ex is None:
        return "accepted"
    if isinstance(ex, ValueError) and (needle is None or needle in str(ex)):
        return "refused"
    return "unclear"


def _probe_facade(cfg: Any, rng: np.random.Generator, tally: _Tally) -> dict[str, Any]:
    """Every probe kind for every agent, on an env a few cycles into an episode."""
    e = parallel_env(cfg)
    e.reset(seed=_draw_seed(rng))
    for _ in range(int(rng.integers(0, 20))):
        e.step({a: _valid_action(e.action_space(a)) for a in e.agents})
        if not e.agents:
            e.reset()
    kinds: dict[str, dict[str, Any]] = {}
    for agent in e.possible_agents:
        sp = e.action_space(agent)
        table = DISCRETE_PROBES if isinstance(sp, spaces.Discrete) else BOX_PROBES
        for kind, required, make in table:
            label = f"{'Discrete' if isinstance(sp, spaces.Discrete) else 'Box'} {kind}"
            rec = kinds.setdefault(
                label, {"required": required, "total": 0, "refused": 0, "unclear": 0, "accepted": 0, "message": None}
            )
            acts = {a: _valid_action(e.action_space(a)) for a in e.agents}
            bad = make(sp)
            acts[agent] = bad
            before = e.core.get_state()
            agents_before = list(e.agents)
            err: BaseException | None = None
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                try:
                    e.step(acts)
                except Exception as ex:
                    err = ex
            outcome = _classify(err, agent)
            rec["total"] += 1
            rec[outcome] += 1
            if err is not None and rec["message"] is None:
                rec["message"] = f"{type(err).__name__}: {err}"
            detail: dict[str, Any] = {"phase": "facade-probe", "probe": label, "agent": agent, "action": repr(bad)}
            if caught:
                rec.setdefault("warnings", _warning_text(caught[0]))
            if outcome == "accepted":
                tally.add("probe_accepted" if required else "extra_probe_accepted", **detail)
                if not e.agents:
                    e.reset()
            else:
                if outcome == "unclear":
                    tally.add(
                        "probe_unclear" if required else "extra_probe_unclear",
                        **detail, error=f"{type(err).__name__}: {err}",
                    )  # fmt: skip
                if not _states_equal(before, e.core.get_state()) or e.agents != agents_before:
                    tally.add("probe_changed_state", **detail)
    return kinds


def _probe_core(cfg: Any, rng: np.random.Generator, tally: _Tally) -> dict[str, Any]:
    """Bad batched actions and seeds on a 2-copy core: each must raise ValueError and change nothing."""
    n = 2
    no, nd = cfg.n_observers, cfg.n_drones
    discrete = cfg.drone_discrete_actions
    core = HeMACCore(cfg, num_envs=n)
    core.reset(seeds=[_draw_seed(rng) for _ in range(n)])
    ok_o = np.full((n, no), 2, np.int64)
    ok_d = np.zeros((n, nd), np.int64) if discrete else np.zeros((n, nd, 3))

    def with_o(v: Any) -> tuple[Any, Any]:
        oa = ok_o.astype(np.result_type(ok_o, np.asarray(v)))
        oa[0, 0] = v
        return oa, ok_d

    def with_d(v: Any) -> tuple[Any, Any]:
        da = ok_d.astype(np.result_type(ok_d, np.asarray(v)))
        da[0, 0] = v
        return ok_o, da

    cases: list[tuple[str, Callable[[], Any]]] = []
    if no:
        cases += [
            ("observer -1", lambda: with_o(-1)),
            ("observer 5", lambda: with_o(5)),
            ("observer 2.5", lambda: with_o(2.5)),
            ("observer NaN", lambda: with_o(math.nan)),
            ("observer inf", lambda: with_o(math.inf)),
            ("observer complex 2+1j", lambda: with_o(2 + 1j)),
            ("observer wrong shape", lambda: (np.zeros(n * no + 1, np.int64), ok_d)),
        ]
    if discrete:
        cases += [
            ("drone -1", lambda: with_d(-1)),
            ("drone 5", lambda: with_d(5)),
            ("drone 2.5", lambda: with_d(2.5)),
            ("drone NaN", lambda: with_d(math.nan)),
            ("drone complex 2+1j", lambda: with_d(2 + 1j)),
            ("drone wrong shape", lambda: (ok_o, np.zeros(n * nd + 1, np.int64))),
        ]
    else:
        cases += [
            ("drone NaN", lambda: with_d(math.nan)),
            ("drone inf", lambda: with_d(math.inf)),
            ("drone complex (imaginary part 1)", lambda: with_d(1j)),
            ("drone wrong shape", lambda: (ok_o, np.zeros((n, nd, 2)))),
        ]
    kinds: dict[str, dict[str, Any]] = {}
    for kind, make in [*cases, ("reset seed -1", lambda: None), ("reset with too few seeds", lambda: None)]:
        before = core.get_state()
        err: BaseException | None = None
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                if kind == "reset seed -1":
                    core.reset(seeds=[-1, 0])
                elif kind == "reset with too few seeds":
                    core.reset(seeds=[0])
                else:
                    oa, da = make()
                    core.step(oa, da, auto_reset=True)
            except Exception as ex:
                err = ex
        outcome = _classify(err, None)
        rec: dict[str, Any] = {"total": 1, "refused": 0, "unclear": 0, "accepted": 0}
        rec[outcome] += 1
        rec["message"] = None if err is None else f"{type(err).__name__}: {err}"
        if caught:
            rec["warnings"] = _warning_text(caught[0])
        kinds[kind] = rec
        if outcome != "refused":
            tally.add(f"core_probe_{outcome}", phase="core-probe", probe=kind, error=rec["message"])
        elif not _states_equal(before, core.get_state()):
            tally.add("probe_changed_state", phase="core-probe", probe=kind)
    return kinds


# ---------------------------------------------------------------------------------------------- driver


def fuzz(preset: str, discrete: bool, core_cycles: int, facade_steps: int, seed: int = 0, copies: int = 64) -> dict:
    """Fuzz one preset in one drone action mode; returns its figures (see the module docstring)."""
    t0 = time.perf_counter()
    cfg = make_config(preset, drone_discrete_actions=discrete)
    repro = (
        f"fuzz({preset!r}, {discrete}, core_cycles={core_cycles}, facade_steps={facade_steps}, seed={seed}, "
        f"copies={copies})  # experiments/fuzz_env.py"
    )
    tally = _Tally(repro)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        core = _fuzz_core(cfg, core_cycles, copies, _stream(seed, preset, discrete, "core"), tally)
        core_warnings = list(caught)
        del caught[:]
        facade = _fuzz_facade(cfg, facade_steps, _stream(seed, preset, discrete, "facade"), tally)
        facade_warnings = list(caught)
    for phase, ws in (("core", core_warnings), ("facade", facade_warnings)):
        for w in ws[:MAX_FINDINGS]:
            tally.add("warning", phase=phase, warning=_warning_text(w))
        if len(ws) > MAX_FINDINGS:
            tally.counts["warning"] += len(ws) - MAX_FINDINGS
    facade_probes = _probe_facade(cfg, _stream(seed, preset, discrete, "probes"), tally)
    core_probes = _probe_core(cfg, _stream(seed, preset, discrete, "core-probes"), tally)

    def probe_sum(kinds: dict[str, dict[str, Any]], required: bool | None) -> dict[str, int]:
        sel = [r for r in kinds.values() if required is None or r.get("required") == required]
        return {k: sum(r[k] for r in sel) for k in ("total", "refused", "unclear", "accepted")}

    c = tally.counts
    return {
        "preset": preset,
        "mode": "discrete" if discrete else "continuous",
        "seed": seed,
        "copies": copies,
        "max_cycles": cfg.max_cycles,
        "core_cycles": core["cycles"],
        "core_steps": core["steps"],
        "core_episodes": core["episodes"],
        "core_forced_resets": core["forced_resets"],
        "core_seed_checks": core["seed_checks"],
        "core_captures": core["captures"],
        "core_max_episode_length": core["max_episode_length"],
        "core_end_reasons": core["end_reasons"],
        "facade_steps": facade["steps"],
        "facade_episodes": facade["episodes"],
        "facade_captures": facade["captures"],
        "facade_max_episode_length": facade["max_episode_length"],
        "facade_end_reasons": facade["end_reasons"],
        "episodes": core["episodes"] + facade["episodes"],
        "exceptions": c.get("exception", 0),
        "warnings": c.get("warning", 0),
        "nonfinite": c.get("nonfinite", 0),
        "obs_out_of_bounds": c.get("obs_out_of_bounds", 0),
        "length_violations": c.get("length_violation", 0),
        "seed_mismatches": c.get("seed_mismatch", 0),
        "api_violations": c.get("api_violation", 0),
        "probes": probe_sum(facade_probes, True),
        "extra_probes": probe_sum(facade_probes, False),
        "core_probes": probe_sum(core_probes, None),
        "probes_changed_state": c.get("probe_changed_state", 0),
        "facade_probe_kinds": facade_probes,
        "core_probe_kinds": core_probes,
        "findings": tally.findings,
        "seconds": round(time.perf_counter() - t0, 2),
    }


def failures(result: dict, strict: bool = False) -> list[str]:
    """Why a result fails the acceptance item ([] when it passes)."""
    why = [
        f"{result[k]} {k.replace('_', ' ')}"
        for k in (
            "exceptions",
            "warnings",
            "nonfinite",
            "length_violations",
            "seed_mismatches",
            "api_violations",
            "probes_changed_state",
        )
        if result[k]
    ]
    groups = ["probes", "extra_probes", "core_probes"] if strict else ["probes"]
    for g in groups:
        p = result[g]
        if p["refused"] != p["total"]:
            why.append(f"{g.replace('_', ' ')}: {p['accepted']} accepted, {p['unclear']} unclear of {p['total']}")
    if strict and result["obs_out_of_bounds"]:
        why.append(f"{result['obs_out_of_bounds']} out-of-bounds observation values")
    return why


def table(results: list[dict]) -> str:
    head = [
        "preset",
        "mode",
        "core cycles",
        "facade steps",
        "episodes (core / facade)",
        "exceptions + warnings",
        "NaN/inf values",
        "obs out of bounds",
        "length violations",
        "probes refused/total",
        "extra probes refused/total",
        "core probes refused/total",
        "s",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] * 2 + ["---:"] * (len(head) - 2)) + "|"]
    for r in results:
        cells = [
            r["preset"],
            r["mode"],
            f"{r['core_cycles']:,}",
            f"{r['facade_steps']:,}",
            f"{r['core_episodes']:,} / {r['facade_episodes']:,}",
            str(r["exceptions"] + r["warnings"]),
            str(r["nonfinite"]),
            str(r["obs_out_of_bounds"]),
            str(r["length_violations"]),
            f"{r['probes']['refused']}/{r['probes']['total']}",
            f"{r['extra_probes']['refused']}/{r['extra_probes']['total']}",
            f"{r['core_probes']['refused']}/{r['core_probes']['total']}",
            f"{r['seconds']:.1f}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=1_000_000, help="core cycles per (preset, mode), copies x steps")
    ap.add_argument("--facade-steps", type=int, default=20_000, help="facade steps per (preset, mode)")
    ap.add_argument("--copies", type=int, default=64, help="copies of the batched core")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--presets", nargs="+", default=list(PRESETS), choices=list(PRESETS), metavar="NAME")
    ap.add_argument("--modes", nargs="+", default=["discrete", "continuous"], choices=["discrete", "continuous"])
    ap.add_argument("--json", type=Path, default=None, help="also write the figures as JSON")
    ap.add_argument("--strict", action="store_true", help="also fail on out-of-bounds obs, extra and core probes")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    results = []
    for preset in args.presets:
        for mode in args.modes:
            r = fuzz(preset, mode == "discrete", args.steps, args.facade_steps, seed=args.seed, copies=args.copies)
            results.append(r)
            print(f"{preset} {mode}: {r['seconds']:.1f} s", file=sys.stderr, flush=True)
    wall = time.perf_counter() - t0
    bad = {f"{r['preset']}/{r['mode']}": failures(r, args.strict) for r in results}
    bad = {k: v for k, v in bad.items() if v}
    print(
        f"# HeMAC fuzz: seed {args.seed}, {args.copies} core copies, {args.steps:,} core cycles and "
        f"{args.facade_steps:,} facade steps per (preset, mode); {wall:.1f} s\n"
    )
    print(table(results))
    notes = sorted({f"{f['kind']}: {f.get('probe') or f.get('where') or f.get('detail', '')}"
                    for r in results for f in r["findings"]})  # fmt: skip
    if notes:
        print("\nFindings (first of each kind; details in --json):")
        for line in notes:
            print(f"- {line}")
    print("\nresult: " + ("FAIL " + json.dumps(bad) if bad else "ok"))
    if args.json:
        doc = {
            "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
            "python": platform.python_version(),
            "numpy": np.__version__,
            "wall_seconds": round(wall, 1),
            "ok": not bad,
            "failures": bad,
            "results": results,
        }
        args.json.write_text(json.dumps(doc, indent=2, default=str) + "\n")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
