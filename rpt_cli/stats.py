"""Statistics behind ``rpt report``: is a difference between two methods real?

Vocabulary
----------
*Episode*
    One evaluation rollout; its score is one number. Episode ``j`` of every evaluation starts from episode seed
    ``j``, for every seed, method and scripted team (*common episodes*, common random numbers), so episode
    difficulty is shared: in HeMAC at least 80 % of the episode variance is common to all seeds.
*Seed* (run, group)
    One independent training run. A seed is evaluated on several episodes, so the data of one method is a list of
    groups, ``groups[j]`` holding the episode scores of seed ``j``, or on common episodes a ``seeds x episodes``
    array. Episodes of the same seed share one trained policy and are not independent draws of "the method".
*Factor*, *crossed*, *random*
    An axis of a balanced array: seeds, partners (a ZSC pooled over partner runs), episodes. Factors are crossed
    when every level of one meets every level of the others (every seed plays every episode); a factor is random
    when its levels are a sample of the ones an interval should cover (new seeds, new episodes). A factor with one
    level (a scripted team, one partner) is held fixed.
*Estimand* (what an interval covers)
    *The method's expected return*: the expectation over seeds and episodes (and partners): what a new study with
    new seeds on new episodes estimates. *The method on these episodes*: the expectation over seeds with the
    evaluation episodes held fixed. On common episodes the two differ by the episodes' shared variation, which the
    seeds cannot average out; an interval for the second undercovers the first (0.53-0.94 instead of 0.95 in the
    HeMAC-like simulation of tests/test_calibration.py).

Definitions
-----------
IQM (interquartile mean)
    ``scipy.stats.trim_mean(x, 0.25)``: sort, drop ``int(0.25 * n)`` values at each end, average the rest. Robust to
    a few outlying runs (Agarwal et al., 2021, "Deep RL at the edge of the statistical precipice").
t interval (over seed means: the method on these episodes)
    ``mean(x) ± t_{(1 + confidence) / 2, n - 1} * sd(x) / sqrt(n)`` with ``sd`` the sample standard deviation
    (ddof=1) and the quantile from ``scipy.stats.t``. Over per-seed means it covers the method's expected return
    when every seed plays its own independent episodes (hierarchical model ``seed effect ~ N(0, sd_seed²)``,
    ``episode ~ N(seed mean, sd_ep²)``: nominal at 2, 3 and 5 seeds, tests/test_calibration.py). On common episodes
    the seed means share the episodes, and it covers only the method on these episodes (:func:`summarize`).
Crossed random-effects interval (:func:`crossed_mean`; the method's expected return)
    For a balanced array with one value per cell and all factors random (``seeds x episodes``, ``seeds x partners
    x episodes``). Estimator: the grand mean. For a nonempty subset ``T`` of the factors with 2 levels or more, the
    effect of ``T`` is the array averaged over the other factors and centred along each factor of ``T``; ``SS_T``
    is the sum over all ``N`` cells of the broadcast effect², ``df_T = prod_{f in T} (n_f - 1)`` and ``MS_T =
    SS_T / df_T`` (the ANOVA mean squares). The variance of the grand mean is estimated by
    ``V = sum_T (-1)^(|T| + 1) MS_T / N``, unbiased under any crossed random-effects model (each ``E[MS_T]`` is a
    sum of the variance components of the effects containing ``T``, and the signs leave each component over the
    product of its factors' sizes); for two factors ``(MS_A + MS_B - MS_AB) / (ab)``. That sum subtracts
    interaction mean squares, so where the variance is mostly interaction (in a convention game a seed scores only
    with the partners that picked its convention: all seed x partner interaction) it is a small difference of
    large, noisy terms, near 0 or negative, and its df collapses. rpt therefore estimates the variance components
    by the same moment equations, largest subsets first (``sigma²_T = (MS_T - sum_{U > T} sigma²_U N / N_U) /
    (N / N_T)``), sets each negative one to 0, and takes ``V = sum_T sigma²_T / N_T``: equal to the
    inclusion-exclusion sum when no component is negative (``positive_only`` says when one was), never negative,
    and on average a little above the true variance (a few per cent in tests/test_stats.py). Interval ``mean ±
    t_{df} * sqrt(V)``, with ``df`` Satterthwaite's, ``(sum c_T u_T)² / sum (c_T u_T)² / df_T`` over the
    combination ``V = sum_T c_T MS_T`` and the mean
    squares scaled to ``u_T = MS_T * df_T / chi2.ppf(DF_QUANTILE, df_T)`` (``DF_QUANTILE`` 0.3) for the df only.
    The scaling is chosen by simulation: plain Satterthwaite (``u_T = MS_T``) undercovers when a few seeds carry
    most of the variance (0.92-0.93 at 3 seeds), because it estimates a large df exactly when the seed mean
    square is drawn small; with the scaling, 0.94-0.96 at 3 and 5 seeds whatever the seed spread
    (tests/test_calibration.py). With one factor this is the t interval. A paired difference of the same seeds on
    the same episodes (a ZSC gap, ZSC minus self-play) is the crossed mean of the difference array.
Crossed difference (:func:`crossed_difference`; the difference of expected returns)
    ``a`` and ``b`` are two independently trained sides on shared factors (episodes, partners); axis 0 is each
    side's own seeds (``n_a`` and ``n_b``, a scripted team or a one-seed run has 1 and is held fixed).
    ``Z[i, j, ...] = a[i, ...] - b[j, ...]`` is a balanced array over ``(seed_a, seed_b, shared...)`` whose grand
    mean is ``mean(a) - mean(b)``, and the crossed random-effects interval of ``Z`` covers the expected difference.
    The ``seed_a x seed_b`` interactions of ``Z`` are zero, so they add nothing. One seed of ``b`` and no other
    axis is the one-sample t of ``a - b``.
Percentile bootstrap CI
    Resample the sample with replacement ``n_boot`` times, compute the statistic on each resample, and report the
    ``(1 - confidence) / 2`` and ``(1 + confidence) / 2`` quantiles (``numpy.quantile``, linear interpolation) of
    those replicates. The bounds are clipped to the range the statistic can take (for a mean: ``[min(x), max(x)]``)
    so that floating-point round-off cannot put them outside; a constant sample gives exactly ``(c, c)``. Used only
    over episodes (many values); over a handful of seeds it undercovers (0.49 over two seed means,
    tests/test_calibration.py), which is why seed-level intervals are t intervals.
Hierarchical (two-level) bootstrap
    For seeds x episodes: draw ``G`` seeds with replacement, then, for every drawn seed, its ``n_j`` episodes with
    replacement; the replicate is the mean of the resampled seed means (every seed weighs the same, whatever its
    number of episodes). Kept as a function, not a headline interval: with few seeds it undercovers like the
    one-level bootstrap.
Paired comparison over episodes
    ``a[i]`` and ``b[i]`` are the scores of two fixed policies on the same episode ``i`` (same environment seed,
    common random numbers), so the analysis is on ``d = a - b``: paired t-test (df ``n - 1``), Wilcoxon signed-rank
    test, the effect size ``d_z = mean(d) / sd(d)`` and the t interval of ``mean(d)``. Its unit is the episode: it
    tells whether two trained policies differ, and says nothing about the variance between training seeds.
Per-seed differences (one-sample t over seeds; these episodes)
    ``d[j]`` is one number per seed: for seed ``j`` of a method, the mean over the episodes it shares with a fixed
    reference (a scripted team, a one-seed run, or the same seed's self-play for a ZSC gap) of method minus
    reference. One-sample t-test of ``mean(d) = 0`` with ``n_seeds - 1`` df, and the t interval. The reference and
    the episodes are held fixed: the test asks whether the method, across training seeds, scores differently from
    that reference on those episodes. Against a reference with noise of its own (a scripted team's returns vary
    by episode) it rejects a true null of equal expected returns too often (0.10-0.19 in the HeMAC-like
    simulation); the crossed difference does not.
Unpaired (seed-level) comparison
    ``a`` and ``b`` are per-seed mean scores of two independently trained methods: Welch's t-test with the
    Welch–Satterthwaite df ``(s_a²/n_a + s_b²/n_b)² / ((s_a²/n_a)² / (n_a - 1) + (s_b²/n_b)² / (n_b - 1))``, the
    Welch t interval of ``mean(a) - mean(b)``, Mann-Whitney U and Hedges' g, i.e. Cohen's d with the pooled standard
    deviation ``s_p = sqrt(((n_a - 1) s_a² + (n_b - 1) s_b²) / (n_a + n_b - 2))`` times the small-sample correction
    ``J = 1 - 3 / (4 (n_a + n_b) - 9)``.
Minimum detectable difference (MDE, the power of a design)
    The smallest true difference that a two-sided t test at level ``alpha`` (0.05) rejects with probability
    ``power`` (0.8), given the test's df and its standard error computed from the observed SD: ``mde = λ * SE``
    where ``λ`` solves ``P(|T| > t_{1 - alpha/2, df}) = power`` for ``T`` noncentral t with ``df`` degrees of freedom
    and noncentrality ``λ`` (``scipy.stats.nct``; exact power of the t test when the observed SD is the true one,
    not the normal approximation ``(z_{1 - alpha/2} + z_power) * SE``). ``λ`` is 16.3 with 2 seeds (df 1), 5.65
    with 3, 3.76 with 5, and tends to 2.80 as df grows.
Cross-play between seeds, from cell means (:func:`crossplay_jackknife`; these episodes)
    ``M[g, h]`` is the cross-play matrix of ``n`` seeds of one method (guest ``g``'s policy in host ``h``'s team;
    the diagonal is self-play). Cross-play ``C`` is the mean of the off-diagonal cells, self-play ``S`` the mean of
    the diagonal, and the gap ``C - S``. A seed plays in a row and a column, so cells sharing a seed are not
    independent and no t over cells or over hosts applies. The jackknife leaves out one seed at a time (its row
    and its column): ``SE = sqrt((n - 1) / n * sum_i (T_(-i) - mean_i T_(-i))^2)``, with a t interval on ``n - 1``
    df. Needs 3 seeds. Under a model with host, guest and pair effects it covers 0.94-0.99 (conservative when
    the pair noise dominates) for 3-8 seeds, where a t over the hosts' means covers 0.31-0.83 when the guests
    differ and the hosts do not (``tests/test_calibration.py``). The cells are means over common episodes, which
    the jackknife holds fixed.
Cross-play with episodes (:func:`crossplay_estimate`; the method's expected cross-play)
    ``X[g, h, e]``, the same ``E`` episodes in every cell. Self-play: the crossed random-effects interval of the
    diagonal ``X[i, i, :]`` (seeds x episodes). Cross-play and the gap: the jackknife variance of the cell means
    plus ``var_e(c_e) / E``, where ``c_e`` is episode ``e``'s cross-play (or gap) averaged over the cells. The
    jackknife sees every seed-related source, including the seeds' episode noise averaged into the cell means, but
    not the episodes' shared effect, which is a constant offset of every cell mean; ``var_e(c_e) / E`` estimates
    that shared effect's variance plus again the cells' episode noise averaged over the cells, counted twice:
    the sum is conservative. The df: as for the crossed interval (Satterthwaite of the two terms, ``n - 1`` and
    ``E - 1`` df, scaled by ``DF_QUANTILE``).
No variance seen (a constant sample; the bounded interval)
    Where every value an interval rests on is the same ``v``, a t interval has zero width, which would claim
    certainty from a finite sample. rpt gives no interval then (nan bounds, no test), unless the values are known
    to lie in ``bounds = (lo, hi)`` (an env's declared return bounds). Then it takes ``m`` independent draws of
    the estimand's random experiment that the data hold: one cell per level of every random factor, no two
    sharing a level (``m`` is the smallest random factor's size; for cross-play, where a cell holds two seeds of
    the same method, ``floor(n / 2)`` disjoint pairs, capped by the episodes). All ``m`` equal ``v`` has
    probability ``(1 - q)^m`` at most when a draw differs from ``v`` with probability ``q``, so ``q <= q_up = 1 -
    ((1 - confidence) / 2)^(1 / m)``, and a mean in ``[lo, hi]`` lies in ``[v - (v - lo) q_up, v + (hi - v)
    q_up]``: exact and distribution-free, conservative. Its test of ``mean == 0`` has ``p = 2 ((hi - 0) / (hi -
    v))^m`` for ``v < 0`` (``((0 - lo) / (v - lo))^m`` for ``v > 0``), capped at 1. With bounds, every other
    interval is clipped to them too.
Holm-Bonferroni
    Step-down correction for a family of ``m`` tests: with the p-values sorted ascending, ``p_(i) * (m - i)`` for
    ``i = 0 .. m - 1``, made monotone by a running maximum and capped at 1.

Conventions
-----------
* Inputs are 1-D array-likes of finite numbers (balanced arrays for the crossed estimators and cross-play cells);
  empty, ragged or non-finite input raises ``ValueError``.
* Every random quantity is deterministic given ``seed`` (``numpy.random.default_rng(seed)``). Bootstraps are
  vectorised: an index matrix of shape ``(n_boot, n)`` is drawn in row chunks of bounded size, and the chunking does
  not change the result.
* Degenerate cases (no variability) are settled explicitly, so that no scipy warning escapes; they are documented on
  each function.
"""

