"""API-level tests of the HeMAC environment: PettingZoo's official checkers on every preset, determinism over
long runs, the batched core against the Parallel facade step for step, the AEC form against the Parallel form,
refusal of out-of-space actions, and silence on stdout (envs/hemac/SPEC.md sections 1, 12 and 13)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test

from envs.hemac import PRESETS, HeMACCore, env, make_config, parallel_env

API_CASES = [(name, {}) for name in PRESETS] + [
    ("simple_fleet_2q2o", {"drone_discrete_actions": False}),
    ("fleet_3q1o", {"drone_discrete_actions": False}),
]
API_IDS = [*PRESETS, "simple_fleet_2q2o-continuous", "fleet_3q1o-continuous"]


def random_actions(e: Any, gen: np.random.Generator) -> dict[str, Any]:
    """One action per live agent from a seeded generator (never the spaces' own generators)."""
    acts: dict[str, Any] = {}
    for a in e.agents:
        space = e.action_space(a)
        if space.shape == ():  # Discrete(5)
            acts[a] = int(gen.integers(space.n))
        else:
            acts[a] = gen.uniform(space.low, space.high).astype(np.float32)
    return acts


def obs_equal(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> bool:
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


# ---------------------------------------------------------------- PettingZoo checkers


@pytest.mark.parametrize(("scenario", "overrides"), API_CASES, ids=API_IDS)
def test_parallel_api(scenario: str, overrides: dict[str, Any]) -> None:
    parallel_api_test(parallel_env(scenario, **overrides), num_cycles=1000)


# Observers (11) and drones (9 + 2 Nd) are heterogeneous by design, and in continuous mode drones act in a Box
# while observers keep Discrete(5); the AEC checker warns about both (about the actions since pettingzoo 1.28).
@pytest.mark.filterwarnings("ignore:Agents have different observation space sizes:UserWarning")
@pytest.mark.filterwarnings("ignore:The class of action spaces is different between two agents:UserWarning")
@pytest.mark.filterwarnings("ignore:Agents have different action space sizes:UserWarning")
@pytest.mark.filterwarnings("ignore:Observations are different shapes:UserWarning")
@pytest.mark.parametrize(("scenario", "overrides"), API_CASES, ids=API_IDS)
def test_aec_api(scenario: str, overrides: dict[str, Any]) -> None:
    api_test(env(scenario, **overrides), num_cycles=1000)


def test_spaces_match_the_reference() -> None:
    # SPEC.md section 14: observers Box(11,) + Discrete(5); drones Box(13,) + Discrete(5);
    # continuous Box(-10, 10, (3,)).
    e = parallel_env()
    assert e.possible_agents == ["observer_0", "observer_1", "drone_0", "drone_1"]
    for a in ("observer_0", "observer_1"):
        assert e.observation_space(a).shape == (11,) and e.action_space(a).n == 5
    for a in ("drone_0", "drone_1"):
        assert e.observation_space(a).shape == (13,) and e.action_space(a).n == 5
    box = parallel_env(drone_discrete_actions=False).action_space("drone_0")
    assert box.shape == (3,) and box.low.tolist() == [-10.0] * 3 and box.high.tolist() == [10.0] * 3
    assert parallel_env(drone_discrete_actions=False).action_space("observer_0").n == 5  # always discrete


# ---------------------------------------------------------------- determinism


def _run_facade(seed: int, action_seed: int, steps: int, scenario: str = "simple_fleet_2q2o") -> list[tuple]:
    e = parallel_env(scenario)
    obs, _ = e.reset(seed=seed)
    gen = np.random.default_rng(action_seed)
    log: list[tuple] = [("reset", {k: v.tobytes() for k, v in obs.items()})]
    for _ in range(steps):
        obs, rew, term, trunc, _ = e.step(random_actions(e, gen))
        log.append(({k: v.tobytes() for k, v in obs.items()}, rew, term, trunc))
        if not e.agents:
            obs, _ = e.reset()  # seedless: continues the seeded stream
            log.append(("reset", {k: v.tobytes() for k, v in obs.items()}))
    return log


@pytest.mark.parametrize("scenario", ["simple_fleet_2q2o", "fleet_3q1o"])
def test_same_seed_same_actions_same_run(scenario: str) -> None:
    a = _run_facade(seed=123, action_seed=7, steps=1200, scenario=scenario)
    b = _run_facade(seed=123, action_seed=7, steps=1200, scenario=scenario)
    assert a == b
    assert sum(1 for entry in a if entry[0] == "reset") > 10  # many episodes, so seedless resets were covered
    c = _run_facade(seed=124, action_seed=7, steps=50, scenario=scenario)
    assert c[0] != a[0]
    assert c != a[: len(c)]


CORE_CASES = [
    ("simple_fleet_2q2o", {}),
    ("fleet_3q1o", {}),
    ("simple_fleet_2q2o", {"drone_discrete_actions": False}),
]


@pytest.mark.parametrize(("scenario", "overrides"), CORE_CASES, ids=["2q2o", "fleet_3q1o", "2q2o-continuous"])
def test_batched_core_matches_the_facade_step_for_step(scenario: str, overrides: dict[str, Any]) -> None:
    cfg = make_config(scenario, **overrides)
    seeds = [11, 12, 13, 14, 1_000, 2**40, 77, 5]
    n = len(seeds)
    core = HeMACCore(cfg, num_envs=n)
    oo, od = core.reset(seeds=seeds)
    envs = [parallel_env(cfg) for _ in seeds]
    observers, drones = envs[0].possible_agents[: cfg.n_observers], envs[0].possible_agents[cfg.n_observers :]

    def core_obs(o_arr: np.ndarray, d_arr: np.ndarray, i: int) -> dict[str, np.ndarray]:
        out = {a: o_arr[i, k] for k, a in enumerate(observers)}
        out.update({a: d_arr[i, k] for k, a in enumerate(drones)})
        return out

    for i, (e, s) in enumerate(zip(envs, seeds, strict=True)):
        obs, _ = e.reset(seed=s)
        assert obs_equal(obs, core_obs(oo, od, i))
    gen = np.random.default_rng(99)
    ended = 0
    for _ in range(1000):
        oa = gen.integers(0, 5, (n, cfg.n_observers))
        if cfg.drone_discrete_actions:
            da = gen.integers(0, 5, (n, cfg.n_drones))
        else:
            da = gen.uniform(-10.0, 10.0, (n, cfg.n_drones, 3)).astype(np.float32).astype(np.float64)
        res = core.step(oa, da, auto_reset=True)
        for i, e in enumerate(envs):
            acts: dict[str, Any] = {a: int(oa[i, k]) for k, a in enumerate(observers)}
            acts.update({a: (int(da[i, k]) if da.ndim == 2 else da[i, k]) for k, a in enumerate(drones)})
            obs, rew, term, trunc, infos = e.step(acts)
            assert [rew[a] for a in e.possible_agents] == res.rewards[i].tolist()
            assert all(v == bool(res.terminated[i]) for v in term.values())
            assert all(v == bool(res.truncated[i]) for v in trunc.values())
            assert [infos[a]["captures"] for a in drones] == res.captures[i].tolist()
            if res.terminated[i] or res.truncated[i]:
                ended += 1
                assert obs_equal(obs, core_obs(res.final_observer_obs, res.final_drone_obs, i))
                assert infos[drones[0]]["episode_length"] == res.episode_length[i]
                obs, _ = e.reset()
            assert obs_equal(obs, core_obs(res.observer_obs, res.drone_obs, i))
    assert ended > 50  # many episode ends (and auto-resets) were compared


# ---------------------------------------------------------------- AEC form


def test_aec_form_gives_the_parallel_rewards_cycle_by_cycle() -> None:
    par = parallel_env()
    aec = env()
    gen = np.random.default_rng(3)
    cycles = 0
    for seed in (21, 22, 23, 24):
        par.reset(seed=seed)
        aec.reset(seed=seed)
        while par.agents:
            acts = random_actions(par, gen)
            obs, rew, term, trunc, _ = par.step(acts)
            for a in par.possible_agents:
                assert aec.agent_selection == a
                aec.step(acts[a])
            cycles += 1
            assert aec.rewards == rew
            assert sum(aec.rewards.values()) == sum(rew.values())
            assert aec.terminations == term and aec.truncations == trunc
            assert all(np.array_equal(aec.observe(a), obs[a]) for a in par.possible_agents)
        # The AEC form then steps the finished agents with None and empties its agent list.
        for a in aec.agent_iter():
            assert aec.terminations[a] or aec.truncations[a]
            aec.step(None)
        assert aec.agents == []
    assert cycles > 20


# ---------------------------------------------------------------- refused actions


@pytest.mark.parametrize(
    ("agent", "action"),
    [("drone_0", 7), ("drone_1", -1), ("observer_0", 7), ("observer_1", 2.5), ("drone_0", "1")],
)
def test_out_of_space_discrete_action_is_refused(agent: str, action: Any) -> None:
    e = parallel_env()
    e.reset(seed=0)
    acts: dict[str, Any] = dict.fromkeys(e.agents, 2)
    acts[agent] = action
    with pytest.raises(ValueError, match=agent):
        e.step(acts)


@pytest.mark.parametrize(
    ("agent", "action"),
    [
        ("drone_1", [float("nan"), 0.0, 0.0]),
        ("drone_0", [10.5, 0.0, 0.0]),
        ("drone_0", [0.0, -11.0, 0.0]),
        ("drone_1", [0.0, 0.0]),
        ("drone_0", 3),
    ],
)
def test_out_of_space_box_action_is_refused(agent: str, action: Any) -> None:
    e = parallel_env(drone_discrete_actions=False)
    e.reset(seed=0)
    acts: dict[str, Any] = {"observer_0": 2, "observer_1": 2, "drone_0": np.zeros(3), "drone_1": np.zeros(3)}
    acts[agent] = action
    with pytest.raises(ValueError, match=agent):
        e.step(acts)


def test_missing_action_is_refused() -> None:
    e = parallel_env()
    e.reset(seed=0)
    with pytest.raises(ValueError, match="drone_1"):
        e.step({"observer_0": 2, "observer_1": 2, "drone_0": 0})


# ---------------------------------------------------------------- silence


def test_nothing_is_printed(capfd: pytest.CaptureFixture[str]) -> None:
    # The reference prints a line per observer update once a target was seen (SPEC.md section 12); rpt prints nothing.
    # capfd (not capsys) so that a print from inside a compiled kernel, which bypasses sys.stdout, is caught too.
    e = parallel_env()
    e.reset(seed=4)
    seen = 0
    policy = {"observer_0": 1, "observer_1": 1, "drone_0": 0, "drone_1": 0}  # "brake + circle" lasts 600 cycles
    while e.agents:
        obs, *_ = e.step(policy)
        seen += int(obs["observer_0"][0] == 1000.0 or obs["observer_1"][0] == 1000.0)
    gen = np.random.default_rng(0)
    for _ in range(3):
        e.reset()
        while e.agents:
            e.step(random_actions(e, gen))
    aec = env("fleet_3q1o")
    aec.reset(seed=1)
    for _agent in aec.agent_iter():
        _, _, term, trunc, _ = aec.last()
        aec.step(None if term or trunc else int(gen.integers(5)))
    assert seen > 0  # the detection path (which printed in the reference) was exercised
    out = capfd.readouterr()
    assert out.out == "" and out.err == ""
