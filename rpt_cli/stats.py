"""Statistics behind ``rpt report``: is a difference between two methods real?

Vocabulary
----------
*Episode*
    One evaluation rollout; its score is one number.
*Seed* (run, group)
    One independent training run. A seed is evaluated on several episodes, so the data of one method is a list of
    groups, ``groups[j]`` holding the episode scores of seed ``j``. Seeds are the unit of replication: episodes of the
    same seed share one trained policy and are not independent draws of "the method".

Definitions
-----------
IQM (interquartile mean)
    ``scipy.stats.trim_mean(x, 0.25)``: sort, drop ``int(0.25 * n)`` values at each end, average the rest. Robust to
    a few outlying runs (Agarwal et al., 2021, "Deep RL at the edge of the statistical precipice").
Percentile bootstrap CI
    Resample the sample with replacement ``n_boot`` times, compute the statistic on each resample, and report the
    ``(1 - confidence) / 2`` and ``(1 + confidence) / 2`` quantiles (``numpy.quantile``, linear interpolation) of
    those replicates. The bounds are clipped to the range the statistic can take (for a mean: ``[min(x), max(x)]``)
    so that floating-point round-off cannot put them outside; a constant sample gives exactly ``(c, c)``.
Hierarchical (two-level) bootstrap
    For seeds x episodes: draw ``G`` seeds with replacement, then, for every drawn seed, its ``n_j`` episodes with
    replacement; the replicate is the mean of the resampled seed means (every seed weighs the same, whatever its
    number of episodes). This propagates both between-seed and within-seed variability.
Paired comparison
    ``a[i]`` and ``b[i]`` are the scores of two methods on the same episode ``i`` (same environment seed, common
    random numbers), so the analysis is on ``d = a - b``: paired t-test, Wilcoxon signed-rank test, the effect size
    ``d_z = mean(d) / sd(d)`` and a bootstrap CI of ``mean(d)``.
Unpaired (seed-level) comparison
    ``a`` and ``b`` are per-seed mean scores of two independently trained methods: Welch's t-test, Mann-Whitney U,
    a bootstrap CI of ``mean(a) - mean(b)`` (each group resampled on its own) and Hedges' g, i.e. Cohen's d with the
    pooled standard deviation ``s_p = sqrt(((n_a - 1) s_a² + (n_b - 1) s_b²) / (n_a + n_b - 2))`` times the
    small-sample correction ``J = 1 - 3 / (4 (n_a + n_b) - 9)``.
Holm-Bonferroni
    Step-down correction for a family of ``m`` tests: with the p-values sorted ascending, ``p_(i) * (m - i)`` for
    ``i = 0 .. m - 1``, made monotone by a running maximum and capped at 1.

Conventions
-----------
* Inputs are 1-D array-likes of finite numbers; empty or non-finite input raises ``ValueError``.
* Every random quantity is deterministic given ``seed`` (``numpy.random.default_rng(seed)``). Bootstraps are
  vectorised: an index matrix of shape ``(n_boot, n)`` is drawn in row chunks of bounded size, and the chunking does
  not change the result.
* Degenerate cases (no variability) are settled explicitly, so that no scipy warning escapes; they are documented on
  each function.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats as _st

__all__ = [
    "PairedResult",
    "Summary",
    "UnpairedResult",
    "bootstrap_ci",
    "cohens_label",
    "hierarchical_bootstrap_ci",
    "holm",
    "iqm",
    "paired_comparison",
    "seed_comparison",
    "summarize",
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
    return float(_st.trim_mean(arr, 0.25))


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
        Lower and upper bound. With a single group this is exactly ``bootstrap_ci(groups[0], n_boot, confidence,
        seed)`` (resampling one group out of one is a no-op, so the procedure reduces to the one-level bootstrap).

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

    def as_dict(self) -> dict[str, float | int]:
        """Fields as a plain ``dict`` (e.g. one row of a report table)."""
        return asdict(self)


def summarize(groups: Sequence[ArrayLike], n_boot: int = 10_000, confidence: float = 0.95, seed: int = 0) -> Summary:
    """Summarise one method's episode scores, grouped by seed.

    Parameters
    ----------
    groups : sequence of array_like
        One 1-D sample of episode scores per seed (run).
    n_boot, confidence, seed
        Passed to :func:`hierarchical_bootstrap_ci`.

    Returns
    -------
    Summary
        ``mean``: mean of the seed means (each seed weighs the same). ``std``: sample std (ddof=1) of all episodes
        pooled, nan for a single episode. ``se``: ``std(seed means, ddof=1) / sqrt(G)`` when there are ``G > 1``
        seeds, else ``std(episodes, ddof=1) / sqrt(n)`` (nan for one episode). ``ci_low``/``ci_high``: hierarchical
        bootstrap CI. ``iqm_seeds``: IQM of the seed means. ``iqm_episodes`` and ``median``: of the pooled episodes.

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
    if n_seeds > 1:
        se = _std1(group_means) / math.sqrt(n_seeds)
    else:
        se = std / math.sqrt(n_episodes)
    ci_low, ci_high = hierarchical_bootstrap_ci(gs, n_boot=n_boot, confidence=confidence, seed=seed)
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
    )


# ----------------------------------------------------------------------------------------------------------------------
# comparisons


