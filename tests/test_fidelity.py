"""Fidelity against the reference code's measured behaviour (spec section 14), over fixed episode seeds.

Each check compares our mean with the reference's within 3 combined standard errors, where the reference's
standard error comes from its reported std and episode count. Figures at seeds 0..199 (recorded in the README):
random −5.7 ± 20.2 (ref −6.5 ± 20.9), length 34.5 (ref 29.2, z ≈ 2.3); brake-circle 105.2 ± 81.3 (ref 115.2 ±
70.5 over 50 episodes), 99.5 % full-length episodes, 2.63 captures (ref 2.88).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from envs.hemac.episodes import run_scripted_episodes


def consistent(ours: np.ndarray, ref_mean: float, ref_std: float, ref_n: int, k: float = 3.0) -> bool:
    se = math.sqrt(ours.var(ddof=1) / len(ours) + ref_std**2 / ref_n)
    return abs(float(ours.mean()) - ref_mean) <= k * se


@pytest.fixture(scope="module")
def random_stats():  # type: ignore[no-untyped-def]
    return run_scripted_episodes("simple_fleet_2q2o", "random", 200, seed=0)


@pytest.fixture(scope="module")
def brake_stats():  # type: ignore[no-untyped-def]
    return run_scripted_episodes("simple_fleet_2q2o", "brake-circle", 200, seed=0)


def test_random_team_return_matches_reference(random_stats) -> None:  # type: ignore[no-untyped-def]
    assert consistent(random_stats.team_return, -6.5, 20.9, 200)
    assert 15.0 < random_stats.team_return.std() < 27.0


def test_random_episode_length_matches_reference(random_stats) -> None:  # type: ignore[no-untyped-def]
    assert consistent(random_stats.length.astype(float), 29.2, 20.5, 200)
    # Every random episode ends early (a drone leaves the search area or an observer leaves the map).
    assert (random_stats.end_reason != 16).mean() >= 0.97
    assert 0.1 < random_stats.captures.mean() < 0.4  # ref 0.205


def test_brake_circle_matches_reference(brake_stats) -> None:  # type: ignore[no-untyped-def]
    assert consistent(brake_stats.team_return, 115.2, 70.5, 50)
    assert (brake_stats.length == 600).mean() >= 0.97
    assert consistent(brake_stats.captures.astype(float), 2.88, math.sqrt(2.88), 50)
    assert brake_stats.team_return.min() >= -10  # at worst one −10 penalty, plus 40 per capture
    # Team return gains 40 per capture (+10 to each of 4 agents).
    full = brake_stats.length == 600
    assert np.array_equal(brake_stats.team_return[full], 40.0 * brake_stats.captures[full])


def test_target_moves_eight_units_per_cycle() -> None:
    from envs.hemac import HeMACCore, make_config

    core = HeMACCore(make_config("simple_fleet_2q2o", target_heading_noise=0.0), 1)
    core.reset(seeds=[1])
    core.target_pos[0, 0] = (400.0, 450.0)  # well inside the pentagon
    before = core.target_pos[0, 0].copy()
    core.step([[1, 1]], [[0, 0]], auto_reset=False)
    assert np.hypot(*(core.target_pos[0, 0] - before)) == pytest.approx(8.0, abs=1e-9)