from __future__ import annotations

import functools
import itertools
import math
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import special as _sc


class _LazyScipyStats:
    """``scipy.stats``, imported on its first use: it costs more to import than the rest of an evaluation's
    statistics, and :func:`summarize` (all that ``rpt eval`` and ``rpt zsc`` need) does without it."""

    def __getattr__(self, name: str) -> Any:
        from scipy import stats

        return getattr(stats, name)


_st: Any = _LazyScipyStats()

__all__ = [
    "BOUNDS_TOLERANCE",
    "DF_QUANTILE",
    "Bounds",
    "CrossedEstimate",
    "CrossedMoments",
    "CrossplayEstimate",
    "PairedResult",
    "SeedPairedResult",
    "Summary",
    "UnpairedResult",
    "WelchResult",
    "bootstrap_ci",
    "bounded_constant_interval",
    "bounded_constant_p",
    "check_bounds",
    "cohens_label",
    "crossed_difference",
    "crossed_mean",
    "crossed_moments",
    "crossplay_estimate",
    "crossplay_jackknife",
    "difference_bounds",
    "hierarchical_bootstrap_ci",
    "holm",
    "iqm",
    "leaves_bounds",
    "min_detectable_difference",
    "paired_comparison",
    "seed_comparison",
    "seed_paired_comparison",
    "summarize",
    "t_interval",
    "welch_df",
    "welch_test",
]

FloatArray = NDArray[np.float64]

# Upper bound on the number of elements of one bootstrap index chunk (int64: 8 bytes each, ~32 MiB).
_CHUNK_ELEMENTS = 1 << 22


# ----------------------------------------------------------------------------------------------------------------------
# helpers


def _as_sample(x: ArrayLike, name: str = "x") -> FloatArray:
    """Validate ``x`` as a non-empty 1-D array of finite floats (a scalar counts as one value)."""
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got an array of shape {arr.shape}")
    if arr.size == 0:
        raise ValueError(f"{name} is empty")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains non-finite values (nan or inf)")
    return arr


def _as_groups(groups: Sequence[ArrayLike]) -> list[FloatArray]:
    """Validate a non-empty sequence of non-empty 1-D samples."""
    if len(groups) == 0:
        raise ValueError("groups is empty: need at least one group (seed)")
    out = []
    for j, g in enumerate(groups):
        if np.ndim(g) == 0:
            raise ValueError(
                f"groups[{j}] is a scalar: groups must be a sequence of 1-D samples (one per seed), not a flat sample"
            )
        out.append(_as_sample(g, name=f"groups[{j}]"))
    return out


def _check_boot_args(n_boot: int, confidence: float) -> None:
    if int(n_boot) != n_boot or n_boot < 1:
        raise ValueError(f"n_boot must be a positive integer, got {n_boot!r}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie strictly between 0 and 1, got {confidence!r}")


def _rows_per_chunk(width: int) -> int:
    return max(1, _CHUNK_ELEMENTS // max(1, width))


def _boot_means(x: FloatArray, n_boot: int, rng: np.random.Generator) -> FloatArray:
    """Means of ``n_boot`` resamples (with replacement) of ``x``; the index matrix is drawn in row chunks."""
    n = x.size
    out = np.empty(n_boot, dtype=np.float64)
    rows = _rows_per_chunk(n)
    for start in range(0, n_boot, rows):
        r = min(rows, n_boot - start)
        idx = rng.integers(0, n, size=(r, n))
        out[start : start + r] = x[idx].mean(axis=1)
    return out


def _hierarchical_boot_means(groups: list[FloatArray], n_boot: int, seed: int) -> FloatArray:
    """Replicates of the two-level bootstrap: mean over ``G`` drawn groups of their resampled means.

    Groups are drawn from one child stream and episode indices from another, so that the result does not depend on
    the chunk size. Unequal group sizes are handled with a padded ``(G_drawn, max_n)`` index block whose columns past
    a drawn group's size are masked out.
    """
    n_groups = len(groups)
    sizes = np.array([g.size for g in groups], dtype=np.int64)
    offsets = np.concatenate(([0], np.cumsum(sizes)[:-1]))
    pooled = np.concatenate(groups)
    max_n = int(sizes.max())
    cols = np.arange(max_n)
    equal_sizes = bool(sizes.min() == max_n)
    rng_groups, rng_episodes = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))

    out = np.empty(n_boot, dtype=np.float64)
    rows = _rows_per_chunk(n_groups * max_n)
    for start in range(0, n_boot, rows):
        r = min(rows, n_boot - start)
        drawn = rng_groups.integers(0, n_groups, size=(r, n_groups))  # (r, G) group ids
        n_drawn = sizes[drawn]  # (r, G)
        idx = rng_episodes.integers(0, n_drawn[..., None], size=(r, n_groups, max_n))  # within-group indices
        values = pooled[offsets[drawn][..., None] + idx]
        if not equal_sizes:
            values = np.where(cols < n_drawn[..., None], values, 0.0)
        out[start : start + r] = (values.sum(axis=-1) / n_drawn).mean(axis=-1)
    return out


def _percentile_ci(replicates: FloatArray, confidence: float, lo: float, hi: float) -> tuple[float, float]:
    alpha = 1.0 - confidence
    q_lo, q_hi = np.quantile(replicates, [alpha / 2.0, 1.0 - alpha / 2.0])
    return float(np.clip(q_lo, lo, hi)), float(np.clip(q_hi, lo, hi))


def _is_constant(x: FloatArray) -> bool:
    """Exact test for "no variability" (a variance computed through the mean may be ~1e-17 instead of 0)."""
    return bool(np.all(x == x[0]))


def _std1(x: FloatArray) -> float:
    """Sample standard deviation (ddof=1); nan for a single value, exactly 0 for a constant sample."""
    if x.size < 2:
        return math.nan
    if _is_constant(x):
        return 0.0
    return float(np.std(x, ddof=1))


# ----------------------------------------------------------------------------------------------------------------------
# point estimates and confidence intervals


def iqm(x: ArrayLike) -> float:
    """Interquartile mean, ``scipy.stats.trim_mean(x, 0.25)``.

    Parameters
    ----------
    x : array_like
        1-D sample.

    Returns
    -------
    float
        Mean of the values left after dropping ``int(0.25 * n)`` from each end of the sorted sample.

    Raises
    ------
    ValueError
        If ``x`` is empty, not 1-D or not finite.
    """
    arr = _as_sample(x)
    # scipy.stats.trim_mean's own steps (the same partition, so the same values summed in the same order).
    cut = int(0.25 * arr.size)
    part = np.partition(arr, (cut, arr.size - cut - 1))
    return float(np.mean(part[cut : arr.size - cut]))


