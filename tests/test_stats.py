"""Tests of rpt_cli.stats against values worked out by hand (the arithmetic is in the comments)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats as st

from rpt_cli import stats as S
from rpt_cli.stats import (
    PairedResult,
    SeedPairedResult,
    Summary,
    UnpairedResult,
    bootstrap_ci,
    cohens_label,
    hierarchical_bootstrap_ci,
    holm,
    iqm,
    min_detectable_difference,
    paired_comparison,
    seed_comparison,
    seed_paired_comparison,
    summarize,
    t_interval,
    welch_df,
)

# ----------------------------------------------------------------------------------------------------------------------
# iqm


def test_iqm_of_one_to_eight() -> None:
    # n = 8: int(0.25 * 8) = 2 dropped at each end -> mean(3, 4, 5, 6) = 18 / 4 = 4.5
    assert iqm([1, 2, 3, 4, 5, 6, 7, 8]) == 4.5
    assert iqm([8, 1, 7, 2, 6, 3, 5, 4]) == 4.5  # order does not matter


def test_iqm_of_four_values_drops_one_each_side() -> None:
    # n = 4: int(1.0) = 1 dropped at each end -> mean(2, 3) = 2.5 (the outlier 100 has no influence)
    assert iqm([100, 1, 3, 2]) == 2.5


def test_iqm_small_samples_keep_everything() -> None:
    # n = 3: int(0.75) = 0 -> plain mean (1 + 2 + 6) / 3 = 3;  n = 1 -> the value itself
    assert iqm([1, 2, 6]) == 3.0
    assert iqm([7.5]) == 7.5


def test_iqm_empty_raises() -> None:
    with pytest.raises(ValueError, match="empty"):
        iqm([])


def test_iqm_rejects_nan_and_2d() -> None:
    with pytest.raises(ValueError, match="non-finite"):
        iqm([1.0, math.nan])
    with pytest.raises(ValueError, match="1-D"):
        iqm([[1.0, 2.0], [3.0, 4.0]])


# ----------------------------------------------------------------------------------------------------------------------
# bootstrap_ci


def test_bootstrap_two_points() -> None:
    # Resamples of [0, 1] of size 2: {0,0} p=1/4 -> mean 0, {0,1}/{1,0} p=1/2 -> 0.5, {1,1} p=1/4 -> 1.
    # P(mean = 0) = 0.25 > 0.025 and P(mean = 1) = 0.25 > 0.025, so the 2.5% / 97.5% quantiles are 0 and 1.
    assert bootstrap_ci([0, 1]) == (0.0, 1.0)


def test_bootstrap_constant_sample_is_exact() -> None:
    # Every resample of a constant sample has mean c; 0.1 is not exactly representable, so this also checks that
    # round-off in the resample means (0.1 + 0.1 + 0.1 != 0.3) does not leak into the bounds.
    assert bootstrap_ci([0.1] * 7) == (0.1, 0.1)
    assert bootstrap_ci([3.0, 3.0]) == (3.0, 3.0)


def test_bootstrap_single_value() -> None:
    assert bootstrap_ci([4.25]) == (4.25, 4.25)


def test_bootstrap_determinism() -> None:
    x = np.random.default_rng(123).normal(size=25)
    assert bootstrap_ci(x, seed=5) == bootstrap_ci(x, seed=5)
    assert bootstrap_ci(x, seed=5) != bootstrap_ci(x, seed=6)


def test_bootstrap_bounds_ordered_and_inside_range() -> None:
    x = np.random.default_rng(1).exponential(size=40)
    lo, hi = bootstrap_ci(x, n_boot=2000)
    assert x.min() <= lo < x.mean() < hi <= x.max()
    # a wider confidence level gives a wider (or equal) interval with the same resamples
    lo99, hi99 = bootstrap_ci(x, n_boot=2000, confidence=0.99)
    assert lo99 <= lo and hi <= hi99


def test_bootstrap_does_not_depend_on_chunking(monkeypatch: pytest.MonkeyPatch) -> None:
    x = np.random.default_rng(2).normal(size=9)
    whole = bootstrap_ci(x, n_boot=1000, seed=3)
    monkeypatch.setattr(S, "_CHUNK_ELEMENTS", 20)  # 20 // 9 = 2 resamples per chunk
    assert bootstrap_ci(x, n_boot=1000, seed=3) == whole


def test_bootstrap_coverage() -> None:
    # 200 samples of N(0, 1) of size 30: the 95% percentile CI should contain 0 about 93-95% of the time; the binomial
    # sd of the hit rate is sqrt(0.95 * 0.05 / 200) ~ 1.5%, so [88%, 99%] is a wide, stable band.
    rng = np.random.default_rng(2024)
    hits = 0
    for k in range(200):
        lo, hi = bootstrap_ci(rng.normal(size=30), n_boot=2000, seed=k)
        hits += lo <= 0.0 <= hi
    assert 0.88 <= hits / 200 <= 0.99


@pytest.mark.parametrize("kwargs", [{"n_boot": 0}, {"confidence": 1.0}, {"confidence": 0.0}, {"n_boot": 2.5}])
def test_bootstrap_bad_arguments(kwargs: dict[str, float]) -> None:
    with pytest.raises(ValueError, match=r"n_boot|confidence"):
        bootstrap_ci([1.0, 2.0], **kwargs)  # type: ignore[arg-type]


def test_bootstrap_empty_raises() -> None:
    with pytest.raises(ValueError, match="empty"):
        bootstrap_ci([])


# ----------------------------------------------------------------------------------------------------------------------
# hierarchical_bootstrap_ci


def test_hierarchical_one_group_equals_bootstrap() -> None:
    x = np.random.default_rng(7).normal(size=15)
    for seed in (0, 1, 42):
        assert hierarchical_bootstrap_ci([x], n_boot=3000, seed=seed) == bootstrap_ci(x, n_boot=3000, seed=seed)


def test_hierarchical_identical_constant_groups() -> None:
    assert hierarchical_bootstrap_ci([[2.5, 2.5, 2.5], [2.5], [2.5, 2.5]]) == (2.5, 2.5)
    assert hierarchical_bootstrap_ci([[0.1] * 3, [0.1] * 4]) == (0.1, 0.1)


def test_hierarchical_between_group_only() -> None:
    # Groups [0, 0] and [1, 1]: a resampled group mean is exactly its constant, so a replicate is the mean of two
    # draws from {0, 1}: 0 (1/4), 0.5 (1/2), 1 (1/4) -> 95% CI (0, 1), as for bootstrap_ci([0, 1]).
    assert hierarchical_bootstrap_ci([[0, 0], [1, 1]]) == (0.0, 1.0)


def test_hierarchical_replicates_unequal_sizes() -> None:
    # Groups A = [0, 1] and B = [4]. A resampled mean of A is 0 (1/4), 0.5 (1/2), 1 (1/4): mean 0.5, variance 1/8.
    # B always gives 4. A replicate is (X1 + X2) / 2 with X = A-resample or 4, each with probability 1/2:
    #   support: both A -> {0, .25, .5, .75, 1}; one each -> (a + 4)/2 in {2, 2.25, 2.5}; both B -> 4
    #   E[X] = 0.5 * 0.5 + 0.5 * 4 = 2.25
    #   E[X²] = 0.5 * (1/8 + 0.25) + 0.5 * 16 = 8.1875 -> Var X = 8.1875 - 2.25² = 3.125 -> Var = 3.125 / 2 = 1.5625
    # B is padded to width 2: an unmasked pad would make B read (4 + 4) / 1 = 8, a mean over the padded width
    # (4 + 0) / 2 = 2; either puts values such as 6 or 1.5 outside the support.
    reps = S._hierarchical_boot_means([np.array([0.0, 1.0]), np.array([4.0])], 20_000, seed=0)
    assert set(np.unique(reps)) <= {0.0, 0.25, 0.5, 0.75, 1.0, 2.0, 2.25, 2.5, 4.0}
    assert reps.mean() == pytest.approx(2.25, abs=0.04)  # sd of the mean ~ 1.25 / sqrt(20000) ~ 0.009
    assert reps.var() == pytest.approx(1.5625, rel=0.05)


def test_hierarchical_does_not_depend_on_chunking(monkeypatch: pytest.MonkeyPatch) -> None:
    groups = [np.arange(5.0), np.arange(3.0) * 2, np.array([1.0, 9.0])]
    whole = hierarchical_bootstrap_ci(groups, n_boot=500, seed=11)
    monkeypatch.setattr(S, "_CHUNK_ELEMENTS", 31)  # 31 // (3 * 5) = 2 replicates per chunk
    assert hierarchical_bootstrap_ci(groups, n_boot=500, seed=11) == whole


def test_hierarchical_is_wider_than_pooled_for_clustered_data() -> None:
    # Strong seed effect: pooling the 60 episodes as if independent understates the uncertainty.
    rng = np.random.default_rng(3)
    groups = [rng.normal(loc=mu, scale=0.1, size=20) for mu in (0.0, 1.0, 2.0)]
    lo_h, hi_h = hierarchical_bootstrap_ci(groups, n_boot=2000)
    lo_p, hi_p = bootstrap_ci(np.concatenate(groups), n_boot=2000)
    assert hi_h - lo_h > 2 * (hi_p - lo_p)


def test_hierarchical_errors() -> None:
    with pytest.raises(ValueError, match="empty"):
        hierarchical_bootstrap_ci([])
    with pytest.raises(ValueError, match=r"groups\[1\] is empty"):
        hierarchical_bootstrap_ci([[1.0], []])
    with pytest.raises(ValueError, match="scalar"):
        hierarchical_bootstrap_ci([1.0, 2.0])  # a flat sample instead of a list of groups


# ----------------------------------------------------------------------------------------------------------------------
# summarize


def test_summarize_two_groups() -> None:
    s = summarize([[1, 2, 3], [4, 5, 6]])
    assert isinstance(s, Summary)
    assert (s.seeds, s.episodes) == (2, 6)
    # group means 2 and 5 -> mean 3.5
    assert s.mean == 3.5
    # pooled 1..6: mean 3.5, squared deviations 6.25 + 2.25 + 0.25 (twice) = 17.5, / 5 = 3.5 -> std sqrt(3.5)
    assert s.std == pytest.approx(math.sqrt(3.5))
    assert s.std == pytest.approx(1.8708287)
    # std([2, 5], ddof=1) = sqrt((1.5² + 1.5²) / 1) = sqrt(4.5) -> / sqrt(2) = sqrt(2.25) = 1.5
    assert s.se == pytest.approx(1.5)
    # median of 1..6 = (3 + 4) / 2; iqm: int(0.25 * 6) = 1 dropped each side -> mean(2, 3, 4, 5) = 3.5
    assert s.median == 3.5
    assert s.iqm_episodes == 3.5
    # iqm of the 2 group means: int(0.5) = 0 dropped -> mean(2, 5) = 3.5
    assert s.iqm_seeds == 3.5
    # Two seeds: the t interval over the seed means, 3.5 ± t(0.975, df=1) * 1.5 = 3.5 ± 12.7062 * 1.5 = 3.5 ± 19.059;
    # wider than the data (with 2 seeds that is what 95 % takes), where the bootstrap would give (1.5, 5.5).
    half = st.t.ppf(0.975, 1) * 1.5
    assert half == pytest.approx(19.0593, abs=1e-4)
    assert (s.ci_low, s.ci_high) == pytest.approx((3.5 - half, 3.5 + half))
    assert (s.ci_unit, s.ci_df) == ("seeds", 1.0)


def test_summarize_single_group() -> None:
    s = summarize([[2, 4, 6, 8]])
    assert (s.seeds, s.episodes) == (1, 4)
    assert s.mean == 5.0
    # deviations ±1, ±3 -> (9 + 1 + 1 + 9) / 3 = 20/3 -> std sqrt(20/3); se = std / sqrt(4) = sqrt(20/3) / 2
    assert s.std == pytest.approx(math.sqrt(20 / 3))
    assert s.se == pytest.approx(math.sqrt(20 / 3) / 2)
    assert s.iqm_seeds == 5.0
    assert s.iqm_episodes == 5.0  # mean(4, 6)
    # One seed: the t interval over that run's episodes, labelled as such (the report's, for the same episodes):
    # 5 -/+ t_{3, 0.975} * sqrt(20/3) / 2 = 5 -/+ 3.182446 * 1.290994.
    half = 3.1824463052842638 * math.sqrt(20 / 3) / 2
    assert s.ci_low == pytest.approx(5 - half, rel=1e-12) and s.ci_high == pytest.approx(5 + half, rel=1e-12)
    assert s.ci_unit == "episodes" and s.ci_df == 3.0


def test_summarize_three_seeds_t_interval() -> None:
    # seed means 1, 2, 6: mean 3, sd sqrt((4 + 1 + 9) / 2) = sqrt(7), se sqrt(7/3); t(0.975, 2) = 4.302653
    s = summarize([[1.0, 1.0], [2.0], [5.0, 7.0]])
    se = math.sqrt(7 / 3)
    assert s.se == pytest.approx(se)
    assert (s.ci_low, s.ci_high) == pytest.approx((3 - 4.302653 * se, 3 + 4.302653 * se), rel=1e-6)
    assert s.ci_df == 2.0
    # identical seed means: no variance seen, which is not certainty: no interval without bounds, the bounded one
    # with them (2 draws: q = 1 - 0.025 ** 0.5 = 0.841886)
    c = summarize([[1.0, 3.0], [2.0, 2.0]])
    assert math.isnan(c.ci_low) and math.isnan(c.ci_high)
    c = summarize([[1.0, 3.0], [2.0, 2.0]], bounds=(0.0, 4.0))
    assert (c.ci_low, c.ci_high) == pytest.approx((2.0 - 2.0 * 0.841886, 2.0 + 2.0 * 0.841886), rel=1e-6)


def test_summarize_weights_seeds_equally() -> None:
    # seed means 0 (one episode) and 10 (three episodes): mean of means 5, whereas the pooled mean would be 7.5
    s = summarize([[0.0], [10.0, 10.0, 10.0]])
    assert s.mean == 5.0
    assert s.median == 10.0
    # se over seeds: std([0, 10], ddof=1) = sqrt(50) -> / sqrt(2) = 5
    assert s.se == pytest.approx(5.0)


def test_summarize_single_episode() -> None:
    s = summarize([[3.0]])
    assert (s.seeds, s.episodes, s.mean, s.median) == (1, 1, 3.0, 3.0)
    assert math.isnan(s.std) and math.isnan(s.se)
    # No spread seen is no certainty: no interval, never a zero-width one.
    assert math.isnan(s.ci_low) and math.isnan(s.ci_high) and s.ci_df is None


def test_summarize_as_dict() -> None:
    d = summarize([[1, 2, 3], [4, 5, 6]]).as_dict()
    assert list(d) == [
        "seeds",
        "episodes",
        "mean",
        "std",
        "se",
        "ci_low",
        "ci_high",
        "iqm_seeds",
        "iqm_episodes",
        "median",
        "ci_unit",
        "ci_df",
    ]
    assert d["seeds"] == 2 and d["mean"] == 3.5 and d["ci_unit"] == "seeds"


def test_summarize_errors() -> None:
    with pytest.raises(ValueError, match="empty"):
        summarize([])
    with pytest.raises(ValueError, match="empty"):
        summarize([[1.0, 2.0], []])


# ----------------------------------------------------------------------------------------------------------------------
# paired_comparison


def test_paired_by_hand() -> None:
    r = paired_comparison([1, 2, 3, 4], [0, 0, 0, 0])
    assert isinstance(r, PairedResult)
    assert (r.n, r.mean_a, r.mean_b, r.mean_diff) == (4, 2.5, 0.0, 2.5)
    # diff = 1..4: squared deviations 2.25 + 0.25 + 0.25 + 2.25 = 5 -> var 5/3 -> sd 1.2909944
    sd = math.sqrt(5 / 3)
    # t = mean / (sd / sqrt(4)) = 2.5 / 0.6454972 = 3.8729833 = sqrt(15)
    assert r.t == pytest.approx(2.5 / (sd / 2))
    assert r.t == pytest.approx(math.sqrt(15))
    assert r.p_t == pytest.approx(2 * st.t.sf(math.sqrt(15), df=3))
    # d_z = 2.5 / 1.2909944 = 1.9364917
    assert r.d_z == pytest.approx(1.9364917)
    # Wilcoxon: all 4 differences positive -> W- = 0; exact P(W- = 0) = 1 / 2^4 -> two-sided 2/16 = 0.125
    assert r.p_wilcoxon == pytest.approx(0.125)
    # t interval: 2.5 ± t(0.975, 3) * 0.6454972 = 2.5 ± 3.182446 * 0.6454972 = 2.5 ± 2.054260
    assert (r.df, r.se) == (3.0, pytest.approx(sd / 2))
    assert (r.ci_low, r.ci_high) == pytest.approx((2.5 - 2.054260, 2.5 + 2.054260), rel=1e-6)
    assert r.mde == pytest.approx(min_detectable_difference(sd / 2, 3))


def test_paired_sign_flips() -> None:
    r = paired_comparison([0, 0, 0, 0], [1, 2, 3, 4])
    assert r.mean_diff == -2.5
    assert r.t == pytest.approx(-math.sqrt(15))
    assert r.d_z == pytest.approx(-1.9364917)
    assert r.ci_high < 0


def test_paired_all_zero_differences() -> None:
    r = paired_comparison([1.5, 2.0, 3.0], [1.5, 2.0, 3.0])
    assert (r.mean_diff, r.t, r.p_t, r.p_wilcoxon, r.d_z) == (0.0, 0.0, 1.0, 1.0, 0.0)
    assert (r.ci_low, r.ci_high) == (0.0, 0.0)


def test_paired_constant_nonzero_difference() -> None:
    # diff = [1, 1, 1]: no spread -> t = d_z = +inf, p_t = 0; Wilcoxon exact: 2 * 1/2^3 = 0.25
    r = paired_comparison([2, 3, 4], [1, 2, 3])
    assert r.t == math.inf and r.d_z == math.inf and r.p_t == 0.0
    assert r.p_wilcoxon == pytest.approx(0.25)
    assert (r.ci_low, r.ci_high) == (1.0, 1.0)


def test_paired_with_some_zero_differences_does_not_warn() -> None:
    # zero differences are dropped by the Wilcoxon test; older scipy warns about it, which must not escape
    r = paired_comparison([1, 2, 3, 4, 5, 6], [1, 2, 2, 3, 3, 4])
    assert 0.0 < r.p_wilcoxon <= 1.0
    assert r.mean_diff == pytest.approx(1.0)  # diffs 0, 0, 1, 1, 2, 2


def test_paired_as_dict() -> None:
    d = paired_comparison([1, 2, 3, 4], [0, 0, 0, 0]).as_dict()
    assert set(d) == {"n", "mean_a", "mean_b", "mean_diff", "ci_low", "ci_high", "t", "p_t", "p_wilcoxon", "d_z",
                      "df", "se", "mde"}  # fmt: skip


def test_paired_matches_scipy_ttest_rel() -> None:
    rng = np.random.default_rng(4)
    a, b = rng.normal(size=40), rng.normal(size=40)
    r = paired_comparison(a, b)
    ref = st.ttest_rel(a, b)
    assert r.t == pytest.approx(float(ref.statistic)) and r.p_t == pytest.approx(float(ref.pvalue))
    lo, hi = ref.confidence_interval(0.95)
    assert (r.ci_low, r.ci_high) == pytest.approx((float(lo), float(hi)))


def test_paired_errors() -> None:
    with pytest.raises(ValueError, match="same length"):
        paired_comparison([1, 2, 3], [1, 2])
    with pytest.raises(ValueError, match="at least 2"):
        paired_comparison([1], [2])
    with pytest.raises(ValueError, match="empty"):
        paired_comparison([], [])


# ----------------------------------------------------------------------------------------------------------------------
# seed_comparison


def test_welch_by_hand() -> None:
    r = seed_comparison([1, 2, 3], [4, 5, 6, 7])
    assert isinstance(r, UnpairedResult)
    assert (r.n_a, r.n_b, r.mean_a, r.mean_b, r.diff) == (3, 4, 2.0, 5.5, -3.5)
    # var_a = (1 + 0 + 1) / 2 = 1; var_b = (2.25 + 0.25 + 0.25 + 2.25) / 3 = 5/3 = 1.6667
    # se² = 1/3 + (5/3)/4 = 4/12 + 5/12 = 0.75 -> t = -3.5 / sqrt(0.75) = -4.0414519
    assert r.welch_t == pytest.approx(-3.5 / math.sqrt(1 / 3 + (5 / 3) / 4))
    assert r.welch_t == pytest.approx(-4.0414519)
    # Welch-Satterthwaite: df = se⁴ / ((1/3)² / 2 + (5/12)² / 3) = 0.5625 / (1/18 + 25/432) = 0.5625 * 432 / 49
    #                         = 243 / 49 = 4.959
    df = 0.5625 / ((1 / 3) ** 2 / 2 + (5 / 12) ** 2 / 3)
    assert df == pytest.approx(243 / 49)
    assert r.p_welch == pytest.approx(2 * st.t.sf(abs(r.welch_t), df))
    # Mann-Whitney: every a is below every b -> U_a = 0; exact two-sided p = 2 * 1 / C(7, 3) = 2 / 35
    assert r.mwu_u == 0.0
    assert r.p_mwu == pytest.approx(2 / 35)
    # Hedges: s_p² = (2 * 1 + 3 * 5/3) / (3 + 4 - 2) = 7/5 -> d = -3.5 / sqrt(1.4) = -2.9580399
    #         J = 1 - 3 / (4 * 7 - 9) = 16/19 -> g = -2.9580399 * 16 / 19 = -2.4909810
    assert r.hedges_g == pytest.approx(-3.5 / math.sqrt(1.4) * 16 / 19)
    assert r.hedges_g == pytest.approx(-2.4909810)
    # Welch t interval: -3.5 ± t(0.975, 243/49) * sqrt(0.75)
    assert (r.df, r.se) == (pytest.approx(243 / 49), pytest.approx(math.sqrt(0.75)))
    half = st.t.ppf(0.975, 243 / 49) * math.sqrt(0.75)
    assert (r.ci_low, r.ci_high) == pytest.approx((-3.5 - half, -3.5 + half))
    assert r.mde == pytest.approx(min_detectable_difference(math.sqrt(0.75), 243 / 49))
    ref = st.ttest_ind([1, 2, 3], [4, 5, 6, 7], equal_var=False).confidence_interval(0.95)
    assert (r.ci_low, r.ci_high) == pytest.approx((float(ref.low), float(ref.high)))


def test_mwu_u_is_reported_for_a() -> None:
    # a = [3, 5], b = [1, 2, 4]: pairs with a > b: 3 > {1, 2} (2) + 5 > {1, 2, 4} (3) = 5 of 6
    r = seed_comparison([3, 5], [1, 2, 4])
    assert r.mwu_u == 5.0
    assert seed_comparison([1, 2, 4], [3, 5]).mwu_u == 1.0  # 6 - 5


def test_seed_comparison_zero_variance_equal_means() -> None:
    r = seed_comparison([1.0, 1.0, 1.0], [1.0, 1.0])
    assert r.hedges_g == 0.0 and r.diff == 0.0
    assert (r.ci_low, r.ci_high) == (0.0, 0.0)
    # documented: Welch t and p are returned as scipy gives them (nan here), without a warning
    assert math.isnan(r.welch_t) and math.isnan(r.p_welch)
    assert r.mwu_u == 3.0  # 3 * 2 pairs, all ties -> 6 / 2


def test_seed_comparison_zero_variance_different_means() -> None:
    r = seed_comparison([2.0, 2.0], [1.0, 1.0, 1.0])
    assert r.hedges_g == math.inf
    assert seed_comparison([1.0, 1.0, 1.0], [2.0, 2.0]).hedges_g == -math.inf
    assert (r.ci_low, r.ci_high) == (1.0, 1.0)


def test_seed_comparison_one_constant_group_does_not_warn() -> None:
    # a = [1, 1, 1] (var 0), b = [2, 3] (var 0.5): se² = 0 + 0.5/2 = 0.25 -> t = (1 - 2.5) / 0.5 = -3
    r = seed_comparison([1.0, 1.0, 1.0], [2.0, 3.0])
    assert r.welch_t == pytest.approx(-3.0)
    # s_p² = (0 + 1 * 0.5) / 3 = 1/6; J = 1 - 3 / (4 * 5 - 9) = 8/11 -> g = -1.5 * sqrt(6) * 8 / 11
    assert r.hedges_g == pytest.approx(-1.5 * math.sqrt(6) * 8 / 11)


def test_seed_comparison_interval_agrees_with_the_test() -> None:
    # The Welch interval and the Welch test use one t distribution: 0 lies outside iff p < 0.05.
    rng = np.random.default_rng(2)
    for _ in range(50):
        a, b = rng.normal(0, 1, size=3), rng.normal(1.5, 2, size=4)
        r = seed_comparison(a, b)
        assert (r.ci_low > 0 or r.ci_high < 0) == (r.p_welch < 0.05)


def test_seed_comparison_as_dict() -> None:
    d = seed_comparison([1, 2, 3], [4, 5, 6, 7]).as_dict()
    assert d["n_a"] == 3 and d["mwu_u"] == 0.0
    assert len(d) == 15 and {"df", "se", "mde"} <= set(d)


def test_seed_comparison_needs_two_seeds() -> None:
    with pytest.raises(ValueError, match=r"at least 2 seeds.*got 1 in a"):
        seed_comparison([1.0], [1.0, 2.0])
    with pytest.raises(ValueError, match=r"at least 2 seeds.*got 1 in b"):
        seed_comparison([1.0, 2.0], [3.0])
    with pytest.raises(ValueError, match="empty"):
        seed_comparison([], [1.0, 2.0])


def test_welch_test_matches_scipy() -> None:
    rng = np.random.default_rng(9)
    for n_a, n_b in ((2, 2), (3, 5), (6, 4)):
        a, b = rng.normal(0, 1, size=n_a), rng.normal(0.5, 3, size=n_b)
        w = S.welch_test(a, b)
        ref = st.ttest_ind(a, b, equal_var=False)
        assert w.t == pytest.approx(float(ref.statistic)) and w.p == pytest.approx(float(ref.pvalue))
        assert w.df == pytest.approx(float(ref.df))
        lo, hi = ref.confidence_interval(0.95)
        assert (w.ci_low, w.ci_high) == pytest.approx((float(lo), float(hi)))


def test_welch_df_by_hand_and_edge_cases() -> None:
    se, df = welch_df([1, 2, 3], [4, 5, 6, 7])
    assert se == pytest.approx(math.sqrt(0.75)) and df == pytest.approx(243 / 49)
    # equal variances and sizes: df = 2 (n - 1); one constant side: the other's n - 1
    assert welch_df([0, 2], [5, 7])[1] == pytest.approx(2.0)
    assert welch_df([1, 1, 1], [2, 3]) == (pytest.approx(0.5), pytest.approx(1.0))
    se0, df0 = welch_df([1.0, 1.0], [2.0, 2.0])
    assert se0 == 0.0 and math.isnan(df0)
    with pytest.raises(ValueError, match="at least 2"):
        welch_df([1.0], [1.0, 2.0])


# ----------------------------------------------------------------------------------------------------------------------
# seed_paired_comparison


def test_seed_paired_by_hand() -> None:
    # per-seed differences 1, 3, 8: mean 4, sd sqrt((9 + 1 + 16) / 2) = sqrt(13), se sqrt(13 / 3) = 2.0816660
    r = seed_paired_comparison([1.0, 3.0, 8.0])
    assert isinstance(r, SeedPairedResult)
    se = math.sqrt(13 / 3)
    assert (r.n, r.df, r.mean_diff) == (3, 2.0, 4.0)
    assert r.sd == pytest.approx(math.sqrt(13)) and r.se == pytest.approx(se)
    # t = 4 / 2.0816660 = 1.9215378 with 2 df; the same as scipy's one-sample t
    assert r.t == pytest.approx(4 / se)
    ref = st.ttest_1samp([1.0, 3.0, 8.0], 0.0)
    assert r.p == pytest.approx(float(ref.pvalue)) and r.p == pytest.approx(2 * st.t.sf(4 / se, 2))
    assert (r.ci_low, r.ci_high) == pytest.approx(tuple(map(float, ref.confidence_interval(0.95))))
    assert r.d_z == pytest.approx(4 / math.sqrt(13))
    assert r.mde == pytest.approx(min_detectable_difference(se, 2))


def test_seed_paired_degenerate_and_errors() -> None:
    z = seed_paired_comparison([0.0, 0.0])
    assert (z.t, z.p, z.d_z, z.ci_low, z.ci_high, z.mde) == (0.0, 1.0, 0.0, 0.0, 0.0, 0.0)
    c = seed_paired_comparison([-2.0, -2.0, -2.0])
    assert (c.t, c.p, c.ci_low, c.ci_high) == (-math.inf, 0.0, -2.0, -2.0)
    with pytest.raises(ValueError, match="at least 2 seeds"):
        seed_paired_comparison([1.0])
    with pytest.raises(ValueError, match="non-finite"):
        seed_paired_comparison([1.0, math.nan])


# ----------------------------------------------------------------------------------------------------------------------
# t_interval and min_detectable_difference


def test_t_interval_by_hand() -> None:
    # [2, 5]: mean 3.5, se 1.5, t(0.975, 1) = 12.706205 -> 3.5 ± 19.059307
    assert t_interval([2.0, 5.0]) == pytest.approx((3.5 - 19.059307, 3.5 + 19.059307), rel=1e-6)
    # 99 %: t(0.995, 1) = 63.656741
    assert t_interval([2.0, 5.0], confidence=0.99) == pytest.approx((3.5 - 95.485112, 3.5 + 95.485112), rel=1e-6)
    # A constant sample: no interval without bounds; with bounds (0, 1) and 3 draws, q = 1 - 0.025 ** (1 / 3) =
    # 0.707598: (0.3 - 0.3 q, 0.3 + 0.7 q)
    lo, hi = t_interval([0.3, 0.3, 0.3])
    assert math.isnan(lo) and math.isnan(hi)
    assert t_interval([0.3, 0.3, 0.3], bounds=(0.0, 1.0)) == pytest.approx((0.087721, 0.795319), rel=1e-5)
    # Clipped to the bounds: [1.8, 2, 2, 2, 2] has mean 1.96, se 0.04, t(0.975, 4) = 2.776445
    assert t_interval([1.8, 2.0, 2.0, 2.0, 2.0], bounds=(0.0, 2.0)) == pytest.approx((1.96 - 0.111058, 2.0))
    with pytest.raises(ValueError, match="outside the declared bounds"):
        t_interval([0.5, 3.0], bounds=(0.0, 2.0))
    # A return summed in floating point may pass its bound by round-off (0.1 + 0.2 + ... ): still inside, and the
    # bounded interval ends at the bound; 1e-6 of the span past it is outside.
    ulp_past = 2.0 + 4e-16
    assert t_interval([ulp_past] * 3, bounds=(0.0, 2.0))[1] == 2.0
    assert S.crossed_mean(np.full((3, 2), ulp_past), ("seed", "episode"), bounds=(0.0, 2.0)).ci_high == 2.0
    with pytest.raises(ValueError, match="outside the declared bounds"):
        t_interval([2.0 + 2e-6] * 3, bounds=(0.0, 2.0))
    with pytest.raises(ValueError, match="at least 2"):
        t_interval([1.0])
    with pytest.raises(ValueError, match="confidence"):
        t_interval([1.0, 2.0], confidence=1.0)


def test_mde_reaches_the_target_power() -> None:
    # At the MDE the two-sided t test's exact power (noncentral t, noncentrality mde / se) is 0.8.
    for df in (1.0, 2.0, 4.0, 2.7, 30.0):
        se = 3.0
        mde = min_detectable_difference(se, df)
        t_crit = st.t.ppf(0.975, df)
        power = st.nct.sf(t_crit, df, mde / se) + st.nct.sf(t_crit, df, -mde / se)
        assert power == pytest.approx(0.8, abs=1e-6), df
    # Noncentralities: 16.33 at df 1 (2 seeds), 5.65 at df 2, 3.76 at df 4; for many df, the normal formula
    # (z_0.975 + z_0.8) = 1.959964 + 0.841621 = 2.801585.
    assert min_detectable_difference(1.0, 1) == pytest.approx(16.334, abs=1e-3)
    assert min_detectable_difference(1.0, 2) == pytest.approx(5.653, abs=1e-3)
    assert min_detectable_difference(1.0, 4) == pytest.approx(3.761, abs=1e-3)
    assert min_detectable_difference(1.0, 1e6) == pytest.approx(2.801585, abs=1e-4)
    assert min_detectable_difference(2.0, 4) == pytest.approx(2 * min_detectable_difference(1.0, 4))
    # a stricter alpha or a higher power needs a larger difference
    assert min_detectable_difference(1.0, 4, alpha=0.01) > min_detectable_difference(1.0, 4)
    assert min_detectable_difference(1.0, 4, power=0.9) > min_detectable_difference(1.0, 4)


def test_mde_edge_cases() -> None:
    assert min_detectable_difference(0.0, 3) == 0.0
    assert math.isnan(min_detectable_difference(math.nan, 3))
    assert math.isnan(min_detectable_difference(1.0, math.nan))
    with pytest.raises(ValueError, match="power"):
        min_detectable_difference(1.0, 3, power=0.01)
    with pytest.raises(ValueError, match="alpha"):
        min_detectable_difference(1.0, 3, alpha=0.0)


# ----------------------------------------------------------------------------------------------------------------------
# holm


def test_holm_by_hand() -> None:
    # sorted 0.01, 0.03, 0.04 -> * 3, 2, 1 -> 0.03, 0.06, 0.04 -> running max 0.03, 0.06, 0.06
    # back in input order [0.01, 0.04, 0.03] -> [0.03, 0.06, 0.06]
    np.testing.assert_allclose(holm([0.01, 0.04, 0.03]), [0.03, 0.06, 0.06])


def test_holm_nan_passes_through() -> None:
    # m = 2 (the nan does not count): 0.01 * 2 = 0.02, 0.04 * 1 = 0.04
    out = holm([0.01, math.nan, 0.04])
    assert math.isnan(out[1])
    np.testing.assert_allclose(out[[0, 2]], [0.02, 0.04])
    assert np.isnan(holm([math.nan, math.nan])).all()


def test_holm_caps_at_one() -> None:
    # sorted 0.4, 0.6 -> 0.8, 0.6 -> running max 0.8, 0.8;  0.7 * 3 = 2.1 -> 1
    np.testing.assert_allclose(holm([0.6, 0.4]), [0.8, 0.8])
    np.testing.assert_allclose(holm([0.9, 0.8, 0.7]), [1.0, 1.0, 1.0])


def test_holm_edge_cases() -> None:
    assert holm([]).shape == (0,)
    np.testing.assert_allclose(holm([0.2]), [0.2])
    # ties keep their input positions: both 0.02 * 2 = 0.04 (second one max(0.04, 0.02) = 0.04)
    np.testing.assert_allclose(holm([0.02, 0.02]), [0.04, 0.04])
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        holm([0.5, 1.5])


# ----------------------------------------------------------------------------------------------------------------------
# cohens_label


@pytest.mark.parametrize(
    ("d", "label"),
    [
        (0.0, "negligible"),
        (0.19, "negligible"),
        (-0.19, "negligible"),
        (0.2, "small"),
        (-0.49, "small"),
        (0.5, "medium"),
        (0.79, "medium"),
        (0.8, "large"),
        (-3.0, "large"),
        (math.inf, "large"),
        (-math.inf, "large"),
        (math.nan, "undefined"),
    ],
)
def test_cohens_label(d: float, label: str) -> None:
    assert cohens_label(d) == label


# ----------------------------------------------------------------------------------------------------------------------
# crossed random effects


def test_crossed_mean_two_by_three_by_hand() -> None:
    x = np.array([[1.0, 2.0, 4.0], [3.0, 5.0, 9.0]])  # 2 seeds x 3 episodes, N = 6, grand mean 24 / 6 = 4
    # Seed means 7/3, 17/3: effects -5/3, +5/3; SS_S = 3 * 2 * 25/9 = 50/3 on 1 df -> MS_S = 50/3.
    # Episode means 2, 3.5, 6.5: effects -2, -0.5, 2.5; SS_E = 2 * (4 + 0.25 + 6.25) = 21 on 2 df -> MS_E = 10.5.
    # Residuals x - row - col + 4: row 0 (2/3, 1/6, -5/6), row 1 the negatives; SS_SE = 2 * 42/36 = 7/3 on 2 df
    # -> MS_SE = 7/6.
    ms_s, ms_e, ms_se = 50 / 3, 10.5, 7 / 6
    var = (ms_s + ms_e - ms_se) / 6  # = 26/6
    assert var == pytest.approx(26 / 6)
    # Plain Satterthwaite: (26)² / ((50/3)² / 1 + 10.5² / 2 + (7/6)² / 2) = 676 * 72 / 24018 = 2.02648
    plain = S.crossed_moments(x, df_quantile=None)
    assert float(plain.mean) == 4.0 and float(plain.var) == pytest.approx(var)
    assert float(plain.df) == pytest.approx(676 * 72 / 24018)
    # crossed_mean's df: the same with each MS_T scaled by df_T / chi2.ppf(0.3, df_T) (the variance is not).
    u = [ms_s * 1 / st.chi2.ppf(0.3, 1), ms_e * 2 / st.chi2.ppf(0.3, 2), -ms_se * 2 / st.chi2.ppf(0.3, 2)]
    df = sum(u) ** 2 / (u[0] ** 2 / 1 + u[1] ** 2 / 2 + u[2] ** 2 / 2)
    est = S.crossed_mean(x, ("seed", "episode"))
    assert est.mean == 4.0 and est.se == pytest.approx(math.sqrt(var)) and est.df == pytest.approx(df)
    half = st.t.ppf(0.975, df) * math.sqrt(var)
    assert (est.ci_low, est.ci_high) == pytest.approx((4.0 - half, 4.0 + half))
    assert est.t == pytest.approx(4.0 / math.sqrt(var)) and est.p == pytest.approx(2 * st.t.sf(est.t, df))
    assert est.mde == pytest.approx(min_detectable_difference(est.se, df))
    assert est.factors == ("seed", "episode") and est.sizes == (2, 3) and not est.positive_only
    assert est.estimand == "expected value over seed and episode (random)"


def test_crossed_mean_of_one_factor_is_the_t_interval() -> None:
    x = np.array([3.0, 7.0, 4.0, 10.0, 1.0])
    est = S.crossed_mean(x, ("seed",))
    # One factor: var = MS_seed / n = s² / n, Satterthwaite df = n - 1 whatever the scaling.
    assert est.df == pytest.approx(4.0) and est.se == pytest.approx(np.std(x, ddof=1) / math.sqrt(5))
    assert (est.ci_low, est.ci_high) == pytest.approx(t_interval(x))
    assert est.p == pytest.approx(st.ttest_1samp(x, 0.0).pvalue)


def test_crossed_difference_with_one_seed_of_b_is_a_one_sample_t() -> None:
    a, b = np.array([3.0, 7.0, 4.0, 10.0]), np.array([2.0])
    est = S.crossed_difference(a, b, ("seed",))
    d = a - 2.0  # 1, 5, 2, 8: mean 4, sd sqrt(10), se sqrt(10)/2
    assert est.mean == pytest.approx(4.0) and est.se == pytest.approx(math.sqrt(10) / 2) and est.df == 3.0
    assert est.p == pytest.approx(st.ttest_1samp(d, 0.0).pvalue)
    assert est.factors == ("seed_a", "seed_b") and est.sizes == (4, 1)
    assert est.estimand == "expected difference a - b over seed_a (random), given the one seed_b"


def test_crossed_difference_is_crossed_mean_of_the_broadcast_difference() -> None:
    rng = np.random.default_rng(3)
    a = rng.normal(size=(4, 2, 30)) + rng.normal(size=(1, 1, 30))
    b = rng.normal(size=(3, 2, 30))
    z = a[:, None] - b[None, :]
    # The seed_a x seed_b interaction of Z (double-centred seed-pair means) is exactly 0 up to round-off.
    pair = z.mean(axis=(2, 3))
    pair = pair - pair.mean(axis=0, keepdims=True) - pair.mean(axis=1, keepdims=True) + pair.mean()
    np.testing.assert_allclose(pair, 0.0, atol=1e-12)
    est = S.crossed_difference(a, b, ("seed", "partner", "episode"))
    ref = S.crossed_mean(z, ("seed_a", "seed_b", "partner", "episode"))
    assert est.mean == pytest.approx(a.mean() - b.mean())
    assert (est.se, est.df, est.p) == pytest.approx((ref.se, ref.df, ref.p))
    assert est.sizes == (4, 3, 2, 30)


def test_crossed_variance_of_an_additive_array() -> None:
    # No interactions: every interaction MS is 0 and the variance is var(s)/3 + var(p)/2 + var(e)/4 exactly.
    s, p, e = np.array([0.0, 1.0, 5.0]), np.array([2.0, -1.0]), np.array([1.0, 4.0, 0.0, 3.0])
    x = s[:, None, None] + p[None, :, None] + e[None, None, :]
    expected = np.var(s, ddof=1) / 3 + np.var(p, ddof=1) / 2 + np.var(e, ddof=1) / 4
    est = S.crossed_mean(x, ("seed", "partner", "episode"))
    assert est.se**2 == pytest.approx(expected) and est.mean == pytest.approx(x.mean())


def test_crossed_variance_is_unbiased_with_every_component() -> None:
    # Seeds x partners x episodes (3 x 3 x 10), every main effect and interaction a normal random effect with SD 1:
    # Var(grand mean) = 1/3 + 1/3 + 1/10 + 1/9 + 1/30 + 1/30 + 1/90. Over 20,000 arrays the mean of the estimate is
    # within 2 % of it (its Monte Carlo SD is ~0.4 %).
    rng = np.random.default_rng(21)
    reps, shape = 20_000, (3, 3, 10)
    x = np.zeros((reps, *shape))
    for keep in [(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 0), (1, 0, 1), (0, 1, 1), (1, 1, 1)]:
        size = (reps, *(n if k else 1 for n, k in zip(shape, keep, strict=True)))
        x = x + rng.standard_normal(size)
    truth = 1 / 3 + 1 / 3 + 1 / 10 + 1 / 9 + 1 / 30 + 1 / 30 + 1 / 90
    var = S.crossed_moments(x, batch_dims=1, truncate=False).var
    assert var.mean() == pytest.approx(truth, rel=0.02)
    # The default truncates negative components at 0: never negative, and here biased up by a few per cent only.
    truncated = S.crossed_moments(x, batch_dims=1)
    assert (truncated.var > 0).all()
    assert 1.0 < truncated.var.mean() / truth < 1.1
    assert truncated.positive_only.any() and not truncated.positive_only.all()
    assert x.mean(axis=(1, 2, 3)).var() == pytest.approx(truth, rel=0.03)  # the simulation is the model


def test_crossed_size_one_factors_drop_out() -> None:
    x = np.array([[[1.0, 2.0, 4.0]], [[3.0, 5.0, 9.0]]])  # 2 seeds x 1 partner x 3 episodes
    est = S.crossed_mean(x, ("seed", "partner", "episode"))
    flat = S.crossed_mean(x[:, 0, :], ("seed", "episode"))
    assert (est.se, est.df) == pytest.approx((flat.se, flat.df))
    assert est.estimand == "expected value over seed and episode (random), given the one partner"


def test_crossed_truncates_negative_components_when_interactions_dominate() -> None:
    # Rows (0, 1, 0), (1, 0, 1): MS_S = 3 * 2 * (1/6)² = 1/6, MS_E = 0, residuals (-1/3, 2/3, -1/3) and negatives,
    # SS_SE = 2 * 6/9 = 4/3 on 2 df -> MS_SE = 2/3. The unbiased sum (1/6 + 0 - 2/3) / 6 is negative. Components:
    # sigma²_SE = MS_SE = 2/3; sigma²_S = (1/6 - 2/3) / 3 < 0 -> 0; sigma²_E = (0 - 2/3) / 2 < 0 -> 0. So
    # V = sigma²_SE / 6 = 1/9 (se 1/3), one term: its own df, 2.
    est = S.crossed_mean([[0.0, 1.0, 0.0], [1.0, 0.0, 1.0]], ("seed", "episode"))
    assert est.positive_only and est.se == pytest.approx(1 / 3) and est.df == pytest.approx(2.0)
    unbiased = S.crossed_moments(np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 1.0]]), truncate=False)
    assert float(unbiased.var) == pytest.approx((1 / 6 - 2 / 3) / 6)
    # Pure interaction: MS_SE = 4 on 1 df, both main effects truncated: V = 4 / 4.
    est = S.crossed_mean([[1.0, -1.0], [-1.0, 1.0]], ("seed", "episode"))
    assert est.positive_only and est.se == pytest.approx(1.0) and est.df == pytest.approx(1.0)
    # A convention game's ZSC: 5 seeds x 3 partners, a seed scores 2 only with the partner on its lever. The
    # unbiased sum is a small difference of large terms ((0.4 + 0.2667 - 0.6) / 15 per episode); truncated, both
    # main effects are 0 and V = MS_SP / 15 = 0.6 / 15 on MS_SP's 8 df.
    m = np.zeros((5, 3))
    m[1, 0] = m[2, 2] = 2.0
    est = S.crossed_mean(m, ("seed", "partner"))
    assert est.positive_only and est.se == pytest.approx(math.sqrt(0.6 / 15)) and est.df == pytest.approx(8.0)


def test_crossed_constant_arrays() -> None:
    # No variance seen: no interval and no test without bounds (never a zero-width interval, never p = 0).
    est = S.crossed_mean(np.full((3, 4), 0.1), ("seed", "episode"))
    assert est.se == 0.0 and est.no_variance and est.draws == 3
    assert all(math.isnan(v) for v in (est.df, est.ci_low, est.ci_high, est.t, est.p, est.mde))
    # With bounds (0, 1): 3 draws (one cell per seed, no two sharing an episode), q = 0.707598; a mean of 0 would
    # make every value 0, so p = 0 is exact here.
    est = S.crossed_mean(np.full((3, 4), 0.1), ("seed", "episode"), bounds=(0.0, 1.0))
    assert (est.ci_low, est.ci_high) == pytest.approx((0.1 - 0.1 * 0.707598, 0.1 + 0.9 * 0.707598), rel=1e-5)
    assert est.p == 0.0
    est = S.crossed_difference(np.ones((2, 5)), np.ones((3, 5)), ("seed", "episode"))
    assert (est.mean, est.se, est.draws) == (0.0, 0.0, 2) and math.isnan(est.p)
    est = S.crossed_difference(np.ones((2, 5)), np.ones((3, 5)), ("seed", "episode"), bounds=(0.0, 2.0))
    assert est.p == 1.0 and est.ci_low == pytest.approx(-1.0 * 2 * 0.841886, rel=1e-5)


def test_bounded_constant_interval_by_hand() -> None:
    # 5 draws at the top of [0, 2]: q = 1 - 0.025 ** 0.2 = 0.521824
    assert S.bounded_constant_interval(2.0, 5, (0.0, 2.0)) == pytest.approx((0.956352, 2.0), rel=1e-6)
    # a gap of -2 on [-2, 2] over 3 draws: p = 2 (2 / 4) ** 3 = 0.25, and the 95 % interval holds 0 (p > 0.05)
    assert S.bounded_constant_p(-2.0, 3, (-2.0, 2.0)) == 0.25
    lo, hi = S.bounded_constant_interval(-2.0, 3, (-2.0, 2.0))
    assert lo == -2.0 and hi == pytest.approx(-2.0 + 4.0 * (1.0 - 0.025 ** (1 / 3)))
    # p and the interval agree: the interval at 1 - p has 0 at its end
    p = S.bounded_constant_p(-2.0, 8, (-2.0, 2.0))
    assert S.bounded_constant_interval(-2.0, 8, (-2.0, 2.0), confidence=1.0 - p)[1] == pytest.approx(0.0, abs=1e-12)
    assert S.bounded_constant_p(0.5, 4, (0.0, 1.0), null=0.5) == 1.0
    with pytest.raises(ValueError, match="outside the bounds"):
        S.bounded_constant_interval(3.0, 2, (0.0, 2.0))
    with pytest.raises(ValueError, match="lo < hi"):
        S.bounded_constant_interval(1.0, 2, (2.0, 0.0))


def test_crossplay_without_variance_gets_the_bounded_interval() -> None:
    # The lever game's 5 IPPO seeds: self-play 2 on the diagonal, no two seeds agree (0 elsewhere). Without bounds:
    # no interval; with (0, 2): self-play over 5 seeds, cross-play and the gap over 5 // 2 = 2 disjoint pairs
    # (q = 1 - 0.025 ** 0.5 = 0.841886).
    m = np.where(np.eye(5, dtype=bool), 2.0, 0.0)
    for e in (S.crossplay_jackknife(m), S.crossplay_estimate(np.repeat(m[:, :, None], 4, axis=2))):
        assert all(math.isnan(v) for v in (*e.self_play_ci, *e.cross_play_ci, *e.gap_ci))
        assert e.no_variance == ("self_play", "cross_play", "gap")
    for e in (
        S.crossplay_jackknife(m, bounds=(0, 2)),
        S.crossplay_estimate(np.repeat(m[:, :, None], 8, 2), bounds=(0, 2)),
    ):
        assert e.self_play_ci == pytest.approx((0.956352, 2.0), rel=1e-6)
        assert e.cross_play_ci == pytest.approx((0.0, 2.0 * 0.841886), rel=1e-6)
        assert e.gap_ci == pytest.approx((-2.0, -2.0 + 4.0 * 0.841886), rel=1e-6)
    # One pair agrees: an ordinary interval, clipped to the bounds.
    m[0, 1] = m[1, 0] = 2.0
    e = S.crossplay_jackknife(m, bounds=(0, 2))
    assert e.no_variance == ("self_play",) and e.cross_play_ci[0] == 0.0 and e.cross_play_ci[1] < 2.0


def test_crossed_as_dict_is_flat() -> None:
    row = S.crossed_mean([[1.0, 2.0, 4.0], [3.0, 5.0, 9.0]], ("seed", "episode")).as_dict()
    assert row["factors"] == "seed x episode" and row["sizes"] == "2 x 3" and row["mean"] == 4.0
    assert all(isinstance(v, (float, int, str, bool)) for v in row.values())


def test_crossed_moments_batch_matches_one_study_at_a_time() -> None:
    x = np.random.default_rng(5).normal(size=(4, 3, 2, 6))
    batch = S.crossed_moments(x, batch_dims=1)
    for k in range(4):
        one = S.crossed_mean(x[k], ("seed", "partner", "episode"))
        assert (one.mean, one.se, one.df) == pytest.approx((batch.mean[k], math.sqrt(batch.var[k]), batch.df[k]))


def test_crossed_errors() -> None:
    f2 = ("seed", "episode")
    with pytest.raises(ValueError, match="non-finite"):
        S.crossed_mean([[1.0, math.nan], [2.0, 3.0]], f2)
    with pytest.raises(ValueError, match="ragged"):
        S.crossed_mean([[1.0, 2.0], [3.0]], f2)
    with pytest.raises(ValueError, match="empty"):
        S.crossed_mean(np.zeros((0, 3)), f2)
    with pytest.raises(ValueError, match=r"2 axes .* 1 factors"):
        S.crossed_mean([[1.0, 2.0], [3.0, 4.0]], ("seed",))
    with pytest.raises(ValueError, match="distinct"):
        S.crossed_mean([[1.0, 2.0], [3.0, 4.0]], ("seed", "seed"))
    with pytest.raises(ValueError, match="one level"):
        S.crossed_mean([[1.0]], f2)
    with pytest.raises(ValueError, match="confidence"):
        S.crossed_mean([1.0, 2.0], ("seed",), confidence=1.5)
    with pytest.raises(ValueError, match="share every axis but the seeds"):
        S.crossed_difference(np.ones((2, 5)), np.ones((2, 4)), f2)
    with pytest.raises(ValueError, match="b has 1 axes"):
        S.crossed_difference(np.ones((2, 5)), np.ones(5), f2)
    with pytest.raises(ValueError, match="ragged"):
        S.crossed_difference([[1.0, 2.0], [3.0]], np.ones((1, 2)), f2)
    with pytest.raises(ValueError, match="no factor has 2 levels"):
        S.crossed_moments(np.ones((5, 1, 1)), batch_dims=1)
    with pytest.raises(ValueError, match="batch_dims"):
        S.crossed_moments(np.ones((5, 2)), batch_dims=2)


# ----------------------------------------------------------------------------------------------------------------------
# cross-play with episodes


def test_crossplay_estimate_by_hand() -> None:
    rng = np.random.default_rng(9)
    cells = rng.normal(size=(3, 3, 4)) + rng.normal(size=(1, 1, 4)) * 3
    est = S.crossplay_estimate(cells)
    means = cells.mean(axis=-1)
    jack = S.crossplay_jackknife(means)
    assert (est.cross_play, est.gap, est.self_play) == pytest.approx((jack.cross_play, jack.gap, jack.self_play))
    off = ~np.eye(3, dtype=bool)
    cross_e = cells[off].mean(axis=0)  # (E,): per-episode mean of the six off-diagonal cells
    gap_e = cross_e - cells[[0, 1, 2], [0, 1, 2]].mean(axis=0)
    assert est.cross_play_se**2 == pytest.approx(jack.cross_play_se**2 + np.var(cross_e, ddof=1) / 4)
    assert est.gap_se**2 == pytest.approx(jack.gap_se**2 + np.var(gap_e, ddof=1) / 4)
    u = [jack.cross_play_se**2 * 2 / st.chi2.ppf(0.3, 2), np.var(cross_e, ddof=1) / 4 * 3 / st.chi2.ppf(0.3, 3)]
    assert est.cross_play_df == pytest.approx(sum(u) ** 2 / (u[0] ** 2 / 2 + u[1] ** 2 / 3))
    half = st.t.ppf(0.975, est.cross_play_df) * est.cross_play_se
    assert est.cross_play_ci == pytest.approx((est.cross_play - half, est.cross_play + half))
    diag = S.crossed_mean(cells[[0, 1, 2], [0, 1, 2]], ("seed", "episode"))
    assert est.self_play_ci == pytest.approx((diag.ci_low, diag.ci_high)) and est.self_play_se == pytest.approx(diag.se)
    assert est.episodes == 4 and est.df == min(est.self_play_df, est.cross_play_df, est.gap_df)
    assert (jack.episodes, jack.self_play_df, jack.cross_play_df) == (0, 2.0, 2.0)


def test_crossplay_estimate_errors() -> None:
    with pytest.raises(ValueError, match="guests, hosts, episodes"):
        S.crossplay_estimate(np.ones((3, 3)))
    with pytest.raises(ValueError, match="square"):
        S.crossplay_estimate(np.ones((3, 4, 5)))
    with pytest.raises(ValueError, match="at least 3 seeds"):
        S.crossplay_estimate(np.ones((2, 2, 5)))
    with pytest.raises(ValueError, match="at least 2 episodes"):
        S.crossplay_estimate(np.ones((3, 3, 1)))
    with pytest.raises(ValueError, match="non-finite"):
        S.crossplay_estimate(np.full((3, 3, 2), math.inf))
