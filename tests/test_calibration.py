"""Calibration of the seed-level statistics behind ``rpt report``, by simulation (issue 11, items 4 and 5).

The model is the hierarchical one of a study: each training seed ``j`` of a method has an effect ``s_j ~ N(0,
SD_SEED²)``, and its episode scores are ``N(mu + s_j, SD_EPISODE²)``, here with SD_SEED 10, SD_EPISODE 80 and 200
episodes per seed. A correct nominal-95 % method covers 0.95 (rejects 0.05 under the null) up to Monte Carlo error;
with 4,000 replications that error has SD 0.0034, so the band 0.93-0.97 is six SDs wide on each side. Every
simulation draws from a fixed ``numpy.random.default_rng`` seed, so the numbers below are reproducible; the
measured values are in each test's comment.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats as st

from envs.hemac.config import make_config
from rpt_cli.report import Condition, RunInfo, build_tables, zsc_gaps
from rpt_cli.stats import (
    bootstrap_ci,
    min_detectable_difference,
    seed_paired_comparison,
    summarize,
    welch_test,
)

REPS = 4000
EPISODES = 200
SD_SEED = 10.0
SD_EPISODE = 80.0
MU = 50.0
# SD of one seed's mean over its episodes: sqrt(10² + 80² / 200) = sqrt(132) = 11.49.
SD_SEED_MEAN = math.sqrt(SD_SEED**2 + SD_EPISODE**2 / EPISODES)


def hierarchical(rng: np.random.Generator, reps: int, seeds: int, sd_seed: float = SD_SEED) -> np.ndarray:
    """Episode scores of ``reps`` simulated studies: shape (reps, seeds, EPISODES)."""
    seed_effects = rng.normal(0.0, sd_seed, size=(reps, seeds, 1))
    return MU + seed_effects + rng.normal(0.0, SD_EPISODE, size=(reps, seeds, EPISODES))


# ----------------------------------------------------------------------------------------------------------------------
# Defect 4: the interval of a method's mean over seeds


@pytest.mark.parametrize("seeds", [2, 3, 5])
def test_seed_level_interval_covers_nominal(seeds: int) -> None:
    # summarize's CI (the t interval over seed means with seeds - 1 df) covers MU in 0.954 (2 seeds), 0.952 (3),
    # 0.952 (5) of 4,000 studies.
    rng = np.random.default_rng(1000 + seeds)
    scores = hierarchical(rng, REPS, seeds)
    covered = 0
    for study in scores:
        s = summarize(list(study))
        assert s.ci_unit == "seeds" and s.ci_df == seeds - 1
        covered += s.ci_low <= MU <= s.ci_high
    coverage = covered / REPS
    assert 0.93 <= coverage <= 0.97, coverage


def test_percentile_bootstrap_over_two_seeds_undercovers() -> None:
    # The check above can fail: the percentile bootstrap of the two seed means (the old seed-level interval) covers
    # MU in only 0.49 of 1,000 studies (the interval is at most [min, max] of two values).
    rng = np.random.default_rng(7)
    means = hierarchical(rng, 1000, 2).mean(axis=-1)
    intervals = [bootstrap_ci(m, n_boot=500, seed=k) for k, m in enumerate(means)]
    coverage = np.mean([lo <= MU <= hi for lo, hi in intervals])
    assert coverage < 0.8, coverage


# ----------------------------------------------------------------------------------------------------------------------
# Defect 5: a method against a one-seed reference (scripted baseline or partner run) on common episodes


def method_vs_baseline(rng: np.random.Generator, seeds: int, true_diff: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(method scores (REPS, seeds, EPISODES), baseline scores (REPS, EPISODES)) on common episodes.

    Episode i has a difficulty ``c_i ~ N(0, 80²)`` shared by both teams (common random numbers). The baseline's
    score on it is ``c_i``: a fixed reference once the episode is drawn (a scripted team is deterministic given
    the episode seed). The method's is ``c_i + true_diff + s_j + e_ji`` with seed effects SD 10 and episode noise
    SD 80.
    """
    difficulty = rng.normal(0.0, 80.0, size=(REPS, 1, EPISODES))
    seed_effects = rng.normal(0.0, SD_SEED, size=(REPS, seeds, 1))
    method = difficulty + true_diff + seed_effects + rng.normal(0.0, SD_EPISODE, size=(REPS, seeds, EPISODES))
    return method, difficulty[:, 0, :]