def bootstrap_ci(x: ArrayLike, n_boot: int = 10_000, confidence: float = 0.95, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap confidence interval of the mean of a 1-D sample.

    Parameters
    ----------
    x : array_like
        1-D sample.
    n_boot : int
        Number of bootstrap resamples.
    confidence : float
        Coverage level in (0, 1).
    seed : int
        Seed of ``numpy.random.default_rng``.

    Returns
    -------
    (float, float)
        Lower and upper bound; ``(x[0], x[0])`` when ``x`` has one value.

    Raises
    ------
    ValueError
        If ``x`` is empty or not finite, or the arguments are out of range.
    """
    arr = _as_sample(x)
    _check_boot_args(n_boot, confidence)
    if arr.size == 1:
        return float(arr[0]), float(arr[0])
    replicates = _boot_means(arr, int(n_boot), np.random.default_rng(seed))
    return _percentile_ci(replicates, confidence, float(arr.min()), float(arr.max()))


def hierarchical_bootstrap_ci(
    groups: Sequence[ArrayLike], n_boot: int = 10_000, confidence: float = 0.95, seed: int = 0
) -> tuple[float, float]:
    """Two-level (seeds, then episodes) percentile bootstrap CI of the mean of the group means.

    Parameters
    ----------
    groups : sequence of array_like
        One 1-D sample of episode scores per seed; sizes may differ.
    n_boot, confidence, seed
        As in :func:`bootstrap_ci`.

    Returns
    -------
    (float, float)
        Lower and upper bound. Not the headline interval of :func:`summarize` (a t interval over seed means): with
        few seeds the bootstrap undercovers (module doc). With a single group
        this is exactly ``bootstrap_ci(groups[0], n_boot, confidence, seed)`` (resampling one group out of one is a
        no-op, so the procedure reduces to the one-level bootstrap).

    Raises
    ------
    ValueError
        If ``groups`` is empty, any group is empty or not finite, or the arguments are out of range.
    """
    gs = _as_groups(groups)
    _check_boot_args(n_boot, confidence)
    if len(gs) == 1:
        return bootstrap_ci(gs[0], n_boot=n_boot, confidence=confidence, seed=seed)
    replicates = _hierarchical_boot_means(gs, int(n_boot), seed)
    lo = min(float(g.min()) for g in gs)
    hi = max(float(g.max()) for g in gs)
    return _percentile_ci(replicates, confidence, lo, hi)


# ----------------------------------------------------------------------------------------------------------------------
# t intervals and power


def _check_confidence(confidence: float) -> None:
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie strictly between 0 and 1, got {confidence!r}")


def _t_bounds(mean: float, se: float, df: float, confidence: float) -> tuple[float, float]:
    """``mean ± t_{(1 + confidence) / 2, df} * se``; exactly ``(mean, mean)`` for ``se == 0``, nan if undefined."""
    if se == 0.0:
        return mean, mean
    if not (math.isfinite(se) and math.isfinite(df) and df > 0):
        return math.nan, math.nan
    half = float(_sc.stdtrit(df, 0.5 + confidence / 2.0)) * se  # scipy.stats.t.ppf(q, df) is stdtrit(df, q)
    return mean - half, mean + half


Bounds = tuple[float, float]
"""``(lo, hi)``: the values an interval's data can take (an env's declared return bounds)."""


def check_bounds(bounds: Sequence[float] | None) -> Bounds | None:
    """``bounds`` as two finite floats ``lo < hi`` (None stays None); anything else is a ``ValueError``."""
    if bounds is None:
        return None
    try:
        lo, hi = (float(b) for b in bounds)
    except (TypeError, ValueError):
        raise ValueError(f"bounds must be two numbers (lo, hi), got {bounds!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ValueError(f"bounds must be finite with lo < hi, got {bounds!r}")
    return lo, hi


def difference_bounds(bounds: Bounds | None) -> Bounds | None:
    """The bounds of ``a - b`` for ``a`` and ``b`` in ``bounds``: ``(lo - hi, hi - lo)``."""
    return None if bounds is None else (bounds[0] - bounds[1], bounds[1] - bounds[0])


#: How far, as a share of the bounds' span, a value may pass declared bounds and still count as inside them: a
#: return summed over steps in floating point can land a few ulps past its bound.
BOUNDS_TOLERANCE = 1e-9


def leaves_bounds(low: float, high: float, bounds: Bounds) -> bool:
    """Whether values from ``low`` to ``high`` pass ``bounds`` by more than :data:`BOUNDS_TOLERANCE`."""
    slack = BOUNDS_TOLERANCE * (bounds[1] - bounds[0])
    return low < bounds[0] - slack or high > bounds[1] + slack


def _check_within(x: FloatArray, bounds: Bounds | None, name: str) -> None:
    if bounds is not None and leaves_bounds(float(x.min()), float(x.max()), bounds):
        raise ValueError(
            f"{name} run from {float(x.min())!r} to {float(x.max())!r}, outside the declared bounds {bounds!r}"
        )


def bounded_constant_interval(value: float, draws: int, bounds: Sequence[float], confidence: float = 0.95) -> Bounds:
    """Exact interval for the mean of a variable known to lie in ``bounds`` when ``draws`` independent draws of it
    all equal ``value`` (module doc, "No variance seen").

    Returns
    -------
    (float, float)
        ``(value - (value - lo) q, value + (hi - value) q)`` with ``q = 1 - ((1 - confidence) / 2)^(1 / draws)``,
        the largest probability of a draw other than ``value`` that the data leave plausible at each end.

    Raises
    ------
    ValueError
        If ``draws < 1``, the bounds are not ``lo < hi`` or do not hold ``value``, or ``confidence`` is out of range.
    """
    lo, hi = check_bounds(bounds)  # type: ignore[misc]
    _check_confidence(confidence)
    if int(draws) != draws or draws < 1:
        raise ValueError(f"draws must be an integer >= 1, got {draws!r}")
    if leaves_bounds(value, value, (lo, hi)):
        raise ValueError(f"value {value!r} lies outside the bounds {(lo, hi)!r}")
    value = min(max(value, lo), hi)  # a round-off past a bound is the bound
    q = 1.0 - ((1.0 - confidence) / 2.0) ** (1.0 / draws)
    return value - (value - lo) * q, value + (hi - value) * q


def bounded_constant_p(value: float, draws: int, bounds: Sequence[float], null: float = 0.0) -> float:
    """Two-sided p of ``mean == null`` when ``draws`` independent draws in ``bounds`` all equal ``value``: twice the
    largest probability of that outcome under the null, ``((hi - null) / (hi - value))^draws`` for ``value < null``
    (``((null - lo) / (value - lo))^draws`` above it), capped at 1; 1 at ``value == null``, 0 for a null outside
    the bounds. It rejects at level ``alpha`` exactly when :func:`bounded_constant_interval` at ``1 - alpha``
    excludes the null."""
    lo, hi = check_bounds(bounds)  # type: ignore[misc]
    if value == null:
        return 1.0
    if not lo <= null <= hi:
        return 0.0
    tail = ((hi - null) / (hi - value)) ** draws if value < null else ((null - lo) / (value - lo)) ** draws
    return float(min(1.0, 2.0 * tail))


def _clip(ci: tuple[float, float], bounds: Bounds | None) -> tuple[float, float]:
    """An interval cut to ``bounds`` (nan ends stay nan)."""
    if bounds is None:
        return ci
    lo, hi = ci
    return (max(lo, bounds[0]) if math.isfinite(lo) else lo, min(hi, bounds[1]) if math.isfinite(hi) else hi)


def t_interval(x: ArrayLike, confidence: float = 0.95, bounds: Sequence[float] | None = None) -> tuple[float, float]:
    """Student t confidence interval of the mean of a 1-D sample (df ``n - 1``).

    Parameters
    ----------
    x : array_like
        1-D sample, e.g. one mean score per seed.
    confidence : float
        Coverage level in (0, 1).
    bounds : (float, float), optional
        The values ``x`` can take: the interval is clipped to them, and a constant sample gets the bounded interval.

    Returns
    -------
    (float, float)
        ``mean(x) ± t_{(1 + confidence) / 2, n - 1} * std(x, ddof=1) / sqrt(n)``, clipped to ``bounds``. A constant
        sample shows no variance, which is not certainty: it gets :func:`bounded_constant_interval` over its ``n``
        values where ``bounds`` are given, else ``(nan, nan)`` (no interval can be given).

    Raises
    ------
    ValueError
        If ``x`` has fewer than 2 values or is not finite, lies outside ``bounds``, or ``confidence`` is out of
        range.
    """
    arr = _as_sample(x)
    _check_confidence(confidence)
    box = check_bounds(bounds)
    if arr.size < 2:
        raise ValueError(f"a t interval needs at least 2 values, got {arr.size}")
    _check_within(arr, box, "the values")
    if _is_constant(arr):
        if box is None:
            return math.nan, math.nan
        return bounded_constant_interval(float(arr[0]), arr.size, box, confidence)
    return _clip(_t_bounds(float(arr.mean()), _std1(arr) / math.sqrt(arr.size), arr.size - 1.0, confidence), box)


def _two_sided_t_power(noncentrality: float, df: float, t_crit: float) -> float:
    """P(|T| > t_crit) for T noncentral t(df, noncentrality); each tail as an upper tail (scipy's lower tail of nct
    can come back nan where it is negligible, and a nan tail that small counts as 0)."""
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        upper = float(_st.nct.sf(t_crit, df, noncentrality))
        lower = float(_st.nct.sf(t_crit, df, -noncentrality))
    return (upper if math.isfinite(upper) else 0.0) + (lower if math.isfinite(lower) else 0.0)


@functools.lru_cache(maxsize=1024)
def _noncentrality_for_power(df: float, alpha: float, power: float) -> float:
    t_crit = float(_st.t.ppf(1.0 - alpha / 2.0, df))

    def shortfall(nc: float) -> float:
        return _two_sided_t_power(nc, df, t_crit) - power

    hi = t_crit + float(_st.norm.ppf(power)) + 1.0
    while shortfall(hi) < 0.0:
        hi *= 2.0
    from scipy.optimize import brentq

    return float(brentq(shortfall, 0.0, hi, xtol=1e-10, rtol=1e-12))


def min_detectable_difference(se: float, df: float, alpha: float = 0.05, power: float = 0.8) -> float:
    """Smallest true difference a two-sided t test detects with probability ``power`` (the design's MDE).

    Parameters
    ----------
    se : float
        The test's standard error, from the observed SD (e.g. ``sd(seed differences) / sqrt(n_seeds)``, or Welch's
        ``sqrt(s_a²/n_a + s_b²/n_b)``).
    df : float
        The test's degrees of freedom (``n - 1`` for a one-sample or paired t, Welch–Satterthwaite for Welch).
    alpha : float
        Two-sided level of the test (not Holm-adjusted).
    power : float
        Target power, in (alpha, 1).

    Returns
    -------
    float
        ``λ * se`` where ``λ`` is the noncentrality at which a noncentral t with ``df`` df exceeds
        ``t_{1 - alpha/2, df}`` in absolute value with probability ``power`` (scipy.stats.nct, solved with brentq).
        0 when ``se == 0``; nan when ``se`` or ``df`` is nan or ``df <= 0``.

    Raises
    ------
    ValueError
        If ``alpha`` or ``power`` is out of range.
    """
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must lie strictly between 0 and 1, got {alpha!r}")
    if not alpha < power < 1.0:
        raise ValueError(f"power must lie strictly between alpha and 1, got {power!r}")
    se, df = float(se), float(df)
    if se == 0.0:
        return 0.0
    if not (math.isfinite(se) and math.isfinite(df) and df > 0):
        return math.nan
    return _noncentrality_for_power(df, float(alpha), float(power)) * se


@dataclass(frozen=True)
class _OneSample:
    mean: float
    se: float
    df: float
    ci_low: float
    ci_high: float
    t: float
    p: float
    d_z: float
    mde: float


def _one_sample_t(d: FloatArray, confidence: float, alpha: float, power: float) -> _OneSample:
    """One-sample t of ``mean(d) = 0`` (df ``n - 1``), its t interval, ``d_z`` and MDE; degenerate cases settled:
    all zeros give ``t = d_z = 0``, ``p = 1``; a constant non-zero ``c`` gives ``t = d_z = ±inf``, ``p = 0``."""
    n = d.size
    df = float(n - 1)
    mean = float(d.mean())
    if not np.any(d):
        return _OneSample(0.0, 0.0, df, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0)
    if _is_constant(d):
        c = float(d[0])
        inf = math.copysign(math.inf, c)
        return _OneSample(c, 0.0, df, c, c, inf, 0.0, inf, 0.0)
    sd = float(np.std(d, ddof=1))
    se = sd / math.sqrt(n)
    t = mean / se
    p = float(min(1.0, 2.0 * _st.t.sf(abs(t), df)))
    ci_low, ci_high = _t_bounds(mean, se, df, confidence)
    return _OneSample(mean, se, df, ci_low, ci_high, t, p, mean / sd, min_detectable_difference(se, df, alpha, power))


# ----------------------------------------------------------------------------------------------------------------------
# summary of one method


@dataclass(frozen=True)
class Summary:
    """Summary of one method's scores over seeds x episodes (see :func:`summarize`)."""

    seeds: int
    episodes: int
    mean: float
    std: float
    se: float
    ci_low: float
    ci_high: float
    iqm_seeds: float
    iqm_episodes: float
    median: float
    ci_unit: str
    """``"seeds"`` (t interval over seed means) or ``"episodes"`` (one seed: t interval over its episodes)."""
    ci_df: float | None
    """Degrees of freedom of the t interval (``seeds - 1`` or ``episodes - 1``); None for one episode (JSON
    null)."""

    def as_dict(self) -> dict[str, float | int | str | None]:
        """Fields as a plain ``dict`` (e.g. one row of a report table)."""
        return asdict(self)


