"""Fidelity against the reference code's measured behaviour (envs/hemac/SPEC.md section 14, large-sample figures).

Every mean and share is held within 3 combined standard errors of the reference figure: our SE from our sample,
the reference's from its reported std (or, where the spec gives none, our sample's std) and its episode count.
Our samples are large (10,000 random 2q2o episodes, 2,000 brake-circle ones), so the reference's own SE is
most of each band and a change of random stream does not flip the result; these sizes run in about 10 s.

Two reference figures include the reference's carry-over of drone velocity and acceleration (and observer
heading) from one episode to the next, which SPEC.md section 13 drops: the random 2q2o episode length (32.30 ± 0.30 SE;
the spec expects about 33.1 with our reset, which is what is tested) and how the early ends split between drones
and observers. Emulating the carry-over on our core (``test_carry_over_reproduces_raw_reference_figures``,
slow) moves 0.6 ± 0.4 percentage points of ends from observers to drones, so the fast check compares the split
with the reference's shifted by that amount, its uncertainty added to the band.

Measured at the fast-tier seeds (episode j seeded j): random 2q2o −7.4 ± 0.2 (ref −6.91), length 32.8 ± 0.2,
0.21 captures, ends 44.8 % drone / 55.8 % observer; brake-circle 102 ± 1.7 (ref 97.8 ± 5.1), 1.2 % early ends.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import pytest
from oracles.hemac_episodes import EpisodeStats, run_scripted_episodes

from envs.hemac import HeMACCore, make_config
from envs.hemac.config import ScenarioConfig

DRONE_OUT_OF_MAP, DRONE_OUT_OF_AREA, OBSERVER_OUT_OF_MAP, TIME_LIMIT = 1, 2, 8, 16
#: measured effect of the reference's carry-over on the split of early ends (ours minus emulated reference)
CARRY_OVER_SPLIT_SHIFT, CARRY_OVER_SPLIT_SE = 0.006, 0.004


def mean_z(ours: np.ndarray, ref_mean: float, ref_n: int, ref_std: float | None = None) -> float:
    x = np.asarray(ours, dtype=np.float64)
    sd = x.std(ddof=1) if ref_std is None else ref_std
    return (float(x.mean()) - ref_mean) / math.sqrt(x.var(ddof=1) / len(x) + sd**2 / ref_n)


def share_z(flags: np.ndarray, ref_p: float, ref_n: int, extra_se: float = 0.0) -> float:
    q = float(np.mean(flags))
    return (q - ref_p) / math.sqrt(q * (1 - q) / len(flags) + ref_p * (1 - ref_p) / ref_n + extra_se**2)


def std_z(ours: np.ndarray, ref_std: float, ref_n: int) -> float:
    """Sample std against the reference's, with the delta-method SE of a std (our fourth moment for both)."""
    x = np.asarray(ours, dtype=np.float64)
    s = x.std(ddof=1)
    m4 = float(((x - x.mean()) ** 4).mean())
    var1 = (m4 - s**4) / (4 * s**2)
    return (s - ref_std) / math.sqrt(var1 / len(x) + var1 / ref_n)


def assert_within(z: float, what: str, k: float = 3.0) -> None:
    assert abs(z) <= k, f"{what}: z = {z:+.2f}"


# ---------------------------------------------------------------- checks, shared by the fast and the slow tier
def check_random_2q2o(s: EpisodeStats) -> None:
    # ref: 6,000 episodes, team return −6.91 (std 20.4), length 32.30 (SE 0.30; ≈ 33.1 with our reset),
    # 0.218 captures, every episode ends early: drone leaves the area 45.1 %, observer the map 54.4 %, both 0.5 %.
    assert_within(mean_z(s.team_return, -6.91, 6000, 20.4), "random 2q2o team return")
    assert_within(std_z(s.team_return, 20.4, 6000), "random 2q2o team return std")
    assert_within(mean_z(s.length, 33.1, 6000, 0.30 * math.sqrt(6000)), "random 2q2o episode length")
    assert_within(mean_z(s.captures, 0.218, 6000), "random 2q2o captures")
    er = s.end_reason
    assert not (er & TIME_LIMIT).any()
    drone, observer = (er & DRONE_OUT_OF_AREA) > 0, (er & OBSERVER_OUT_OF_MAP) > 0
    shift, extra = CARRY_OVER_SPLIT_SHIFT, CARRY_OVER_SPLIT_SE
    assert_within(share_z(drone, 0.451 - shift, 6000, extra), "random 2q2o drone-leaves-area share")
    assert_within(share_z(observer, 0.544 + shift, 6000, extra), "random 2q2o observer-leaves-map share")
    assert_within(share_z(drone & observer, 0.005, 6000), "random 2q2o both-at-once share")


