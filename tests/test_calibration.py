"""Calibration of the statistics behind ``rpt report``, by simulation.

Two families of models.

*HeMAC-like studies on common episodes* (the headline estimators). Every seed of every method, and every scripted
team, plays the same episodes (episode ``j`` on episode seed ``j``), so episode difficulty is shared. The team
return of a policy with rate multiplier ``m`` on episode ``e`` is ``POINTS x K`` with ``K`` a Poisson count of mean
``RATE * m * d_e``: the difficulty ``d_e ~ Gamma(DIFFICULTY_SHAPE)`` (mean 1) is the episode's, and a fraction
``SHARED_EVENTS`` of the count is read from the episode's own Poisson stream (thinned, or topped up, to the
policy's rate: common random numbers), the rest drawn independently. A seed's multiplier is
``max(0, 1 + cv * z_s)``; the clipping at 0 moves the expectation by less than 1e-4 at cv 0.3, so the expected
return is ``POINTS * RATE = 57``. The constants reproduce the committed HeMAC study's summaries (checked by
``test_model_matches_the_hemac_summaries``): seed means ~57 with an SD ~2.4-3 over 5 seeds at cv 0.04, one
seed's episode SD ~74, and 0.82 of the episode variance shared by all seeds. The estimand of every interval here
is the expectation over seeds and episodes (and partners), not the mean on the simulated episodes.

*Independent episodes* (the older, conditional checks, kept below): each seed ``j`` has an effect ``s_j ~ N(0,
SD_SEED²)`` and episode scores ``N(mu + s_j, SD_EPISODE²)`` drawn afresh per seed, so the t interval over seed means
is exact there; or a fixed reference on the same episodes, whose difference removes the episodes.

A correct nominal-95 % method covers 0.95 (rejects 0.05 under the null) up to Monte Carlo error: with 2,000
replications that error has SD 0.0049, with 4,000 0.0034. Every simulation draws from a fixed
``numpy.random.default_rng`` seed, so the figures quoted in each test are reproducible; the failing assertions
print the measured value.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd
import pytest
from scipy import stats as st

from envs.hemac.config import make_config
from rpt_cli.report import Condition, RunInfo, build_tables, zsc_gaps
from rpt_cli.stats import (
    bootstrap_ci,
    crossed_difference,
    crossed_mean,
    crossed_moments,
    crossplay_estimate,
    crossplay_jackknife,
    min_detectable_difference,
    seed_paired_comparison,
    summarize,
    t_interval,
    welch_test,
)

# ----------------------------------------------------------------------------------------------------------------------
# HeMAC-like studies on common episodes

POINTS = 40.0
"""Team return per scored event."""
RATE = 57.0 / 40.0
"""Events per episode of a method (multiplier 1): expected return 57."""
DIFFICULTY_SHAPE = 1.0
"""Gamma shape of the episode difficulty (mean 1, SD 1): with RATE, one seed's episode SD is 74."""
SHARED_EVENTS = 0.6
"""Fraction of a policy's events read from the episode's own Poisson stream (the rest are its own)."""
EXPECTED_RETURN = POINTS * RATE
HEMAC_EPISODES = 200
HEMAC_REPS = 2000
CVS = (0.04, 0.10, 0.30)
COLLAPSE_P = 0.1
"""Collapsing seeds: each seed independently collapses with this probability ..."""
COLLAPSE_TO = 0.1
"""... to this fraction of its rate (the expected multiplier is 1 - 0.1 * 0.9 = 0.91)."""


class Episodes(NamedTuple):
    """The episodes of ``reps`` studies: difficulty and the shared Poisson stream, both ``(reps, episodes)``."""

    difficulty: np.ndarray
    shared_events: np.ndarray


def draw_episodes(rng: np.random.Generator, reps: int, episodes: int = HEMAC_EPISODES) -> Episodes:
    difficulty = rng.gamma(DIFFICULTY_SHAPE, 1.0 / DIFFICULTY_SHAPE, size=(reps, episodes))
    return Episodes(difficulty, rng.poisson(SHARED_EVENTS * RATE * difficulty))


def play(
    rng: np.random.Generator, episodes: Episodes, multiplier: np.ndarray, per_episode: np.ndarray | None = None
) -> np.ndarray:
    """Team returns of policies with rate ``multiplier`` (shape ``(reps, *policies)``) on ``episodes``: shape
    ``(reps, *policies, episodes)``. The shared part thins the episode's stream (``m <= 1``) or tops it up.
    ``per_episode`` (``(reps, episodes)``, mean 1) multiplies every policy's rate on each episode: the effect of
    something all of them share there, such as one fixed ZSC partner."""
    reps, n_ep = episodes.difficulty.shape
    shape = (reps,) + (1,) * (multiplier.ndim - 1) + (n_ep,)
    d = episodes.difficulty.reshape(shape)
    stream = episodes.shared_events.reshape(shape)
    m = multiplier[..., None] * (1.0 if per_episode is None else per_episode.reshape(shape))
    out_shape = np.broadcast_shapes(stream.shape, m.shape)
    shared = rng.binomial(np.broadcast_to(stream, out_shape), np.minimum(m, 1.0))
    shared = shared + rng.poisson(SHARED_EVENTS * RATE * np.maximum(m - 1.0, 0.0) * d)
    own = rng.poisson((1.0 - SHARED_EVENTS) * RATE * m * d)
    return POINTS * (shared + own)