def summarize(groups: Sequence[ArrayLike], confidence: float = 0.95, bounds: Sequence[float] | None = None) -> Summary:
    """Summarise one method's episode scores, grouped by seed.

    Parameters
    ----------
    groups : sequence of array_like
        One 1-D sample of episode scores per seed (run).
    confidence : float
        Coverage of the interval.
    bounds : (float, float), optional
        The values a score can take (the env's declared return bounds): the interval is clipped to them, and a
        sample with no variance gets the bounded interval (:func:`t_interval`); without them it gets none (nan).

    Returns
    -------
    Summary
        ``mean``: mean of the seed means (each seed weighs the same). ``std``: sample std (ddof=1) of all episodes
        pooled, nan for a single episode. ``se``: ``std(seed means, ddof=1) / sqrt(G)`` when there are ``G > 1``
        seeds, else ``std(episodes, ddof=1) / sqrt(n)`` (nan for one episode). ``ci_low``/``ci_high``: with
        ``G >= 2`` seeds the t interval over the seed means, ``mean ± t_{G-1} * se`` (``ci_unit="seeds"``,
        ``ci_df=G-1``; on common episodes an interval for the method on these episodes, see :func:`crossed_mean`
        for its expected return); with one seed the t interval over its episodes (``ci_unit="episodes"``,
        ``ci_df=n-1``; nan for one episode), an interval for that one trained policy, not for the method: the
        interval ``rpt report`` gives the same episodes. ``iqm_seeds``: IQM of the seed means. ``iqm_episodes``
        and ``median``: of the pooled episodes.

    Raises
    ------
    ValueError
        If ``groups`` is empty or any group is empty or not finite.
    """
    gs = _as_groups(groups)
    pooled = np.concatenate(gs)
    group_means = np.array([g.mean() for g in gs])
    n_seeds, n_episodes = len(gs), int(pooled.size)
    std = _std1(pooled)
    ci_df: float | None
    if n_seeds > 1:
        se = _std1(group_means) / math.sqrt(n_seeds)
        ci_low, ci_high = t_interval(group_means, confidence=confidence, bounds=bounds)
        ci_unit, ci_df = "seeds", float(n_seeds - 1)
    else:
        # One estimator for one policy's mean over episodes, in rpt eval, rpt show and rpt report alike: the t
        # interval over the episodes (on skewed HeMAC-like returns it covers 0.83 at 20 episodes and 0.93 at 200,
        # the percentile bootstrap it replaced 0.82 and 0.94; tests/test_calibration.py).
        se = std / math.sqrt(n_episodes)
        ci_low, ci_high = (
            t_interval(gs[0], confidence=confidence, bounds=bounds) if n_episodes > 1 else (math.nan, math.nan)
        )
        ci_unit, ci_df = "episodes", float(n_episodes - 1) if n_episodes > 1 else None
    return Summary(
        seeds=n_seeds,
        episodes=n_episodes,
        mean=float(group_means.mean()),
        std=std,
        se=se,
        ci_low=ci_low,
        ci_high=ci_high,
        iqm_seeds=iqm(group_means),
        iqm_episodes=iqm(pooled),
        median=float(np.median(pooled)),
        ci_unit=ci_unit,
        ci_df=ci_df,
    )


# ----------------------------------------------------------------------------------------------------------------------
# comparisons


@dataclass(frozen=True)
class PairedResult:
    """Result of :func:`paired_comparison` (``diff = a - b`` per episode; unit: episodes)."""

    n: int
    mean_a: float
    mean_b: float
    mean_diff: float
    ci_low: float
    ci_high: float
    t: float
    p_t: float
    p_wilcoxon: float
    d_z: float
    df: float
    se: float
    mde: float

    def as_dict(self) -> dict[str, float | int]:
        """Fields as a plain ``dict``."""
        return asdict(self)


def paired_comparison(
    a: ArrayLike, b: ArrayLike, confidence: float = 0.95, alpha: float = 0.05, power: float = 0.8
) -> PairedResult:
    """Compare two fixed policies scored on the same episodes (common random numbers); unit: episodes.

    Parameters
    ----------
    a, b : array_like
        ``a[i]`` and ``b[i]`` are the scores of the two policies on episode ``i``.
    confidence : float
        Coverage of the t interval of ``mean(a - b)``.
    alpha, power
        For the minimum detectable difference (:func:`min_detectable_difference`).

    Returns
    -------
    PairedResult
        Paired t-test (df ``n - 1``; the same t and p as ``scipy.stats.ttest_rel``), two-sided Wilcoxon signed-rank
        test (``scipy.stats.wilcoxon``, zero differences dropped), ``d_z = mean(diff) / std(diff, ddof=1)``, the t
        interval ``mean ± t_{n-1} * se``, ``se = std(diff, ddof=1) / sqrt(n)`` and ``mde``. The episodes are the
        unit: this is the analysis for one seed per method, and it says nothing about between-seed variance.

        Degenerate cases, settled here rather than by scipy (which would warn or return nan):

        * every difference is zero: ``t = 0``, ``p_t = 1``, ``p_wilcoxon = 1``, ``d_z = 0``, CI ``(0, 0)``;
        * every difference is the same non-zero value ``c``: ``t = d_z = ±inf`` (sign of ``c``) and ``p_t = 0``
          (the limit as the spread goes to 0), CI ``(c, c)``; ``p_wilcoxon`` is scipy's (finite: it only uses
          ranks).

    Raises
    ------
    ValueError
        If the lengths differ, there are fewer than 2 pairs, or the values are not finite.
    """
    xa = _as_sample(a, name="a")
    xb = _as_sample(b, name="b")
    if xa.size != xb.size:
        raise ValueError(f"paired samples must have the same length, got {xa.size} and {xb.size}")
    n = int(xa.size)
    if n < 2:
        raise ValueError(f"a paired comparison needs at least 2 pairs, got {n}")
    _check_confidence(confidence)
    diff = xa - xb
    one = _one_sample_t(diff, confidence, alpha, power)
    if not np.any(diff):
        p_w = 1.0
    else:
        # Wilcoxon: older scipy warns (UserWarning) when zeros/ties force the normal approximation; the p-value is
        # still the one we want, so the notice is silenced.
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            warnings.simplefilter("ignore", RuntimeWarning)
            p_w = float(_st.wilcoxon(diff, alternative="two-sided").pvalue)
    return PairedResult(
        n=n,
        mean_a=float(xa.mean()),
        mean_b=float(xb.mean()),
        mean_diff=float(diff.mean()),
        ci_low=one.ci_low,
        ci_high=one.ci_high,
        t=one.t,
        p_t=one.p,
        p_wilcoxon=p_w,
        d_z=one.d_z,
        df=one.df,
        se=one.se,
        mde=one.mde,
    )