def check_brake_2q2o(s: EpisodeStats) -> None:
    # ref: 200 episodes, team return 97.8 (std 71.5), 2.445 captures, 0.6 % early ends (all within 110 cycles).
    assert_within(mean_z(s.team_return, 97.8, 200, 71.5), "brake-circle 2q2o team return")
    assert_within(std_z(s.team_return, 71.5, 200), "brake-circle 2q2o team return std")
    assert_within(mean_z(s.captures, 2.445, 200), "brake-circle 2q2o captures")
    early = s.length < 600
    assert_within(share_z(early, 0.006, 200), "brake-circle 2q2o early-end share")
    assert (s.length[early] <= 110).all()  # a drone spawned at the area's edge drifts out in the wind, early on
    assert s.team_return.min() >= -10  # at worst one −10 penalty, plus 40 per capture
    full = ~early
    assert np.array_equal(s.team_return[full], 40.0 * s.captures[full])  # +10 to each of 4 agents per capture


def check_random_1q1o(s: EpisodeStats) -> None:
    # ref: 2,000 episodes, team return −14.68 (std 8.0), length 52.4, 0.110 captures.
    assert_within(mean_z(s.team_return, -14.68, 2000, 8.0), "random 1q1o team return")
    assert_within(mean_z(s.length, 52.4, 2000), "random 1q1o episode length")
    assert_within(mean_z(s.captures, 0.110, 2000), "random 1q1o captures")
    assert not (s.end_reason & TIME_LIMIT).any()


def check_brake_1q1o(s: EpisodeStats) -> None:
    # ref: 600 episodes, team return 13.87 (std 17.4), 0.695 captures.
    assert_within(mean_z(s.team_return, 13.87, 600, 17.4), "brake-circle 1q1o team return")
    assert_within(mean_z(s.captures, 0.695, 600), "brake-circle 1q1o captures")
    full = s.length == 600
    assert full.mean() >= 0.97
    assert np.array_equal(s.team_return[full], 20.0 * s.captures[full])  # +10 to each of 2 agents per capture


def check_random_continuous(s: EpisodeStats) -> None:
    # ref: 2,000 episodes, continuous drones (2q2o), team return −8.43 (std 19.0), length 36.4, 0.207 captures.
    assert_within(mean_z(s.team_return, -8.43, 2000, 19.0), "random continuous team return")
    assert_within(mean_z(s.length, 36.4, 2000), "random continuous episode length")
    assert_within(mean_z(s.captures, 0.207, 2000), "random continuous captures")


class Case(NamedTuple):
    scenario: str | ScenarioConfig
    policy: str
    episodes: int
    """fast-tier episode count (the slow tier plays 4x as many)"""
    check: Callable[[EpisodeStats], None]


CONTINUOUS = make_config("simple_fleet_2q2o", drone_discrete_actions=False)
CASES: dict[str, Case] = {
    "random_2q2o": Case("simple_fleet_2q2o", "random", 10_000, check_random_2q2o),
    "brake_2q2o": Case("simple_fleet_2q2o", "brake-circle", 2_000, check_brake_2q2o),
    "random_1q1o": Case("simple_fleet_1q1o", "random", 4_000, check_random_1q1o),
    "brake_1q1o": Case("simple_fleet_1q1o", "brake-circle", 1_000, check_brake_1q1o),
    "random_continuous": Case(CONTINUOUS, "random", 4_000, check_random_continuous),
}