def seed_multipliers(rng: np.random.Generator, shape: tuple[int, ...], cv: float) -> np.ndarray:
    return np.maximum(0.0, 1.0 + cv * rng.standard_normal(shape))


def collapsing_multipliers(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    collapsed = rng.random(shape) < COLLAPSE_P
    return np.where(collapsed, COLLAPSE_TO, 1.0) * seed_multipliers(rng, shape, 0.04)


def crossed_covers(x: np.ndarray, truth: float, df_quantile: float | None = 0.3) -> np.ndarray:
    """Per study (axis 0), whether ``crossed_mean``'s 95 % interval over the other axes covers ``truth``."""
    m = crossed_moments(x, batch_dims=1, df_quantile=df_quantile)
    return np.abs(m.mean - truth) <= st.t.ppf(0.975, m.df) * np.sqrt(m.var)


def crossed_rejects(z: np.ndarray) -> np.ndarray:
    """Per study (axis 0), whether the crossed t test of ``mean == 0`` rejects at 0.05."""
    m = crossed_moments(z, batch_dims=1)
    return 2.0 * st.t.sf(np.abs(m.mean) / np.sqrt(m.var), m.df) < 0.05


def seed_mean_t_covers(x: np.ndarray, truth: float) -> np.ndarray:
    """The t interval over seed means (``summarize``'s, seeds - 1 df) of ``x`` (reps, seeds, episodes)."""
    means = x.mean(axis=-1)
    n = means.shape[1]
    half = st.t.ppf(0.975, n - 1) * means.std(axis=1, ddof=1) / math.sqrt(n)
    return np.abs(means.mean(axis=1) - truth) <= half


def t_rejects(d: np.ndarray) -> np.ndarray:
    """One-sample t of ``mean == 0`` over axis 1, at 0.05 (a study with no spread does not reject). scipy's
    ttest_1samp warns when the per-seed values coincide, which integer returns make possible."""
    n = d.shape[1]
    se = d.std(axis=1, ddof=1) / math.sqrt(n)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(se > 0, 2.0 * st.t.sf(np.abs(d.mean(axis=1)) / se, n - 1) < 0.05, False)


def welch_rejects(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Welch's t over axis 1 at 0.05 (see :func:`t_rejects`)."""
    va, vb = a.var(axis=1, ddof=1) / a.shape[1], b.var(axis=1, ddof=1) / b.shape[1]
    with np.errstate(divide="ignore", invalid="ignore"):
        df = (va + vb) ** 2 / (va**2 / (a.shape[1] - 1) + vb**2 / (b.shape[1] - 1))
        t = (a.mean(axis=1) - b.mean(axis=1)) / np.sqrt(va + vb)
        return np.where(va + vb > 0, 2.0 * st.t.sf(np.abs(t), df) < 0.05, False)


def test_model_matches_the_hemac_summaries() -> None:
    # 1,000 studies of 5 seeds at cv 0.04: seed-mean SD 3.1 (root of the mean variance; the committed study's 2.4 is
    # one draw of it), one seed's episode SD 74.5, mean 57.0, 0.83 of one seed's episode variance shared by all
    # seeds.
    rng = np.random.default_rng(100)
    x = play(rng, draw_episodes(rng, 1000), seed_multipliers(rng, (1000, 5), 0.04))
    seed_sd = math.sqrt(x.mean(axis=-1).var(axis=1, ddof=1).mean())
    episode_var = x.var(axis=-1, ddof=1).mean()
    centred = x - x.mean(axis=-1, keepdims=True)
    shared = (centred[:, 0] * centred[:, 1]).sum(axis=-1).mean() / (HEMAC_EPISODES - 1) / episode_var
    print(f"model: seed-mean SD {seed_sd:.2f}, episode SD {math.sqrt(episode_var):.1f}, mean {x.mean():.2f}, "
          f"shared {shared:.3f}")  # fmt: skip
    assert 2.0 <= seed_sd <= 4.0, seed_sd
    assert 70.0 <= math.sqrt(episode_var) <= 80.0, math.sqrt(episode_var)
    assert abs(x.mean() - EXPECTED_RETURN) < 1.0, x.mean()
    assert shared >= 0.8, shared


@pytest.mark.parametrize("cv", CVS)
@pytest.mark.parametrize("seeds", [3, 5])
def test_crossed_mean_covers_the_expected_return(seeds: int, cv: float) -> None:
    # crossed_mean over (seed, episode), 2,000 studies each, coverage of the expected return 57:
    #   cv 0.04: 0.955 (3 seeds), 0.945 (5);  cv 0.10: 0.956, 0.942;  cv 0.30: 0.951, 0.945.
    # The t interval over seed means covers the same estimand in only
    #   cv 0.04: 0.74 (3 seeds), 0.53 (5);  cv 0.10: 0.87, 0.76;  cv 0.30: 0.94, 0.91:
    # it leaves out the episodes' shared variance, which dominates unless seeds differ a lot.
    rng = np.random.default_rng(10_000 + 100 * seeds + int(100 * cv))
    x = play(rng, draw_episodes(rng, HEMAC_REPS), seed_multipliers(rng, (HEMAC_REPS, seeds), cv))
    coverage = crossed_covers(x, EXPECTED_RETURN).mean()
    old = seed_mean_t_covers(x, EXPECTED_RETURN).mean()
    message = f"crossed_mean covers {coverage:.4f} (t over seed means: {old:.4f})"
    print(f"expected return, {seeds} seeds, cv {cv}: {message}")
    assert 0.93 <= coverage <= 0.97, message
    if cv <= 0.1:
        assert old < 0.9, f"the t over seed means covers {old:.4f}: this study cannot tell the two apart"
    # The public function gives the same interval as the vectorised core on a few studies.
    for study in x[:3]:
        est = crossed_mean(study, ("seed", "episode"))
        m = crossed_moments(study)
        assert est.se == pytest.approx(math.sqrt(float(m.var))) and est.df == pytest.approx(float(m.df))


def test_plain_satterthwaite_df_undercovers_when_few_seeds_dominate() -> None:
    # 3 seeds at cv 0.30 (the seed term carries most of the variance on 2 df), 6,000 studies: the plain
    # Satterthwaite df covers 0.924, the df of the scaled mean squares (DF_QUANTILE 0.3) 0.945. Plain Satterthwaite
    # estimates a large df exactly when the seed mean square is drawn small, i.e. when the SE is too small.
    rng = np.random.default_rng(12_000)
    reps = 6000
    x = play(rng, draw_episodes(rng, reps), seed_multipliers(rng, (reps, 3), 0.30))
    plain = crossed_covers(x, EXPECTED_RETURN, df_quantile=None).mean()
    scaled = crossed_covers(x, EXPECTED_RETURN).mean()
    print(f"3 seeds, cv 0.3: plain Satterthwaite {plain:.4f}, scaled {scaled:.4f}")
    assert plain < 0.935 <= scaled, (plain, scaled)


def two_way_bootstrap_covers(rng: np.random.Generator, x: np.ndarray, truth: float, n_boot: int = 400) -> np.ndarray:
    """Percentile interval of the two-way bootstrap (seeds and episodes resampled independently) per study."""
    reps, seeds, n_ep = x.shape
    out = np.empty(reps, dtype=bool)
    for start in range(0, reps, 50):
        block = x[start : start + 50]
        r = block.shape[0]
        w_seed = rng.multinomial(seeds, np.full(seeds, 1.0 / seeds), size=(r, n_boot))  # (r, B, seeds)
        w_ep = rng.multinomial(n_ep, np.full(n_ep, 1.0 / n_ep), size=(r, n_boot))  # (r, B, episodes)
        boot = ((w_seed @ block) * w_ep).sum(axis=-1) / (seeds * n_ep)  # (r, B)
        lo, hi = np.quantile(boot, [0.025, 0.975], axis=1)
        out[start : start + r] = (lo <= truth) & (truth <= hi)
    return out


@pytest.mark.parametrize("seeds", [3, 5])
def test_collapsing_seeds(seeds: int) -> None:
    # Each seed collapses to 10 % of its rate with probability 0.1; the expected return is 57 * 0.91 = 51.9.
    # 2,000 studies: crossed_mean covers 0.906 (3 seeds) and 0.915 (5), under the band. The misses are the studies
    # in which no seed collapsed (0.73 of them at 3 seeds, 0.59 at 5): those data hold no trace of the collapse
    # and centre on 57, and they are covered in 0.873 (3) / 0.859 (5), while studies with a collapse are covered
    # in 0.996 / 0.998. No interval built from these data can see a collapse that did not happen: the two-way
    # bootstrap (seeds and episodes resampled independently; 500 studies, 200 resamples) covers 0.896 (3) / 0.876
    # (5), the t over seed means 0.695 / 0.616.
    rng = np.random.default_rng(13_000 + seeds)
    mult = collapsing_multipliers(rng, (HEMAC_REPS, seeds))
    x = play(rng, draw_episodes(rng, HEMAC_REPS), mult)
    truth = EXPECTED_RETURN * (1.0 - COLLAPSE_P * (1.0 - COLLAPSE_TO))
    covered = crossed_covers(x, truth)
    none_collapsed = (mult > 0.5).all(axis=1)
    coverage = covered.mean()
    boot = two_way_bootstrap_covers(rng, x[:500], truth, n_boot=200).mean()
    old = seed_mean_t_covers(x, truth).mean()
    message = (f"crossed {coverage:.3f} (no collapse {covered[none_collapsed].mean():.3f} in "
               f"{none_collapsed.mean():.2f} of studies, some {covered[~none_collapsed].mean():.3f}); "
               f"two-way bootstrap {boot:.3f}; t over seed means {old:.3f}")  # fmt: skip
    print(f"collapsing seeds, {seeds} seeds: {message}")
    assert 0.85 <= coverage < 0.95, message
    assert covered[~none_collapsed].mean() >= 0.95, message
    assert boot < 0.93 and old < coverage, message


def _difference_cells(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``Z[r, i, j, ...] = a[r, i, ...] - b[r, j, ...]``: crossed_difference's array, per study ``r``."""
    return a[:, :, None, ...] - b[:, None, :, ...]


def _blocks(reps: int, size: int = 500) -> list[slice]:
    return [slice(start, min(start + size, reps)) for start in range(0, reps, size)]


@pytest.mark.parametrize("cv", [0.04, 0.30])
@pytest.mark.parametrize("seeds", [3, 5])
def test_method_vs_method_keeps_its_level(seeds: int, cv: float) -> None:
    # Two methods, independent seeds, the same episodes, equal expected return; 2,000 studies each. crossed_difference
    # rejects in cv 0.04: 0.035 (3 seeds each), 0.039 (5);  cv 0.30: 0.032, 0.042. (Welch on seed means, for
    # comparison: 0.034, 0.040;  0.032, 0.043: the episodes' shared difficulty cancels in the difference.)
    rng = np.random.default_rng(14_000 + 100 * seeds + int(100 * cv))
    ep = draw_episodes(rng, HEMAC_REPS)
    a = play(rng, ep, seed_multipliers(rng, (HEMAC_REPS, seeds), cv))
    b = play(rng, ep, seed_multipliers(rng, (HEMAC_REPS, seeds), cv))
    rejects = np.concatenate([crossed_rejects(_difference_cells(a[s], b[s])) for s in _blocks(HEMAC_REPS)])
    welch = welch_rejects(a.mean(axis=-1), b.mean(axis=-1))
    message = f"crossed_difference rejects {rejects.mean():.4f} (Welch on seed means {welch.mean():.4f})"
    print(f"method vs method, {seeds} seeds, cv {cv}: {message}")
    assert 0.02 <= rejects.mean() <= 0.06, message
    est = crossed_difference(a[0], b[0], ("seed", "episode"))
    assert (est.p < 0.05) == rejects[0] and est.sizes == (seeds, seeds, HEMAC_EPISODES)


@pytest.mark.parametrize("cv", [0.04, 0.30])
@pytest.mark.parametrize("seeds", [3, 5])
def test_method_vs_scripted_team_keeps_its_level(seeds: int, cv: float) -> None:
    # A scripted team (one fixed policy, multiplier 1: the method's expected return) on the same episodes; 2,000
    # studies each. crossed_difference (the team as a side of one seed) rejects in cv 0.04: 0.040 (3 seeds),
    # 0.048 (5);  cv 0.30: 0.056, 0.050. The t over per-seed differences (seed_paired_comparison) rejects in
    # 0.103, 0.187;  0.050, 0.055: it holds the team's own episode noise on these 200 episodes fixed, which
    # matters unless the seeds differ a lot.
    rng = np.random.default_rng(15_000 + 100 * seeds + int(100 * cv))
    ep = draw_episodes(rng, HEMAC_REPS)
    method = play(rng, ep, seed_multipliers(rng, (HEMAC_REPS, seeds), cv))
    team = play(rng, ep, np.ones((HEMAC_REPS, 1)))
    rejects = np.concatenate([crossed_rejects(_difference_cells(method[s], team[s])) for s in _blocks(HEMAC_REPS)])
    old = t_rejects((method - team).mean(axis=-1))
    message = f"crossed_difference rejects {rejects.mean():.4f} (t over per-seed differences {old.mean():.4f})"
    print(f"method vs scripted team, {seeds} seeds, cv {cv}: {message}")
    assert 0.02 <= rejects.mean() <= 0.06, message
    if cv <= 0.1:
        assert old.mean() > 0.08, f"the old test rejects {old.mean():.4f}: this study cannot tell the two apart"
    est = crossed_difference(method[0], team[0], ("seed", "episode"))
    assert (est.p < 0.05) == rejects[0] and est.sizes == (seeds, 1, HEMAC_EPISODES)


def zsc_and_selfplay(rng: np.random.Generator, reps: int, seeds: int, cv: float) -> tuple[np.ndarray, np.ndarray]:
    """Self-play and ZSC of the same seeds on the same episodes, equal expectation: a seed's ZSC multiplier has the
    same law as its self-play one and correlation 0.8 with it, and the one partner's play on each episode scales
    every seed's ZSC rate there by ``max(0, 1 + 0.15 w_e)``."""
    ep = draw_episodes(rng, reps)
    z_self = rng.standard_normal((reps, seeds))
    z_zsc = 0.8 * z_self + 0.6 * rng.standard_normal((reps, seeds))
    partner = np.maximum(0.0, 1.0 + 0.15 * rng.standard_normal((reps, ep.difficulty.shape[1])))
    zsc = play(rng, ep, np.maximum(0.0, 1.0 + cv * z_zsc), partner)
    return zsc, play(rng, ep, np.maximum(0.0, 1.0 + cv * z_self))


@pytest.mark.parametrize("cv", [0.04, 0.30])
@pytest.mark.parametrize("seeds", [3, 5])
def test_zsc_gap_keeps_its_level(seeds: int, cv: float) -> None:
    # ZSC minus self-play of the same seeds on the same episodes, no true gap; 4,000 studies each. crossed_mean of
    # the difference rejects in cv 0.04: 0.045 (3 seeds), 0.048 (5);  cv 0.30: 0.051, 0.054. The t over per-seed
    # gaps: 0.066, 0.074;  0.049, 0.054: it holds the partner's play on these episodes fixed.
    rng = np.random.default_rng(16_000 + 100 * seeds + int(100 * cv))
    zsc, selfplay = zsc_and_selfplay(rng, 2 * HEMAC_REPS, seeds, cv)
    rejects = crossed_rejects(zsc - selfplay)
    old = t_rejects((zsc - selfplay).mean(axis=-1))
    message = f"crossed_mean of the gap rejects {rejects.mean():.4f} (t over per-seed gaps {old.mean():.4f})"
    print(f"ZSC gap, {seeds} seeds, cv {cv}: {message}")
    assert 0.02 <= rejects.mean() <= 0.06, message


@pytest.mark.parametrize("cv", [0.04, 0.30])
def test_pooled_zsc_over_partners_covers(cv: float) -> None:
    # 3 seeds x 3 partners x 200 episodes: multiplier (1 + cv z_seed)(1 + 0.05 w_partner)(1 + 0.03 v_pair), all
    # normal, expectation 57. crossed_mean over (seed, partner, episode), 2,000 studies: coverage 0.957 (cv 0.04),
    # 0.948 (cv 0.30).
    rng = np.random.default_rng(17_000 + int(100 * cv))
    reps, seeds, partners = HEMAC_REPS, 3, 3
    mult = (
        (1.0 + cv * rng.standard_normal((reps, seeds, 1)))
        * (1.0 + 0.05 * rng.standard_normal((reps, 1, partners)))
        * (1.0 + 0.03 * rng.standard_normal((reps, seeds, partners)))
    )
    x = play(rng, draw_episodes(rng, reps), np.maximum(mult, 0.0))
    coverage = crossed_covers(x, EXPECTED_RETURN).mean()
    print(f"pooled ZSC, 3 seeds x 3 partners, cv {cv}: coverage {coverage:.4f}")
    assert 0.93 <= coverage <= 0.97, coverage
    est = crossed_mean(x[0], ("seed", "partner", "episode"))
    assert est.sizes == (seeds, partners, HEMAC_EPISODES) and "partner" in est.estimand


def test_convention_game_zsc_gap_is_detected() -> None:
    # The lever game's ZSC: every seed and every partner settles on one of nine equal levers at random; a team with
    # the partner in one slot scores 2 where their levers agree, else 0 (self-play 2). The variance is all seed x
    # partner interaction, which the unbiased inclusion-exclusion sum estimates as a small difference of large
    # terms. 5 seeds x 3 partners, 4,000 studies: the interval of ZSC minus self-play excludes 0 in 0.971 of them
    # with the components truncated at 0 (the default), 0.772 with the unbiased sum. Coverage of E[ZSC] = 2/9 is
    # 0.82 with a zero width where no seed meets its lever (about a sixth of the studies); the bounded interval
    # covers it (test_lever_game_intervals_cover_where_no_variance_is_seen).
    rng = np.random.default_rng(29)
    reps = 4000
    seeds, partners = rng.integers(9, size=(reps, 5)), rng.integers(9, size=(reps, 3))
    gap = 2.0 * (seeds[:, :, None] == partners[:, None, :]) - 2.0
    shown = {}
    for truncate in (True, False):
        m = crossed_moments(gap, batch_dims=1, truncate=truncate)
        ok = np.isfinite(m.df) & (m.var > 0)
        upper = m.mean + np.where(ok, st.t.ppf(0.975, np.where(ok, m.df, 1.0)) * np.sqrt(np.maximum(m.var, 0.0)), 0.0)
        shown[truncate] = float((upper < 0).mean())
    print(f"lever-game ZSC gap, 5 seeds x 3 partners: shown {shown[True]:.3f} (unbiased sum {shown[False]:.3f})")
    assert shown[True] >= 0.95 and shown[False] < 0.85, shown


@pytest.mark.parametrize("seeds", [3, 5])
def test_lever_game_intervals_cover_where_no_variance_is_seen(seeds: int) -> None:
    # The lever game, as the conventions study plays it (bounds 0..2 declared by the env, 10 common episodes here,
    # every cell deterministic): each seed and each of 3 partners settles on one of nine equal levers; a pair
    # scores 2 where they agree. E[ZSC] = 2/9, E[gap] = 2/9 - 2; cross-play between seeds likewise. Where no seed
    # meets a partner (or no two seeds agree) the data show no variance: a zero-width interval there covered the
    # pooled ZSC in 0.81 of studies at 5 seeds and 0.65 at 3, cross-play in 0.75 at 5. The bounded interval (one
    # draw per seed and partner, or per disjoint pair of seeds) covers them; the price is power where nothing
    # varied (a gap over 3 draws has p = 0.25). 2,000 studies: 5 seeds: pooled ZSC and its gap covered 1.000 (a
    # zero width 0.817), the gap shown (excludes 0) in 0.783, no variance in 0.183; cross-play and its gap covered
    # 0.999 (zero width 0.733), the gap shown in 0.643, no variance in 0.268. 3 seeds: 1.000 (zero width 0.661),
    # shown 0.519, no variance 0.339; cross-play 1.000 (zero width 0.314), never shown (one disjoint pair).
    rng = np.random.default_rng(31_000 + seeds)
    reps, n_ep, truth = 2000, 10, 2.0 / 9.0
    zsc_hits = gap_hits = shown = flat = old_hits = 0
    x_hits = xgap_hits = x_shown = x_flat = x_old = 0
    for _ in range(reps):
        s, p = rng.integers(9, size=seeds), rng.integers(9, size=3)
        z = np.repeat((2.0 * (s[:, None] == p[None, :]))[:, :, None], n_ep, axis=2)
        e = crossed_mean(z, ("seed", "partner", "episode"), bounds=(0.0, 2.0))
        g = crossed_mean(z - 2.0, ("seed", "partner", "episode"), bounds=(-2.0, 2.0))
        zsc_hits += e.ci_low <= truth <= e.ci_high
        gap_hits += g.ci_low <= truth - 2.0 <= g.ci_high
        shown += g.ci_high < 0.0
        flat += e.no_variance
        old_hits += not e.no_variance and e.ci_low <= truth <= e.ci_high  # zero width: never the truth
        cells = np.repeat((2.0 * (s[:, None] == s[None, :]))[:, :, None], n_ep, axis=2)
        c = crossplay_estimate(cells, bounds=(0.0, 2.0))
        x_hits += c.cross_play_ci[0] <= truth <= c.cross_play_ci[1]
        xgap_hits += c.gap_ci[0] <= truth - 2.0 <= c.gap_ci[1]
        x_shown += c.gap_ci[1] < 0.0
        x_flat += "gap" in c.no_variance
        x_old += "gap" not in c.no_variance and c.cross_play_ci[0] <= truth <= c.cross_play_ci[1]
    zsc, gap, flat_share = zsc_hits / reps, gap_hits / reps, flat / reps
    cross, xgap, x_flat_share = x_hits / reps, xgap_hits / reps, x_flat / reps
    message = (f"pooled ZSC covered {zsc:.3f} (zero width where flat: {old_hits / reps:.3f}), gap {gap:.3f}, gap "
               f"excludes 0 {shown / reps:.3f}, no variance {flat_share:.3f}; cross-play covered {cross:.3f} (zero "
               f"width: {x_old / reps:.3f}), its gap {xgap:.3f}, excludes 0 {x_shown / reps:.3f}, no variance "
               f"{x_flat_share:.3f}")  # fmt: skip
    print(f"lever game, {seeds} seeds x 3 partners: {message}")
    assert min(zsc, gap, cross, xgap) >= 0.95, message
    assert old_hits / reps < 0.9 and flat_share > 0.1, message  # the case is real: a zero width would undercover
    if seeds == 5:
        assert shown / reps > 0.7, message  # the pooled gap is still shown in most studies


@pytest.mark.parametrize("seeds", [3, 5])
def test_crossplay_estimate_is_conservative(seeds: int) -> None:
    # Cross-play of one method's seeds on 200 common episodes: cell multiplier 1 + guest + host + pair effects (SD
    # 0.05, 0.03, 0.03) + 0.1 on the diagonal (self-play 62.7, cross-play 57, gap -5.7). 800 studies:
    # crossplay_estimate covers cross-play 0.959 (3 seeds) / 0.948 (5), the gap 0.994 / 0.989, self-play 0.935 /
    # 0.943. The jackknife of the cell means (crossplay_jackknife) covers the expected cross-play in 0.885 / 0.631:
    # it holds the episodes fixed.
    rng = np.random.default_rng(18_000 + seeds)
    reps = 800
    guest = rng.normal(0.0, 0.05, (reps, seeds, 1))
    host = rng.normal(0.0, 0.03, (reps, 1, seeds))
    mult = 1.0 + guest + host + rng.normal(0.0, 0.03, (reps, seeds, seeds)) + 0.1 * np.eye(seeds)
    cells = play(rng, draw_episodes(rng, reps), np.maximum(mult, 0.0))
    cross_truth, self_truth = EXPECTED_RETURN, 1.1 * EXPECTED_RETURN
    hits = np.zeros(4)
    for study in cells:
        e = crossplay_estimate(study)
        j = crossplay_jackknife(study.mean(axis=-1))
        hits += [e.cross_play_ci[0] <= cross_truth <= e.cross_play_ci[1],
                 e.gap_ci[0] <= cross_truth - self_truth <= e.gap_ci[1],
                 e.self_play_ci[0] <= self_truth <= e.self_play_ci[1],
                 j.cross_play_ci[0] <= cross_truth <= j.cross_play_ci[1]]  # fmt: skip
    cross, gap, self_play, jackknife = hits / reps
    message = f"cross {cross:.3f}, gap {gap:.3f}, self {self_play:.3f}; jackknife of the means {jackknife:.3f}"
    print(f"cross-play, {seeds} seeds: {message}")
    assert cross >= 0.93 and gap >= 0.93 and 0.93 <= self_play <= 0.97, message
    assert jackknife < 0.9, message


# ----------------------------------------------------------------------------------------------------------------------
# Independent episodes per seed: the conditional checks (the seed-mean t interval and per-seed differences)

REPS = 4000
EPISODES = 200
SD_SEED = 10.0
SD_EPISODE = 80.0
MU = 50.0
# SD of one seed's mean over its episodes: sqrt(10² + 80² / 200) = sqrt(132) = 11.49.
SD_SEED_MEAN = math.sqrt(SD_SEED**2 + SD_EPISODE**2 / EPISODES)


def hierarchical(rng: np.random.Generator, reps: int, seeds: int, sd_seed: float = SD_SEED) -> np.ndarray:
    """Episode scores of ``reps`` simulated studies, episodes drawn afresh per seed: shape (reps, seeds, EPISODES)."""
    seed_effects = rng.normal(0.0, sd_seed, size=(reps, seeds, 1))
    return MU + seed_effects + rng.normal(0.0, SD_EPISODE, size=(reps, seeds, EPISODES))


@pytest.mark.parametrize("seeds", [2, 3, 5])
def test_seed_level_interval_covers_nominal_on_independent_episodes(seeds: int) -> None:
    # Episodes independent across seeds (not the design of rpt report, where they are shared: see above): the t
    # interval over seed means with seeds - 1 df covers MU in 0.954 (2 seeds), 0.952 (3), 0.952 (5) of 4,000
    # studies. summarize's interval is that interval (checked on the first 50 studies).
    rng = np.random.default_rng(1000 + seeds)
    scores = hierarchical(rng, REPS, seeds)
    for study in scores[:50]:
        s = summarize(list(study))
        assert s.ci_unit == "seeds" and s.ci_df == seeds - 1
        assert (s.ci_low, s.ci_high) == pytest.approx(t_interval(study.mean(axis=1)))
    coverage = seed_mean_t_covers(scores, MU).mean()
    assert 0.93 <= coverage <= 0.97, coverage


def test_percentile_bootstrap_over_two_seeds_undercovers() -> None:
    # The check above can fail: the percentile bootstrap of the two seed means covers MU in only 0.49 of 1,000
    # studies (the interval is at most [min, max] of two values).
    rng = np.random.default_rng(7)
    means = hierarchical(rng, 1000, 2).mean(axis=-1)
    intervals = [bootstrap_ci(m, n_boot=500, seed=k) for k, m in enumerate(means)]
    coverage = np.mean([lo <= MU <= hi for lo, hi in intervals])
    assert coverage < 0.8, coverage


def method_vs_baseline(rng: np.random.Generator, seeds: int, true_diff: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(method scores (REPS, seeds, EPISODES), baseline scores (REPS, EPISODES)) on common episodes.

    Episode i has a difficulty ``c_i ~ N(0, 80²)`` shared by both teams. The baseline's score on it is exactly
    ``c_i`` (no noise of its own), so the difference removes the episodes and the per-seed t is exact. The method's
    is ``c_i + true_diff + s_j + e_ji`` with seed effects SD 10 and episode noise SD 80.
    """
    difficulty = rng.normal(0.0, 80.0, size=(REPS, 1, EPISODES))
    seed_effects = rng.normal(0.0, SD_SEED, size=(REPS, seeds, 1))
    method = difficulty + true_diff + seed_effects + rng.normal(0.0, SD_EPISODE, size=(REPS, seeds, EPISODES))
    return method, difficulty[:, 0, :]


@pytest.mark.parametrize("seeds", [2, 5])
def test_method_vs_noiseless_baseline_keeps_its_level(seeds: int) -> None:
    # A baseline without noise of its own (the difference has no episode term): the t over per-seed differences
    # rejects a true difference of 0 in 0.055 (2 seeds) / 0.050 (5 seeds) of 4,000 studies, and its interval
    # covers 0 in 0.945 / 0.951. A paired t over the 200 seed-averaged episodes rejects in 0.35 / 0.34: it leaves
    # the between-seed variance out. seed_paired_comparison is that t (checked on the first 50 studies).
    rng = np.random.default_rng(2000 + seeds)
    method, baseline = method_vs_baseline(rng, seeds)
    diffs = (method - baseline[:, None, :]).mean(axis=-1)  # (REPS, seeds): per seed, mean over common episodes
    test = st.ttest_1samp(diffs, 0.0, axis=1)
    for d, p in zip(diffs[:50], test.pvalue[:50], strict=True):
        r = seed_paired_comparison(d)
        assert r.df == seeds - 1 and r.p == pytest.approx(p)
    half = st.t.ppf(0.975, seeds - 1) * diffs.std(axis=1, ddof=1) / math.sqrt(seeds)
    rejection = np.mean(test.pvalue < 0.05)
    coverage = np.mean(np.abs(diffs.mean(axis=1)) <= half)
    assert 0.03 <= rejection <= 0.06, rejection
    assert 0.93 <= coverage <= 0.97, coverage

    d_ep = method.mean(axis=1) - baseline  # (REPS, EPISODES)
    old_rejection = np.mean(st.ttest_1samp(d_ep, 0.0, axis=1).pvalue < 0.05)
    assert old_rejection > 0.2, old_rejection


@pytest.mark.parametrize("seeds", [2, 3, 5])
def test_mde_is_detected_with_80_percent_power(seeds: int) -> None:
    # A true difference equal to the design's MDE (from the true SE: sqrt(132 / seeds); MDE 132.7, 37.5 and 19.3
    # at 2, 3 and 5 seeds) is detected in 0.804, 0.803 and 0.808 of 4,000 studies.
    se = SD_SEED_MEAN / math.sqrt(seeds)
    mde = min_detectable_difference(se, seeds - 1)
    rng = np.random.default_rng(3000 + seeds)
    diffs = rng.normal(mde, SD_SEED_MEAN, size=(REPS, seeds))
    power = np.mean(st.ttest_1samp(diffs, 0.0, axis=1).pvalue < 0.05)
    assert 0.77 <= power <= 0.83, power


@pytest.mark.parametrize(("seeds_a", "seeds_b"), [(2, 2), (3, 3), (5, 5)])
def test_welch_keeps_its_level(seeds_a: int, seeds_b: int) -> None:
    # Independent episodes, equal designs, equal seed SD, no true difference: Welch rejects in 0.029 (2 vs 2),
    # 0.034 (3 vs 3), 0.047 (5 vs 5) of 4,000 studies (conservative at 2 seeds each) and its interval covers 0 in
    # 0.971, 0.967, 0.953. welch_test is scipy's Welch test (checked on the first 50 studies).
    rng = np.random.default_rng(4000 + 10 * seeds_a + seeds_b)
    a = hierarchical(rng, REPS, seeds_a).mean(axis=-1)
    b = hierarchical(rng, REPS, seeds_b).mean(axis=-1)
    test = st.ttest_ind(a, b, axis=1, equal_var=False)
    for x, y, p in zip(a[:50], b[:50], test.pvalue[:50], strict=True):
        assert welch_test(x, y).p == pytest.approx(p)
    rejection = np.mean(test.pvalue < 0.05)
    ci = test.confidence_interval(0.95)
    coverage = np.mean((ci.low <= 0.0) & (0.0 <= ci.high))
    assert rejection <= 0.06, rejection
    assert 0.94 <= coverage <= 0.99, coverage


@pytest.mark.parametrize(("seeds_a", "sd_a", "seeds_b", "sd_b"), [(2, 10.0, 5, 10.0), (3, 30.0, 5, 10.0)])
def test_welch_unbalanced_is_near_its_level(seeds_a: int, sd_a: float, seeds_b: int, sd_b: float) -> None:
    # Unbalanced designs are where the Welch-Satterthwaite df is an approximation: 0.065 (2 vs 5 seeds) and 0.065
    # (3 seeds with seed SD 30 vs 5 with 10) of 4,000 studies. Near 0.05, not exact; the bound says how near.
    rng = np.random.default_rng(5000 + 10 * seeds_a + seeds_b)
    a = hierarchical(rng, REPS, seeds_a, sd_seed=sd_a).mean(axis=-1)
    b = hierarchical(rng, REPS, seeds_b, sd_seed=sd_b).mean(axis=-1)
    rejection = np.mean(st.ttest_ind(a, b, axis=1, equal_var=False).pvalue < 0.05)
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
    factors = ("seed", "partner", "episode")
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
        # method (3 seeds) vs baseline (a side of one seed) on the 40 common episodes
        expected = crossed_difference(ippo[:, None, :], base[None, None, :40], factors)
        row = c.loc[("ippo", "scripted:greedy")]
        assert row["episodes"] == 40
        assert row["p"] == pytest.approx(expected.p) and row["df"] == pytest.approx(expected.df)
        assert row["mde"] == pytest.approx(expected.mde)
        # two methods with >= 2 seeds each
        crossed = crossed_difference(ippo[:, None, :], rpt[:, None, :], factors)
        row = c.loc[("ippo", "rpt")]
        assert row["p"] == pytest.approx(crossed.p) and row["df"] == pytest.approx(crossed.df)
        assert (row["ci_low"], row["ci_high"]) == pytest.approx((crossed.ci_low, crossed.ci_high))
        # ZSC gap: crossed mean of ZSC minus self-play of the same seeds on the same episodes
        gap = zsc_gaps([sp, zc], {}).set_index("label").loc["ippo"]
        expected_gap = crossed_mean((zsc - ippo)[:, None, :], factors)
        assert gap["p"] == pytest.approx(expected_gap.p) and gap["df"] == pytest.approx(expected_gap.df)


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
    (measured, 1,000 replications: 0.952-0.989 for cross-play, 0.965-0.974 for the gap), where a t interval over
    the hosts' means misses badly when guests differ (0.83 with 3 seeds, 0.54 with 5). The matrix holds the cell
    means, so the estimand is cross-play on these episodes (the episodes are not a factor of this model)."""
    from rpt_cli.stats import crossplay_jackknife, t_interval

    rng = np.random.default_rng(11)
    reps, cross, gap, hosts = 1000, 0, 0, 0
    for _ in range(reps):
        m = _crossplay_matrix(rng, n, sd_host, sd_guest, sd_pair, self_bonus=0.5)
        est = crossplay_jackknife(m)
        cross += est.cross_play_ci[0] <= 0.0 <= est.cross_play_ci[1]
        gap += est.gap_ci[0] <= -0.5 <= est.gap_ci[1]
        lo, hi = t_interval([np.delete(m[:, h], h).mean() for h in range(n)])
        hosts += lo <= 0.0 <= hi
    print(f"crossplay_jackknife, {n} seeds, sd host {sd_host}, guest {sd_guest}, pair {sd_pair}: cross "
          f"{cross / reps:.3f}, gap {gap / reps:.3f}, t over hosts {hosts / reps:.3f}")  # fmt: skip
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


def test_one_policys_interval_over_episodes_on_skewed_returns() -> None:
    """The interval rpt eval, rpt show and rpt report give one trained policy (t over its episodes), on returns
    skewed as HeMAC's are (a floor near 10 and a long tail: a quarter of episodes add an exponential of mean 80):
    0.93 at 200 episodes and 0.83 at 20 (the percentile bootstrap it replaced in eval and show: 0.94, 0.82)."""
    rng = np.random.default_rng(0)
    truth = 10 + 0.25 * 80
    for n, reps, lo, hi in ((200, 1000, 0.91, 0.96), (20, 2000, 0.80, 0.87)):
        x = rng.normal(10, 8, (reps, n)) + rng.exponential(80, (reps, n)) * (rng.random((reps, n)) < 0.25)
        covered = 0
        for row in x:
            s = summarize([row])
            covered += s.ci_low <= truth <= s.ci_high
        assert lo <= covered / reps <= hi, (n, covered / reps)