@dataclass(frozen=True)
class SeedPairedResult:
    """Result of :func:`seed_paired_comparison` (one difference per seed; unit: seeds)."""

    n: int
    mean_diff: float
    sd: float
    se: float
    df: float
    ci_low: float
    ci_high: float
    t: float
    p: float
    d_z: float
    mde: float

    def as_dict(self) -> dict[str, float | int]:
        """Fields as a plain ``dict``."""
        return asdict(self)


def seed_paired_comparison(
    diffs: ArrayLike, confidence: float = 0.95, alpha: float = 0.05, power: float = 0.8
) -> SeedPairedResult:
    """One-sample t over per-seed differences against a fixed reference; unit: seeds.

    Parameters
    ----------
    diffs : array_like
        One number per seed ``j``: the mean, over the episodes seed ``j`` shares with the reference, of the
        method's score minus the reference's (a scripted team, a one-seed run, or for a ZSC gap the same seed's
        self-play).
    confidence : float
        Coverage of the t interval of the mean difference.
    alpha, power
        For the minimum detectable difference (:func:`min_detectable_difference`).

    Returns
    -------
    SeedPairedResult
        ``t = mean / (sd / sqrt(n))`` with ``n - 1`` df and its two-sided p, the t interval, ``d_z = mean / sd``
        (in units of the between-seed SD of the differences) and ``mde``. Between-seed variance is in ``sd``, so
        the test keeps its level whatever the ratio of seed to episode variance (tests/test_calibration.py).
        Degenerate cases as in :func:`paired_comparison` (all zero: ``t = 0, p = 1``; constant ``c != 0``:
        ``t = ±inf, p = 0``).

    Raises
    ------
    ValueError
        If there are fewer than 2 seeds, or the values are not finite.
    """
    d = _as_sample(diffs, name="diffs")
    if d.size < 2:
        raise ValueError(
            f"a test over seeds needs at least 2 seeds, got {d.size}: a single run gives no estimate of "
            "between-seed variance"
        )
    _check_confidence(confidence)
    one = _one_sample_t(d, confidence, alpha, power)
    return SeedPairedResult(
        n=int(d.size),
        mean_diff=one.mean,
        sd=_std1(d),
        se=one.se,
        df=one.df,
        ci_low=one.ci_low,
        ci_high=one.ci_high,
        t=one.t,
        p=one.p,
        d_z=one.d_z,
        mde=one.mde,
    )


@dataclass(frozen=True)
class UnpairedResult:
    """Result of :func:`seed_comparison` (``diff = mean(a) - mean(b)``; unit: seeds)."""

    n_a: int
    n_b: int
    mean_a: float
    mean_b: float
    diff: float
    ci_low: float
    ci_high: float
    welch_t: float
    p_welch: float
    mwu_u: float
    p_mwu: float
    hedges_g: float
    df: float
    se: float
    mde: float

    def as_dict(self) -> dict[str, float | int]:
        """Fields as a plain ``dict``."""
        return asdict(self)


def _hedges_g(xa: FloatArray, xb: FloatArray) -> float:
    n_a, n_b = xa.size, xb.size
    if _is_constant(xa) and _is_constant(xb):
        # Pooled sd is exactly 0: no effect if the (exact) constants agree, otherwise an infinite one.
        if xa[0] == xb[0]:
            return 0.0
        return math.copysign(math.inf, float(xa[0] - xb[0]))
    var_a = float(np.var(xa, ddof=1))
    var_b = float(np.var(xb, ddof=1))
    s_p = math.sqrt(((n_a - 1) * var_a + (n_b - 1) * var_b) / (n_a + n_b - 2))
    j = 1.0 - 3.0 / (4.0 * (n_a + n_b) - 9.0)
    return float(xa.mean() - xb.mean()) / s_p * j


def welch_df(a: ArrayLike, b: ArrayLike) -> tuple[float, float]:
    """Standard error of ``mean(a) - mean(b)`` and its Welch–Satterthwaite degrees of freedom.

    Returns
    -------
    (float, float)
        ``se = sqrt(v_a + v_b)`` with ``v = s² / n`` (ddof=1), and
        ``df = (v_a + v_b)² / (v_a² / (n_a - 1) + v_b² / (n_b - 1))``; ``(0, nan)`` when both samples are constant.

    Raises
    ------
    ValueError
        If either sample has fewer than 2 values or is not finite.
    """
    xa = _as_sample(a, name="a")
    xb = _as_sample(b, name="b")
    if xa.size < 2 or xb.size < 2:
        raise ValueError(f"Welch's df needs at least 2 values per sample, got {xa.size} and {xb.size}")
    v_a = (_std1(xa) ** 2) / xa.size
    v_b = (_std1(xb) ** 2) / xb.size
    total = v_a + v_b
    if total == 0.0:
        return 0.0, math.nan
    df = total**2 / (v_a**2 / (xa.size - 1) + v_b**2 / (xb.size - 1))
    return math.sqrt(total), float(df)


@dataclass(frozen=True)
class WelchResult:
    """Result of :func:`welch_test` (``diff = mean(a) - mean(b)``)."""

    diff: float
    se: float
    df: float
    t: float
    p: float
    ci_low: float
    ci_high: float

    def as_dict(self) -> dict[str, float]:
        """Fields as a plain ``dict``."""
        return asdict(self)


def welch_test(a: ArrayLike, b: ArrayLike, confidence: float = 0.95) -> WelchResult:
    """Welch's t-test and t interval for ``mean(a) - mean(b)`` with the Welch–Satterthwaite df.

    Parameters
    ----------
    a, b : array_like
        Per-seed mean scores of two independently trained methods (at least 2 each).
    confidence : float
        Coverage of the interval ``diff ± t_{(1 + confidence) / 2, df} * se``.

    Returns
    -------
    WelchResult
        ``se`` and ``df`` from :func:`welch_df`, ``t = diff / se`` and ``p = 2 * P(T_df > |t|)`` (the same as
        ``scipy.stats.ttest_ind(a, b, equal_var=False)``). Both samples constant (``se = 0``): the interval is
        ``(diff, diff)``, ``df`` nan, and ``t``/``p`` are nan for equal constants, ``±inf``/0 for different ones.

    Raises
    ------
    ValueError
        If either sample has fewer than 2 values or is not finite, or ``confidence`` is out of range.
    """
    xa = _as_sample(a, name="a")
    xb = _as_sample(b, name="b")
    _check_confidence(confidence)
    se, df = welch_df(xa, xb)
    diff = float(xa.mean() - xb.mean())
    if se == 0.0:
        t = math.nan if diff == 0.0 else math.copysign(math.inf, diff)
        p = math.nan if diff == 0.0 else 0.0
    else:
        t = diff / se
        p = float(min(1.0, 2.0 * _st.t.sf(abs(t), df)))
    ci_low, ci_high = _t_bounds(diff, se, df, confidence)
    return WelchResult(diff=diff, se=se, df=df, t=t, p=p, ci_low=ci_low, ci_high=ci_high)


def seed_comparison(
    a: ArrayLike, b: ArrayLike, confidence: float = 0.95, alpha: float = 0.05, power: float = 0.8
) -> UnpairedResult:
    """Compare two methods through their per-seed mean scores (independent runs); unit: seeds.

    Parameters
    ----------
    a, b : array_like
        Per-seed mean scores of method A and method B; lengths may differ.
    confidence : float
        Coverage of the Welch t interval of ``mean(a) - mean(b)``.
    alpha, power
        For the minimum detectable difference (:func:`min_detectable_difference`).

    Returns
    -------
    UnpairedResult
        Welch's t-test (:func:`welch_test`, the same t and p as ``scipy.stats.ttest_ind(..., equal_var=False)``)
        with its Welch–Satterthwaite ``df`` and ``se``, the Welch t interval ``diff ± t_df * se``, two-sided
        Mann-Whitney U
        (``scipy.stats.mannwhitneyu``; ``mwu_u`` is the U statistic of ``a``, i.e. the number of pairs with
        ``a > b`` plus half the ties), Hedges' g and ``mde``.

        Zero variance: if both groups are constant, ``se = 0``, the interval is ``(diff, diff)``, ``mde = 0``,
        ``df`` is nan, ``hedges_g`` is 0 when the constants are equal and ``±inf`` otherwise, and
        ``welch_t``/``p_welch`` are nan for equal constants, ``±inf`` and 0 for different ones (as scipy gives
        them).

    Raises
    ------
    ValueError
        If either group has fewer than 2 values, or values are not finite.
    """
    xa = _as_sample(a, name="a")
    xb = _as_sample(b, name="b")
    for name, arr in (("a", xa), ("b", xb)):
        if arr.size < 2:
            raise ValueError(
                f"seed_comparison needs at least 2 seeds per method, got {arr.size} in {name}: "
                "a single run gives no estimate of between-seed variance"
            )
    welch = welch_test(xa, xb, confidence=confidence)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        mwu = _st.mannwhitneyu(xa, xb, alternative="two-sided")

    return UnpairedResult(
        n_a=int(xa.size),
        n_b=int(xb.size),
        mean_a=float(xa.mean()),
        mean_b=float(xb.mean()),
        diff=welch.diff,
        ci_low=welch.ci_low,
        ci_high=welch.ci_high,
        welch_t=welch.t,
        p_welch=welch.p,
        mwu_u=float(mwu.statistic),
        p_mwu=float(mwu.pvalue),
        hedges_g=_hedges_g(xa, xb),
        df=welch.df,
        se=welch.se,
        mde=min_detectable_difference(welch.se, welch.df, alpha, power),
    )


# ----------------------------------------------------------------------------------------------------------------------
# crossed random effects: seeds x episodes, seeds x partners x episodes (common random numbers)


class CrossedMoments(NamedTuple):
    """Grand mean, the crossed random-effects variance of it and its Satterthwaite df, one per study.

    Arrays of the shape of the batch axes (0-d for one study); see :func:`crossed_moments`.
    """

    mean: FloatArray
    var: FloatArray
    df: FloatArray
    positive_only: NDArray[np.bool_]
    """True where a variance component's estimate was negative and set to 0 (``var`` then differs from the
    unbiased inclusion-exclusion sum)."""