@pytest.mark.parametrize("seeds", [2, 5])
def test_method_vs_baseline_keeps_its_level(seeds: int) -> None:
    # Per-seed differences on the common episodes, one-sample t over seeds (what report.py does with >= 2 seeds):
    # rejects a true difference of 0 in 0.055 (2 seeds) / 0.050 (5 seeds) of 4,000 studies at alpha 0.05, and its
    # interval covers 0 in 0.945 / 0.951. The old analysis, a paired t over the 200 seed-averaged episodes, rejects
    # in 0.35 / 0.34 of the same studies: it leaves the between-seed variance out.
    rng = np.random.default_rng(2000 + seeds)
    method, baseline = method_vs_baseline(rng, seeds)
    diffs = (method - baseline[:, None, :]).mean(axis=-1)  # (REPS, seeds): per seed, mean over common episodes
    results = [seed_paired_comparison(d) for d in diffs]
    assert all(r.df == seeds - 1 for r in results)
    rejection = np.mean([r.p < 0.05 for r in results])
    coverage = np.mean([r.ci_low <= 0.0 <= r.ci_high for r in results])
    assert 0.03 <= rejection <= 0.06, rejection
    assert 0.93 <= coverage <= 0.97, coverage

    # The old episode-level analysis, vectorised here only as a contrast.
    d_ep = method.mean(axis=1) - baseline  # (REPS, EPISODES)
    t_old = d_ep.mean(axis=1) / (d_ep.std(axis=1, ddof=1) / math.sqrt(EPISODES))
    old_rejection = np.mean(2 * st.t.sf(np.abs(t_old), EPISODES - 1) < 0.05)
    assert old_rejection > 0.2, old_rejection


@pytest.mark.parametrize("seeds", [2, 3, 5])
def test_mde_is_detected_with_80_percent_power(seeds: int) -> None:
    # A true difference equal to the design's MDE (from the true SE: sqrt(132 / seeds); MDE 132.7, 37.5 and 19.3
    # at 2, 3 and 5 seeds) is detected in 0.804, 0.803 and 0.808 of 4,000 studies.
    se = SD_SEED_MEAN / math.sqrt(seeds)
    mde = min_detectable_difference(se, seeds - 1)
    rng = np.random.default_rng(3000 + seeds)
    diffs = rng.normal(mde, SD_SEED_MEAN, size=(REPS, seeds))
    power = np.mean([seed_paired_comparison(d).p < 0.05 for d in diffs])
    assert 0.77 <= power <= 0.83, power


# ----------------------------------------------------------------------------------------------------------------------
# Two methods' seed means: Welch


@pytest.mark.parametrize(("seeds_a", "seeds_b"), [(2, 2), (3, 3), (5, 5)])
def test_welch_keeps_its_level(seeds_a: int, seeds_b: int) -> None:
    # Equal designs, equal seed SD, no true difference: Welch rejects in 0.029 (2 vs 2), 0.034 (3 vs 3), 0.047 (5
    # vs 5) of 4,000 studies (conservative at 2 seeds each) and its interval covers 0 in 0.971, 0.967, 0.953.
    rng = np.random.default_rng(4000 + 10 * seeds_a + seeds_b)
    a = hierarchical(rng, REPS, seeds_a).mean(axis=-1)
    b = hierarchical(rng, REPS, seeds_b).mean(axis=-1)
    results = [welch_test(x, y) for x, y in zip(a, b, strict=True)]
    rejection = np.mean([r.p < 0.05 for r in results])
    coverage = np.mean([r.ci_low <= 0.0 <= r.ci_high for r in results])
    assert rejection <= 0.06, rejection
    assert 0.94 <= coverage <= 0.99, coverage