@pytest.mark.parametrize("case", list(CASES))
def test_matches_reference_figures(case: str) -> None:
    scenario, policy, episodes, check = CASES[case]
    check(run_scripted_episodes(scenario, policy, episodes, seed=0))


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
def test_matches_reference_figures_on_a_second_seed_block(case: str) -> None:
    scenario, policy, episodes, check = CASES[case]
    check(run_scripted_episodes(scenario, policy, 4 * episodes, seed=1_000_000))


def _random_2q2o_with_carry_over(
    carry: bool, episodes: int, num_envs: int = 256, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Random 2q2o episodes; with ``carry``, each copy's drone velocity/acceleration and observer heading are
    restored after its reset, as the reference does. Returns (lengths, end reasons)."""
    core = HeMACCore("simple_fleet_2q2o", num_envs)
    rng = np.random.default_rng(seed)
    core.reset(seeds=[seed + k for k in range(num_envs)])
    next_seed = seed + num_envs
    lengths: list[int] = []
    reasons: list[int] = []
    while len(lengths) < episodes:
        res = core.step(rng.integers(0, 5, (num_envs, 2)), rng.integers(0, 5, (num_envs, 2)), auto_reset=False)
        done = res.terminated | res.truncated
        if not done.any():
            continue
        idx = np.flatnonzero(done)
        lengths.extend(int(v) for v in res.episode_length[idx])
        reasons.extend(int(v) for v in res.end_reason[idx])
        vel, acc, head = core.drone_vel.copy(), core.drone_acc.copy(), core.observer_heading.copy()
        seeds: list[int | None] = [None] * num_envs
        for i in idx:
            seeds[i] = next_seed
            next_seed += 1
        core.reset(seeds=seeds, mask=done)
        if carry:
            core.drone_vel[done], core.drone_acc[done], core.observer_heading[done] = vel[done], acc[done], head[done]
    return np.array(lengths[:episodes]), np.array(reasons[:episodes])


@pytest.mark.slow
def test_carry_over_reproduces_raw_reference_figures() -> None:
    # With the reference's carry-over emulated, our random 2q2o figures meet the raw reference figures
    # (length 32.30 ± 0.30 SE, ends 45.1 % drone / 54.4 % observer), and dropping it (SPEC.md section 13) lengthens
    # episodes by about 0.8 cycles. Measured: 31.60 ± 0.13 with carry-over, 32.64 ± 0.13 without.
    n = 30_000
    length_c, reason_c = _random_2q2o_with_carry_over(True, n)
    length_r, reason_r = _random_2q2o_with_carry_over(False, n)
    assert_within(mean_z(length_c, 32.30, 6000, 0.30 * math.sqrt(6000)), "length with carry-over")
    assert_within(share_z((reason_c & DRONE_OUT_OF_AREA) > 0, 0.451, 6000), "drone share with carry-over")
    assert_within(share_z((reason_c & OBSERVER_OUT_OF_MAP) > 0, 0.544, 6000), "observer share with carry-over")
    gain = length_r.mean() - length_c.mean()
    gain_se = math.hypot(length_r.std(ddof=1), length_c.std(ddof=1)) / math.sqrt(n)
    assert 0.0 < gain and abs(gain - 0.8) <= 3 * gain_se, f"carry-over effect {gain:.2f} ± {gain_se:.2f} cycles"
    shift = ((reason_r & OBSERVER_OUT_OF_MAP) > 0).mean() - ((reason_c & OBSERVER_OUT_OF_MAP) > 0).mean()
    assert abs(shift - CARRY_OVER_SPLIT_SHIFT) <= 3 * CARRY_OVER_SPLIT_SE


def test_target_moves_eight_units_per_cycle() -> None:
    core = HeMACCore(make_config("simple_fleet_2q2o", target_heading_noise=0.0), 1)
    core.reset(seeds=[1])
    core.target_pos[0, 0] = (400.0, 450.0)  # well inside the pentagon
    before = core.target_pos[0, 0].copy()
    core.step([[1, 1]], [[0, 0]], auto_reset=False)
    assert np.hypot(*(core.target_pos[0, 0] - before)) == pytest.approx(8.0, abs=1e-9)