def _as_array(x: ArrayLike, name: str) -> FloatArray:
    """``x`` as a non-empty array of finite floats; a ragged nesting is a ``ValueError`` that says so."""
    try:
        arr = np.asarray(x, dtype=np.float64)
    except ValueError as exc:
        raise ValueError(
            f"{name} is ragged or not numeric ({exc}): a balanced design needs one value per cell, the same number "
            "of episodes (partners) for every seed"
        ) from None
    if arr.size == 0:
        raise ValueError(f"{name} is empty (shape {arr.shape})")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains non-finite values (nan or inf)")
    return arr


def _check_factors(arr: FloatArray, factors: Sequence[str], name: str) -> tuple[str, ...]:
    names = tuple(factors) if not isinstance(factors, str) else (factors,)
    if not all(isinstance(f, str) and f for f in names):
        raise ValueError(f"factors must be non-empty strings, got {names!r}")
    if len(set(names)) != len(names):
        raise ValueError(f"factor names must be distinct, got {names!r}")
    if arr.ndim != len(names):
        raise ValueError(
            f"{name} has {arr.ndim} axes (shape {arr.shape}) but {len(names)} factors were named {names!r}: "
            "name one factor per axis"
        )
    return names


#: Quantile of each mean square's chi-square law in the df of :func:`crossed_mean` (module doc, "Crossed random
#: effects"): the df is Satterthwaite's of the mean squares scaled by ``df_T / chi2.ppf(DF_QUANTILE, df_T)``.
DF_QUANTILE = 0.3


@functools.lru_cache(maxsize=4096)
def _df_scale(df_term: int, df_quantile: float | None) -> float:
    """``df_T / chi2_{df_T}(q)``, the factor from a mean square to its one-sided ``1 - q`` upper bound."""
    if df_quantile is None:
        return 1.0
    return float(df_term / _st.chi2.ppf(df_quantile, df_term))


def _crossed_moments(
    x: FloatArray, batch_dims: int, df_quantile: float | None = DF_QUANTILE, truncate: bool = True
) -> CrossedMoments:
    """The variance of the grand mean over the factor axes ``x.shape[batch_dims:]`` from the ANOVA variance
    components, each truncated at 0 (module doc, "Crossed random-effects interval")."""
    axes = tuple(range(batch_dims, x.ndim))
    random_axes = [a for a in axes if x.shape[a] >= 2]
    n_cells = math.prod(x.shape[a] for a in axes)
    mean = x.mean(axis=axes, keepdims=True)
    centred = x - mean  # the effects do not depend on the grand mean; centring first keeps round-off small
    batch_shape = x.shape[:batch_dims]
    subsets = [sub for order in range(1, len(random_axes) + 1) for sub in itertools.combinations(random_axes, order)]
    ms: list[FloatArray] = []
    dfs: list[int] = []
    levels: list[int] = []
    for subset in subsets:
        others = tuple(a for a in axes if a not in subset)
        effect = centred.mean(axis=others, keepdims=True) if others else centred
        for a in subset:
            effect = effect - effect.mean(axis=a, keepdims=True)
        n_levels = math.prod(x.shape[a] for a in subset)
        df_term = math.prod(x.shape[a] - 1 for a in subset)
        # SS_T sums the broadcast effect over all N cells: each level combination repeats N / levels times.
        ms.append((effect**2).sum(axis=axes) * (n_cells / n_levels) / df_term)
        dfs.append(df_term)
        levels.append(n_levels)
    n_terms = len(subsets)
    mean_squares = np.stack(ms, axis=-1) if ms else np.zeros((*batch_shape, 0))
    # The components, largest subsets first: E[MS_T] = sum over U containing T of sigma²_U * N / N_U, so
    # sigma²_T = (MS_T - sum_{U > T} sigma²_U N / N_U) / (N / N_T), set to 0 where that is negative. Each estimate
    # is kept as its coefficients over the mean squares, for Satterthwaite's df.
    coef: dict[tuple[int, ...], FloatArray] = {}
    clipped = np.zeros(batch_shape, dtype=bool)
    for i in sorted(range(n_terms), key=lambda k: -len(subsets[k])):
        own = set(subsets[i])
        c = np.zeros((*batch_shape, n_terms))
        c[..., i] = 1.0
        for j, sup in enumerate(subsets):
            if len(sup) > len(own) and own < set(sup):
                c = c - coef[sup] * (n_cells / levels[j])
        c = c / (n_cells / levels[i])
        value = (c * mean_squares).sum(axis=-1)
        negative = (value < 0.0) if truncate else np.zeros(batch_shape, dtype=bool)
        clipped |= negative
        coef[subsets[i]] = np.where(negative[..., None], 0.0, c)
    total = np.zeros((*batch_shape, n_terms))
    for i, subset in enumerate(subsets):
        total = total + coef[subset] / levels[i]
    terms = total * mean_squares
    var = terms.sum(axis=-1)
    if truncate:
        var = np.maximum(var, 0.0)
    scale = np.array([_df_scale(d, df_quantile) for d in dfs]) if dfs else np.zeros(0)
    u = terms * scale
    num, den = u.sum(axis=-1), (u**2 / np.array(dfs, dtype=float)).sum(axis=-1) if dfs else np.zeros(batch_shape)
    # A combination whose scaled sum is not positive (negative coefficients outweighing) takes the df of its
    # positive terms alone.
    pos = np.where(u > 0.0, u, 0.0)
    bad = num <= 0.0
    num = np.where(bad, pos.sum(axis=-1), num)
    den = np.where(bad, (pos**2 / np.array(dfs, dtype=float)).sum(axis=-1) if dfs else den, den)
    flat = x.reshape((*batch_shape, -1))
    constant = np.all(flat == flat[..., :1], axis=-1)  # exact: a variance through the mean may be ~1e-33, not 0
    var = np.where(constant, 0.0, var)
    with np.errstate(divide="ignore", invalid="ignore"):
        df = np.where((var > 0.0) & (den > 0.0), num**2 / den, np.nan)
    # A constant study's mean is its value exactly (the mean of n copies of 0.1 is not always 0.1).
    exact_mean = np.where(constant, flat[..., 0], mean.reshape(batch_shape))
    return CrossedMoments(mean=exact_mean, var=var, df=df, positive_only=np.asarray(clipped & ~constant))


def crossed_moments(
    values: ArrayLike, batch_dims: int = 0, df_quantile: float | None = DF_QUANTILE, truncate: bool = True
) -> CrossedMoments:
    """Grand mean, crossed random-effects variance and Satterthwaite df of many balanced studies at once.

    The vectorised core of :func:`crossed_mean` (which adds the interval, the test and the MDE for one study), for
    simulations that run thousands of studies: ``values[i_1, ..., i_b, ...]`` is study ``(i_1, ..., i_b)`` over
    the remaining axes, every one of them a random factor.

    Parameters
    ----------
    values : array_like
        Finite numbers; the first ``batch_dims`` axes index studies, the others are the factors (one observation
        per cell). Axes of size 1 are held fixed and drop out.
    batch_dims : int
        Number of leading axes that index studies.
    df_quantile : float or None
        The df's scaling of each mean square (:data:`DF_QUANTILE`, module doc); None gives plain Satterthwaite.
    truncate : bool
        Set a negative variance component's estimate to 0 (the default, module doc); False gives the unbiased
        inclusion-exclusion sum, which can be near 0 or negative.

    Returns
    -------
    CrossedMoments
        ``mean``, ``var`` (the sum over the factors' subsets of each variance component's estimate over the product
        of its factors' sizes, the components truncated at 0, flagged in ``positive_only``; exactly 0 for a
        constant study) and ``df`` (Satterthwaite over the combination of mean squares that makes ``var``, each
        scaled by ``df_quantile``; nan where ``var`` is 0).

    Raises
    ------
    ValueError
        If the values are empty or not finite, or no factor axis has 2 levels or more.
    """
    x = _as_array(values, "values")
    if int(batch_dims) != batch_dims or not 0 <= batch_dims < x.ndim:
        raise ValueError(f"batch_dims must be an integer in [0, {x.ndim - 1}] for shape {x.shape}, got {batch_dims!r}")
    if all(s < 2 for s in x.shape[batch_dims:]):
        raise ValueError(
            f"no factor has 2 levels or more (factor sizes {x.shape[batch_dims:]}): there is no variance to estimate"
        )
    if df_quantile is not None and not 0.0 < df_quantile < 1.0:
        raise ValueError(f"df_quantile must lie strictly between 0 and 1 (or be None), got {df_quantile!r}")
    return _crossed_moments(x, int(batch_dims), df_quantile, truncate)


@dataclass(frozen=True)
class CrossedEstimate:
    """Result of :func:`crossed_mean` and :func:`crossed_difference` (see the module doc's definitions)."""

    mean: float
    se: float
    df: float
    """Satterthwaite degrees of freedom of ``se`` (nan when ``se`` is 0)."""
    ci_low: float
    ci_high: float
    t: float
    p: float
    """Two-sided p of ``mean == 0`` (t on ``df``)."""
    mde: float
    factors: tuple[str, ...]
    sizes: tuple[int, ...]
    estimand: str
    """What the interval covers, in one line."""
    positive_only: bool = False
    """True when the unbiased variance was not positive and ``se`` comes from its positive terms (conservative)."""
    no_variance: bool = False
    """True when every value was the same: the interval is the bounded one (module doc, "No variance seen") over
    ``draws`` independent draws, or nan without bounds; ``t`` and ``mde`` are nan."""
    draws: int = 0
    """Independent draws the bounded interval rests on (0 unless ``no_variance``)."""

    def as_dict(self) -> dict[str, float | str | bool]:
        """Fields as a flat ``dict`` (one CSV row): ``factors`` and ``sizes`` joined with ``" x "``."""
        out: dict[str, float | str | bool] = {k: v for k, v in asdict(self).items() if k not in ("factors", "sizes")}
        out["factors"] = " x ".join(self.factors)
        out["sizes"] = " x ".join(str(s) for s in self.sizes)
        return out