@pytest.mark.parametrize(("seeds_a", "sd_a", "seeds_b", "sd_b"), [(2, 10.0, 5, 10.0), (3, 30.0, 5, 10.0)])
def test_welch_unbalanced_is_near_its_level(seeds_a: int, sd_a: float, seeds_b: int, sd_b: float) -> None:
    # Unbalanced designs are where the Welch-Satterthwaite df is an approximation: 0.065 (2 vs 5 seeds) and 0.065
    # (3 seeds with seed SD 30 vs 5 with 10) of 4,000 studies. Near 0.05, not exact; the bound says how near.
    rng = np.random.default_rng(5000 + 10 * seeds_a + seeds_b)
    a = hierarchical(rng, REPS, seeds_a, sd_seed=sd_a).mean(axis=-1)
    b = hierarchical(rng, REPS, seeds_b, sd_seed=sd_b).mean(axis=-1)
    rejection = np.mean([welch_test(x, y).p < 0.05 for x, y in zip(a, b, strict=True)])
    assert rejection <= 0.08, rejection


# ----------------------------------------------------------------------------------------------------------------------
# report.py runs the calibrated functions on the right numbers


SCENARIO = make_config("simple_fleet_2q2o")


def _frame(scores: np.ndarray, first_seed: int = 0) -> pd.DataFrame:
    n = len(scores)
    return pd.DataFrame({"episode": range(n), "episode_seed": range(first_seed, first_seed + n),
                         "swapped_slot": ["drone_0"] * n, "team_return": scores})  # fmt: skip


def _condition(kind: str, runs: list[tuple[str, int, pd.DataFrame]]) -> Condition:
    cond = Condition(kind, "ddqn" if kind == "zsc" else None, "all" if kind == "zsc" else None, False)
    for method, seed, df in runs:
        info = RunInfo(Path(f"/runs/{method}_{seed}"), method, seed, SCENARIO, {"timesteps": 10}, {})
        cond.runs.append((info, df, {"seed": 0, "episodes": len(df), "_path": f"{method}{seed}"}))
    return cond


def test_report_uses_the_calibrated_tests_on_simulated_studies() -> None:
    rng = np.random.default_rng(6000)
    for _ in range(10):
        ippo = hierarchical(rng, 1, 3)[0, :, :40]  # 3 seeds, episode seeds 0..39
        rpt = hierarchical(rng, 1, 2)[0, :, :40]
        zsc = ippo - rng.normal(5.0, 20.0, size=ippo.shape)
        base = rng.normal(MU, 30.0, size=50)  # played on episode seeds 0..49: 40 in common
        runs = [("ippo", j, _frame(ippo[j])) for j in range(3)] + [("rpt", j, _frame(rpt[j])) for j in range(2)]
        sp = _condition("selfplay", runs)
        zc = _condition("zsc", [("ippo", j, _frame(zsc[j])) for j in range(3)])
        _, comps = build_tables([sp], {0: {"scripted:greedy": _frame(base)}})
        c = comps.set_index(["a", "b"])
        # method (3 seeds) vs baseline: per-seed differences over the 40 common episodes
        expected = seed_paired_comparison((ippo - base[None, :40]).mean(axis=1))
        row = c.loc[("ippo", "scripted:greedy")]
        assert (row["unit"], row["n"], row["df"], row["episodes"]) == ("seeds", 3, 2.0, 40)
        assert row["p"] == pytest.approx(expected.p) and row["mde"] == pytest.approx(expected.mde)
        # two methods with >= 2 seeds: Welch on seed means
        welch = welch_test(ippo.mean(axis=1), rpt.mean(axis=1))
        row = c.loc[("ippo", "rpt")]
        assert (row["unit"], row["n"]) == ("seeds", 5)
        assert row["p"] == pytest.approx(welch.p) and row["df"] == pytest.approx(welch.df)
        assert (row["ci_low"], row["ci_high"]) == pytest.approx((welch.ci_low, welch.ci_high))
        # ZSC gap: paired by seed
        gap = zsc_gaps([sp, zc], {}).set_index("label").loc["ippo"]
        expected_gap = seed_paired_comparison((zsc - ippo).mean(axis=1))
        assert (gap["unit"], gap["df"]) == ("seeds", 2.0)
        assert gap["p"] == pytest.approx(expected_gap.p) and gap["gap"] == pytest.approx(expected_gap.mean_diff)