@dataclass(frozen=True)
class PairedResult:
    """Result of :func:`paired_comparison` (``diff = a - b`` per episode)."""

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

    def as_dict(self) -> dict[str, float | int]:
        """Fields as a plain ``dict``."""
        return asdict(self)


def paired_comparison(
    a: ArrayLike, b: ArrayLike, n_boot: int = 10_000, confidence: float = 0.95, seed: int = 0
) -> PairedResult:
    """Compare two methods scored on the same episodes (common random numbers).

    Parameters
    ----------
    a, b : array_like
        ``a[i]`` and ``b[i]`` are the scores of the two methods on episode ``i``.
    n_boot, confidence, seed
        For the percentile bootstrap CI of ``mean(a - b)``.

    Returns
    -------
    PairedResult
        Paired t-test (``scipy.stats.ttest_rel``), two-sided Wilcoxon signed-rank test (``scipy.stats.wilcoxon``,
        zero differences dropped), ``d_z = mean(diff) / std(diff, ddof=1)`` and the bootstrap CI.

        Degenerate cases, settled here rather than by scipy (which would warn or return nan):

        * every difference is zero: ``t = 0``, ``p_t = 1``, ``p_wilcoxon = 1``, ``d_z = 0``;
        * every difference is the same non-zero value ``c``: ``t = d_z = ±inf`` (sign of ``c``) and ``p_t = 0``
          (the limit as the spread goes to 0); ``p_wilcoxon`` is scipy's (finite: it only uses ranks).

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
    diff = xa - xb
    mean_diff = float(diff.mean())
    ci_low, ci_high = bootstrap_ci(diff, n_boot=n_boot, confidence=confidence, seed=seed)

    if not np.any(diff):
        t, p_t, p_w, d_z = 0.0, 1.0, 1.0, 0.0
    else:
        # Wilcoxon: older scipy warns (UserWarning) when zeros/ties force the normal approximation; the p-value is
        # still the one we want, so the notice is silenced.
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            warnings.simplefilter("ignore", RuntimeWarning)
            p_w = float(_st.wilcoxon(diff, alternative="two-sided").pvalue)
        if _is_constant(diff):
            t = math.copysign(math.inf, diff[0])
            p_t = 0.0
            d_z = t
        else:
            with warnings.catch_warnings():
                # "Precision loss ... nearly identical" for near-constant differences: the result is still usable.
                warnings.simplefilter("ignore", RuntimeWarning)
                res = _st.ttest_rel(xa, xb)
            t, p_t = float(res.statistic), float(res.pvalue)
            d_z = mean_diff / float(np.std(diff, ddof=1))

    return PairedResult(
        n=n,
        mean_a=float(xa.mean()),
        mean_b=float(xb.mean()),
        mean_diff=mean_diff,
        ci_low=ci_low,
        ci_high=ci_high,
        t=t,
        p_t=p_t,
        p_wilcoxon=p_w,
        d_z=d_z,
    )


@dataclass(frozen=True)
class UnpairedResult:
    """Result of :func:`seed_comparison` (``diff = mean(a) - mean(b)``)."""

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


def seed_comparison(
    a: ArrayLike, b: ArrayLike, n_boot: int = 10_000, confidence: float = 0.95, seed: int = 0
) -> UnpairedResult:
    """Compare two methods through their per-seed mean scores (independent runs).

    Parameters
    ----------
    a, b : array_like
        Per-seed mean scores of method A and method B; lengths may differ.
    n_boot, confidence, seed
        For the bootstrap CI of ``mean(a) - mean(b)``, resampling ``a`` and ``b`` independently (``a``'s resamples
        are drawn first from ``default_rng(seed)``, then ``b``'s).

    Returns
    -------
    UnpairedResult
        Welch's t-test (``scipy.stats.ttest_ind(..., equal_var=False)``), two-sided Mann-Whitney U
        (``scipy.stats.mannwhitneyu``; ``mwu_u`` is the U statistic of ``a``, i.e. the number of pairs with
        ``a > b`` plus half the ties), the bootstrap CI and Hedges' g.

        Zero variance: if both groups are constant, ``hedges_g`` is 0 when the constants are equal and ``±inf``
        otherwise, and ``welch_t``/``p_welch`` are returned as scipy gives them (nan for equal constants, ``±inf``
        and 0 for different ones); scipy's RuntimeWarning about precision loss on (nearly) constant input is
        silenced.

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
    _check_boot_args(n_boot, confidence)

    rng = np.random.default_rng(seed)
    replicates = _boot_means(xa, int(n_boot), rng) - _boot_means(xb, int(n_boot), rng)
    lo = float(xa.min() - xb.max())
    hi = float(xa.max() - xb.min())
    ci_low, ci_high = _percentile_ci(replicates, confidence, lo, hi)

    with warnings.catch_warnings(), np.errstate(divide="ignore", invalid="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        welch = _st.ttest_ind(xa, xb, equal_var=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        mwu = _st.mannwhitneyu(xa, xb, alternative="two-sided")

    return UnpairedResult(
        n_a=int(xa.size),
        n_b=int(xb.size),
        mean_a=float(xa.mean()),
        mean_b=float(xb.mean()),
        diff=float(xa.mean() - xb.mean()),
        ci_low=ci_low,
        ci_high=ci_high,
        welch_t=float(welch.statistic),
        p_welch=float(welch.pvalue),
        mwu_u=float(mwu.statistic),
        p_mwu=float(mwu.pvalue),
        hedges_g=_hedges_g(xa, xb),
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