def _join(names: Sequence[str]) -> str:
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


def _estimand(what: str, names: Sequence[str], sizes: Sequence[int]) -> str:
    random = [n for n, s in zip(names, sizes, strict=True) if s >= 2]
    fixed = [n for n, s in zip(names, sizes, strict=True) if s < 2]
    label = f"{what} over {_join(random)} (random)"
    if fixed:
        label += f", given the one {_join(fixed)}"
    return label


def _crossed_estimate(
    z: FloatArray,
    names: tuple[str, ...],
    what: str,
    confidence: float,
    alpha: float,
    power: float,
    bounds: Bounds | None = None,
) -> CrossedEstimate:
    _check_confidence(confidence)
    if all(s < 2 for s in z.shape):
        raise ValueError(f"every factor of {names!r} has one level (sizes {z.shape}): there is no variance to estimate")
    _check_within(z, bounds, "the values")
    moments = _crossed_moments(z, 0)
    mean, var, df = float(moments.mean), float(moments.var), float(moments.df)
    se = math.sqrt(var)
    draws = 0
    if se == 0.0:
        # No variance seen: the bounded interval over one cell per level of every random factor, or none.
        draws = min(s for s in z.shape if s >= 2)
        t = mde = math.nan
        if bounds is None:
            p, (ci_low, ci_high) = math.nan, (math.nan, math.nan)
        else:
            p = bounded_constant_p(mean, draws, bounds)
            ci_low, ci_high = bounded_constant_interval(mean, draws, bounds, confidence)
    else:
        t = mean / se
        p = float(min(1.0, 2.0 * _st.t.sf(abs(t), df)))
        ci_low, ci_high = _clip(_t_bounds(mean, se, df, confidence), bounds)
        mde = min_detectable_difference(se, df, alpha, power)
    return CrossedEstimate(
        mean=mean,
        se=se,
        df=df,
        ci_low=ci_low,
        ci_high=ci_high,
        t=t,
        p=p,
        mde=mde,
        factors=names,
        sizes=tuple(int(s) for s in z.shape),
        estimand=_estimand(what, names, z.shape),
        positive_only=bool(moments.positive_only),
        no_variance=se == 0.0,
        draws=draws,
    )


def crossed_mean(
    values: ArrayLike,
    factors: Sequence[str],
    confidence: float = 0.95,
    alpha: float = 0.05,
    power: float = 0.8,
    bounds: Sequence[float] | None = None,
) -> CrossedEstimate:
    """Grand mean of a balanced array of crossed random factors, with an interval for its expectation.

    Parameters
    ----------
    values : array_like
        One value per cell, an axis per factor: ``(seeds, episodes)`` for a method scored on common episodes,
        ``(seeds, partners, episodes)`` for a ZSC pooled over partners, ``zsc - selfplay`` of the same seeds for a
        paired ZSC gap. A factor of size 1 is held fixed (it adds no term).
    factors : sequence of str
        One name per axis, e.g. ``("seed", "episode")``.
    confidence : float
        Coverage of the interval ``mean ± t_{df} * se``.
    alpha, power
        For the minimum detectable difference (:func:`min_detectable_difference`).
    bounds : (float, float), optional
        The values a cell can take (e.g. an env's declared return bounds; for a gap of two returns,
        :func:`difference_bounds`): the interval is clipped to them, and an array with no variance gets the bounded
        interval.

    Returns
    -------
    CrossedEstimate
        ``mean`` the grand mean; ``se`` the square root of the crossed random-effects variance (module doc),
        unbiased whatever the variance components; ``df`` Satterthwaite's; the t interval, the two-sided t test of
        ``mean == 0``, ``mde``. The estimand is the expectation over every factor with 2 levels or more, e.g. the
        method's expected return over seeds and episodes, not its mean on these episodes. With one factor this is
        exactly the one-sample t (:func:`t_interval`). Should the unbiased variance come out not positive (possible
        when the interaction mean squares exceed the main effects', rare in practice), ``se`` uses only its
        positive terms, an overestimate, and ``positive_only`` is set. A constant array shows no variance, which is
        not certainty (``no_variance``): ``se = 0``, ``df``, ``t`` and ``mde`` nan, and with ``bounds`` the bounded
        interval over one cell per level of every random factor (``draws``, the smallest random factor's size) and
        its exact p (module doc, "No variance seen"); without bounds no interval and no test (nan).

    Raises
    ------
    ValueError
        If the values are empty, ragged, not finite or outside ``bounds``, the factors do not name the axes one to
        one, or no factor has 2 levels or more.
    """
    z = _as_array(values, "values")
    names = _check_factors(z, factors, "values")
    return _crossed_estimate(z, names, "expected value", confidence, alpha, power, check_bounds(bounds))


def crossed_difference(
    a: ArrayLike,
    b: ArrayLike,
    factors: Sequence[str],
    confidence: float = 0.95,
    alpha: float = 0.05,
    power: float = 0.8,
    bounds: Sequence[float] | None = None,
) -> CrossedEstimate:
    """Difference of two independently trained sides' grand means on shared factors, with an interval for its
    expectation.

    Parameters
    ----------
    a, b : array_like
        Axis 0 is each side's own seeds (sizes may differ; a scripted team or a one-seed run has 1, and is then held
        fixed); the other axes are the shared factors (e.g. partners, episodes), of equal shapes, cell ``[..., j]``
        of ``a`` and of ``b`` played on the same episode ``j``.
    factors : sequence of str
        One name per axis of ``a``; ``factors[0]`` names the seed axis, e.g. ``("seed", "episode")``.
    confidence, alpha, power
        As in :func:`crossed_mean`.
    bounds : (float, float), optional
        The values a cell of ``a`` or ``b`` can take; the difference is bounded by :func:`difference_bounds`.

    Returns
    -------
    CrossedEstimate
        :func:`crossed_mean` of ``Z[i, j, ...] = a[i, ...] - b[j, ...]`` over the factors ``(<seed>_a, <seed>_b,
        *shared)``, whose grand mean is ``mean(a) - mean(b)``: the estimand is the expected difference over both
        sides' seeds and the shared factors. The ``<seed>_a x <seed>_b`` interactions of ``Z`` are zero, so they add
        nothing but round-off. With one seed of ``b`` and no other axis this is the one-sample t of ``a - b``.

    Raises
    ------
    ValueError
        If either side is empty, ragged or not finite, the shapes past axis 0 differ, the factors do not name the
        axes of ``a`` one to one, or no factor of ``Z`` has 2 levels or more.
    """
    xa = _as_array(a, "a")
    xb = _as_array(b, "b")
    names = _check_factors(xa, factors, "a")
    _check_factors(xb, factors, "b")
    if xa.shape[1:] != xb.shape[1:]:
        raise ValueError(
            f"a and b must share every axis but the seeds: shapes {xa.shape} and {xb.shape} differ past axis 0 "
            "(use the episodes and partners common to both sides)"
        )
    box = check_bounds(bounds)
    _check_within(xa, box, "a")
    _check_within(xb, box, "b")
    z = xa[:, None, ...] - xb[None, :, ...]
    seed = names[0]
    z_names = (f"{seed}_a", f"{seed}_b", *names[1:])
    return _crossed_estimate(z, z_names, "expected difference a - b", confidence, alpha, power, difference_bounds(box))


# ----------------------------------------------------------------------------------------------------------------------
# cross-play between the seeds of one method


@dataclass(frozen=True)
class CrossplayEstimate:
    """Self-play, cross-play between seeds and their gap for one method (see the module doc).

    From :func:`crossplay_jackknife` (a matrix of cell means: the intervals hold the episodes fixed) or
    :func:`crossplay_estimate` (per-episode cells: the episodes are random too).
    """

    seeds: int
    df: float
    """The smallest of ``self_play_df``, ``cross_play_df`` and ``gap_df`` (all ``seeds - 1`` for the jackknife)."""
    self_play: float
    self_play_ci: tuple[float, float]
    cross_play: float
    cross_play_se: float
    cross_play_ci: tuple[float, float]
    gap: float
    """Cross-play minus self-play: negative when seeds do worse with each other than with themselves."""
    gap_se: float
    gap_ci: tuple[float, float]
    episodes: int = 0
    """Episodes per cell held as a random factor; 0 when the intervals are for these episodes (the jackknife)."""
    self_play_se: float = math.nan
    self_play_df: float = math.nan
    cross_play_df: float = math.nan
    gap_df: float = math.nan
    no_variance: tuple[str, ...] = ()
    """Which of ``"self_play"``, ``"cross_play"`` and ``"gap"`` showed no variance: their intervals are the bounded
    ones (module doc, "No variance seen"), or nan without bounds."""


def _pair_interval(
    value: float, se: float, df: float, constant: bool, draws: int, bounds: Bounds | None, confidence: float
) -> tuple[float, float]:
    """A cross-play quantity's interval: the t interval clipped to ``bounds``; for a quantity whose every cell is
    the same, the bounded interval over ``draws`` disjoint seed pairs, or nan without bounds (as where the SE is 0
    without every cell being the same)."""
    if constant and bounds is not None:
        return bounded_constant_interval(value, draws, bounds, confidence)
    if se == 0.0:
        return math.nan, math.nan
    return _clip(_t_bounds(value, se, df, confidence), bounds)


def _constant_parts(x: FloatArray) -> tuple[bool, bool]:
    """Whether the diagonal and the off-diagonal cells of a cross-play array (``(n, n, ...)``) are each constant."""
    n = x.shape[0]
    off = ~np.eye(n, dtype=bool)
    return _is_constant(x[np.arange(n), np.arange(n)].ravel()), _is_constant(x[off].ravel())


def _cross_and_gap(m: FloatArray) -> tuple[float, float]:
    off = ~np.eye(m.shape[0], dtype=bool)
    cross = float(m[off].mean())
    return cross, cross - float(np.diag(m).mean())