def _crossplay_matrix(rng: np.random.Generator, n: int, sd_host: float, sd_guest: float, sd_pair: float,
                      self_bonus: float) -> np.ndarray:  # fmt: skip
    """Rows guests, columns hosts: mu 0, host and guest effects, pair noise; the diagonal gets ``self_bonus``."""
    host, guest = rng.normal(0, sd_host, n), rng.normal(0, sd_guest, n)
    m = guest[:, None] + host[None, :] + rng.normal(0, sd_pair, (n, n))
    m[np.diag_indices(n)] += self_bonus
    return m


@pytest.mark.parametrize(("n", "sd_host", "sd_guest", "sd_pair"), [(3, 0, 1, 0.3), (5, 0, 1, 0.3), (5, 1, 1, 0.3),
                                                                    (5, 0.2, 0.2, 1)])  # fmt: skip
def test_crossplay_jackknife_covers(n: int, sd_host: float, sd_guest: float, sd_pair: float) -> None:
    """The seed-level jackknife intervals of cross-play and of its gap to self-play cover at least nominally
    (measured, 2,000 replications: 0.949-0.987 for cross-play, 0.960-0.976 for the gap), where a t interval over
    the hosts' means misses badly when guests differ (0.83 with 3 seeds, 0.53 with 5)."""
    from rpt_cli.stats import crossplay_jackknife, t_interval

    rng = np.random.default_rng(11)
    reps, cross, gap, hosts = 2000, 0, 0, 0
    for _ in range(reps):
        m = _crossplay_matrix(rng, n, sd_host, sd_guest, sd_pair, self_bonus=0.5)
        est = crossplay_jackknife(m)
        cross += est.cross_play_ci[0] <= 0.0 <= est.cross_play_ci[1]
        gap += est.gap_ci[0] <= -0.5 <= est.gap_ci[1]
        lo, hi = t_interval([np.delete(m[:, h], h).mean() for h in range(n)])
        hosts += lo <= 0.0 <= hi
    assert 0.93 <= cross / reps <= 0.995 and 0.93 <= gap / reps <= 0.995, (cross / reps, gap / reps)
    if sd_host == 0:
        assert hosts / reps < 0.9  # the naive interval ignores that every host mean shares the guests


def test_crossplay_jackknife_against_hand_computed_values() -> None:
    from rpt_cli.stats import crossplay_jackknife

    m = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 10.0]])
    est = crossplay_jackknife(m)
    # Off-diagonal 2, 3, 4, 6, 7, 8: mean 5; diagonal 1, 5, 10: mean 16/3; gap -1/3.
    assert est.cross_play == pytest.approx(5.0) and est.self_play == pytest.approx(16 / 3)
    assert est.gap == pytest.approx(-1 / 3)
    # Leave out seed 0: [[5, 6], [8, 10]] -> cross 7, gap 7 - 7.5 = -0.5; seed 1: [[1, 3], [7, 10]] -> 5, -0.5;
    # seed 2: [[1, 2], [4, 5]] -> 3, 0.
    loo_cross, loo_gap = np.array([7.0, 5.0, 3.0]), np.array([-0.5, -0.5, 0.0])
    se_cross = math.sqrt(2 / 3 * ((loo_cross - loo_cross.mean()) ** 2).sum())
    se_gap = math.sqrt(2 / 3 * ((loo_gap - loo_gap.mean()) ** 2).sum())
    assert est.cross_play_se == pytest.approx(se_cross) and est.gap_se == pytest.approx(se_gap)
    half = st.t.ppf(0.975, 2) * se_cross
    assert est.cross_play_ci == pytest.approx((5.0 - half, 5.0 + half)) and est.df == 2
    with pytest.raises(ValueError, match="at least 3 seeds"):
        crossplay_jackknife(m[:2, :2])
