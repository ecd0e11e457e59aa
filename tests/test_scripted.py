"""Scripted policies: valid actions for every preset and action mode, deterministic, and the expected ranking."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from envs.hemac import PRESETS, HeMACCore, make_config
from envs.hemac.scripted import SCRIPTED_POLICIES, make_scripted
from rpt_cli.evaluate import scripted_team, selfplay
from rpt_cli.vecenv import EnvSpec


@pytest.mark.parametrize("preset", sorted(PRESETS))
@pytest.mark.parametrize("discrete", [True, False])
@pytest.mark.parametrize("name", SCRIPTED_POLICIES)
def test_actions_are_in_space(preset: str, discrete: bool, name: str) -> None:
    cfg = make_config(preset, drone_discrete_actions=discrete)
    core = HeMACCore(cfg, 8)
    oo, od = core.reset(seeds=3)
    obs_pol = make_scripted(name, "observer", cfg, core.observer_action_space, seed=1)
    drn_pol = make_scripted(name, "drone", cfg, core.drone_action_space, seed=2)
    for _ in range(50):
        oa = np.stack([obs_pol.act(oo[:, k]) for k in range(cfg.n_observers)], axis=1)
        da = np.stack([drn_pol.act(od[:, k]) for k in range(cfg.n_drones)], axis=1)
        for row in oa.reshape(-1):
            assert core.observer_action_space.contains(np.int64(row))
        for row in da.reshape(-1, *core.drone_action_space.shape):
            value = row if not discrete else np.int64(row)
            assert core.drone_action_space.contains(value)
        res = core.step(oa, da)
        oo, od = res.observer_obs, res.drone_obs


def test_brake_circle_actions() -> None:
    cfg = make_config("simple_fleet_2q2o")
    core = HeMACCore(cfg, 1)
    obs = make_scripted("brake-circle", "observer", cfg, core.observer_action_space)
    drn = make_scripted("brake-circle", "drone", cfg, core.drone_action_space)
    assert obs.act(np.zeros((3, 11))).tolist() == [1, 1, 1]
    assert drn.act(np.zeros((3, 13))).tolist() == [0, 0, 0]


def test_unknown_policy_is_refused_with_suggestion() -> None:
    cfg = make_config("simple_fleet_2q2o")
    with pytest.raises(ValueError, match="did you mean 'greedy'"):
        make_scripted("gredy", "drone", cfg, HeMACCore(cfg, 1).drone_action_space)


def _scripted(name: str, episodes: int, seed: int, num_envs: int = 64) -> pd.DataFrame:
    """Self-play of a scripted 2q2o team through rpt's evaluation loop."""
    env = EnvSpec(scenario=make_config("simple_fleet_2q2o"))
    return selfplay(scripted_team(name, env), episodes, seed=seed, num_envs=num_envs)


def test_same_seed_same_episodes() -> None:
    a = _scripted("random", 20, seed=5, num_envs=7)
    assert a.equals(_scripted("random", 20, seed=5, num_envs=7))


def test_episode_seeds_do_not_depend_on_copy_count() -> None:
    # Episode j is seeded seed + j whatever the number of copies (common random numbers across methods).
    a = _scripted("brake-circle", 12, seed=9, num_envs=12)
    b = _scripted("brake-circle", 12, seed=9, num_envs=5)
    assert a.equals(b)


def test_greedy_beats_brake_circle_and_random() -> None:
    # Paired over the same 100 episodes; greedy ≈ 130, brake-circle ≈ 105, random ≈ −6 at 200 episodes.
    g, b, r = (_scripted(name, 100, seed=0) for name in ("greedy", "brake-circle", "random"))
    assert g["team_return"].mean() > r["team_return"].mean() + 50
    assert g["captures"].mean() > b["captures"].mean()