def _check_crossplay_square(m: FloatArray, what: str) -> int:
    if m.ndim < 2 or m.shape[0] != m.shape[1]:
        raise ValueError(f"{what} must be square in its first two axes (guest seed x host seed), got shape {m.shape}")
    n = m.shape[0]
    if n < 3:
        raise ValueError(f"the seed-level jackknife needs at least 3 seeds, got {n}")
    if not np.isfinite(m).all():
        raise ValueError(f"the {what} has non-finite cells")
    return n


def _jackknife_se(m: FloatArray) -> FloatArray:
    """Seed-level jackknife SE of (cross-play, gap) of a cell-mean matrix: each seed's row and column left out."""
    n = m.shape[0]
    keep = np.arange(n)
    loo = np.array([_cross_and_gap(m[np.ix_(keep != i, keep != i)]) for i in range(n)])
    return np.sqrt((n - 1) / n * ((loo - loo.mean(axis=0)) ** 2).sum(axis=0))


def crossplay_jackknife(
    matrix: ArrayLike, confidence: float = 0.95, bounds: Sequence[float] | None = None
) -> CrossplayEstimate:
    """Self-play (t interval over the diagonal), cross-play and the gap (seed-level jackknife intervals) of an
    ``n x n`` cross-play matrix of ``n >= 3`` seeds of one method; rows and columns in the same seed order.

    The cells are means over episodes every cell shares, so the intervals cover self-play and cross-play on those
    episodes; :func:`crossplay_estimate` takes the per-episode cells and covers the method's expectation. With
    ``bounds`` (the values a cell can take) every interval is clipped to them; a quantity whose cells are all the
    same gets the bounded interval (``n`` seeds for self-play, ``n // 2`` disjoint pairs for cross-play and the
    gap), and nan without bounds (module doc, "No variance seen")."""
    m = np.asarray(matrix, dtype=float)
    if m.ndim != 2:
        raise ValueError(f"a cross-play matrix must be square, got shape {m.shape}")
    n = _check_crossplay_square(m, "cross-play matrix")
    _check_confidence(confidence)
    box = check_bounds(bounds)
    _check_within(m, box, "the cross-play cells")
    cross, gap = _cross_and_gap(m)
    se = _jackknife_se(m)
    df = float(n - 1)
    diag = np.diag(m)
    self_constant, cross_constant = _constant_parts(m)
    gap_box = difference_bounds(box)
    return CrossplayEstimate(
        seeds=n,
        df=df,
        self_play=float(diag.mean()),
        self_play_ci=t_interval(diag, confidence, box),
        cross_play=cross,
        cross_play_se=float(se[0]),
        cross_play_ci=_pair_interval(cross, float(se[0]), df, cross_constant, n // 2, box, confidence),
        gap=gap,
        gap_se=float(se[1]),
        gap_ci=_pair_interval(gap, float(se[1]), df, self_constant and cross_constant, n // 2, gap_box, confidence),
        self_play_se=_std1(diag) / math.sqrt(n),
        self_play_df=df,
        cross_play_df=df,
        gap_df=df,
        no_variance=_no_variance(self_constant, cross_constant),
    )


def _no_variance(self_constant: bool, cross_constant: bool) -> tuple[str, ...]:
    flags = (("self_play", self_constant), ("cross_play", cross_constant), ("gap", self_constant and cross_constant))
    return tuple(name for name, flag in flags if flag)


def _jackknife_plus_episodes(jack_se: float, per_episode: FloatArray, n_seeds: int) -> tuple[float, float]:
    """SE and df of ``jackknife variance + var(per-episode means) / E``: df as in :func:`crossed_mean`, the two
    terms (``n - 1`` and ``E - 1`` df) scaled by :data:`DF_QUANTILE` for the df only."""
    n_ep = per_episode.size
    jack = jack_se**2
    episode = 0.0 if _is_constant(per_episode) else float(np.var(per_episode, ddof=1)) / n_ep
    total = jack + episode
    if total == 0.0:
        return 0.0, math.nan
    u_jack = jack * _df_scale(n_seeds - 1, DF_QUANTILE)
    u_episode = episode * _df_scale(n_ep - 1, DF_QUANTILE)
    df = (u_jack + u_episode) ** 2 / (u_jack**2 / (n_seeds - 1) + u_episode**2 / (n_ep - 1))
    return math.sqrt(total), float(df)


def crossplay_estimate(
    cells: ArrayLike, confidence: float = 0.95, bounds: Sequence[float] | None = None
) -> CrossplayEstimate:
    """Self-play, cross-play and their gap from per-episode cross-play returns on common episodes, with intervals
    for the method's expectation over seeds and episodes.

    Parameters
    ----------
    cells : array_like
        Shape ``(n, n, E)``: ``cells[g, h, e]`` is the return of guest seed ``g``'s policy in host seed ``h``'s
        team on episode ``e``, the same ``E`` episodes in every cell; the diagonal is self-play. ``n >= 3``,
        ``E >= 2``.
    confidence : float
        Coverage of the three intervals.
    bounds : (float, float), optional
        The values a cell can take (an env's declared return bounds): every interval is clipped to them, and a
        quantity whose cells are all the same gets the bounded interval (``min(n, E)`` draws for self-play,
        ``min(n // 2, E)`` disjoint seed pairs for cross-play and the gap; nan without bounds).

    Returns
    -------
    CrossplayEstimate
        Self-play: :func:`crossed_mean` of the diagonal ``(n, E)``. Cross-play and the gap: the jackknife over
        seeds of the cell means (as :func:`crossplay_jackknife`) plus ``var_e(c_e) / E``, with ``c_e`` the
        per-episode cross-play (or gap) averaged over the cells, on Satterthwaite df (module doc). ``df`` is the
        smallest of the three df; ``episodes`` is ``E``.

    Raises
    ------
    ValueError
        If the array is not ``(n, n, E)`` with ``n >= 3`` and ``E >= 2``, or has non-finite cells.
    """
    x = _as_array(cells, "cells")
    if x.ndim != 3:
        raise ValueError(f"cross-play cells must have shape (guests, hosts, episodes), got shape {x.shape}")
    n = _check_crossplay_square(x, "cross-play cells")
    n_ep = x.shape[2]
    if n_ep < 2:
        raise ValueError(f"the episode term needs at least 2 episodes per cell, got {n_ep}")
    _check_confidence(confidence)
    box = check_bounds(bounds)
    _check_within(x, box, "the cross-play cells")
    m = x.mean(axis=2)
    cross, gap = _cross_and_gap(m)
    jack = _jackknife_se(m)
    off = ~np.eye(n, dtype=bool)
    diag = x[np.arange(n), np.arange(n)]  # (n, E)
    cross_e = x[off].mean(axis=0)
    gap_e = cross_e - diag.mean(axis=0)
    cross_se, cross_df = _jackknife_plus_episodes(float(jack[0]), cross_e, n)
    gap_se, gap_df = _jackknife_plus_episodes(float(jack[1]), gap_e, n)
    self_moments = _crossed_moments(diag, 0)
    self_play, self_se, self_df = float(self_moments.mean), math.sqrt(float(self_moments.var)), float(self_moments.df)
    self_constant, cross_constant = _constant_parts(x)
    pairs = min(n // 2, n_ep)
    dfs = [d for d in (self_df, cross_df, gap_df) if math.isfinite(d)]
    return CrossplayEstimate(
        seeds=n,
        df=min(dfs) if dfs else math.nan,
        self_play=self_play,
        self_play_ci=_pair_interval(self_play, self_se, self_df, self_constant, min(n, n_ep), box, confidence),
        cross_play=cross,
        cross_play_se=cross_se,
        cross_play_ci=_pair_interval(cross, cross_se, cross_df, cross_constant, pairs, box, confidence),
        gap=gap,
        gap_se=gap_se,
        gap_ci=_pair_interval(
            gap, gap_se, gap_df, self_constant and cross_constant, pairs, difference_bounds(box), confidence
        ),
        episodes=n_ep,
        self_play_se=self_se,
        self_play_df=self_df,
        cross_play_df=cross_df,
        gap_df=gap_df,
        no_variance=_no_variance(self_constant, cross_constant),
    )


# ----------------------------------------------------------------------------------------------------------------------
# multiple comparisons and labels


def holm(pvalues: ArrayLike) -> np.ndarray:
    """Holm-Bonferroni adjusted p-values, in the input order.

    Parameters
    ----------
    pvalues : array_like
        1-D p-values in [0, 1]; nan entries are allowed.

    Returns
    -------
    numpy.ndarray
        Adjusted p-values (float). With the ``m`` non-nan p-values sorted ascending, the ``i``-th (0-based) becomes
        ``max_{k <= i} p_(k) * (m - k)``, capped at 1. Nan entries stay nan and do not count towards ``m``.

    Raises
    ------
    ValueError
        If the input is not 1-D or a p-value lies outside [0, 1].
    """
    p = np.asarray(pvalues, dtype=np.float64)
    if p.ndim == 0:
        p = p.reshape(1)
    if p.ndim != 1:
        raise ValueError(f"pvalues must be 1-D, got an array of shape {p.shape}")
    valid = ~np.isnan(p)
    pv = p[valid]
    if np.any((pv < 0.0) | (pv > 1.0)):
        raise ValueError("p-values must lie in [0, 1]")
    out = np.full(p.shape, np.nan)
    m = pv.size
    if m == 0:
        return out
    order = np.argsort(pv, kind="stable")
    scaled = pv[order] * (m - np.arange(m))
    adjusted_sorted = np.minimum(np.maximum.accumulate(scaled), 1.0)
    adjusted = np.empty(m)
    adjusted[order] = adjusted_sorted
    out[valid] = adjusted
    return out


def cohens_label(d: float) -> str:
    """Conventional size label of a standardised effect, by ``|d|``.

    Returns
    -------
    str
        ``"negligible"`` (< 0.2), ``"small"`` (< 0.5), ``"medium"`` (< 0.8) or ``"large"`` (including ±inf);
        ``"undefined"`` for nan.
    """
    ad = abs(float(d))
    if math.isnan(ad):
        return "undefined"
    if ad < 0.2:
        return "negligible"
    if ad < 0.5:
        return "small"
    if ad < 0.8:
        return "medium"
    return "large"
