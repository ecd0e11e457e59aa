"""`rpt report` aggregation against hand-computed values on small fixed tables: grand means, pooled std, the
crossed seed x episode (x partner) interval of the method's expected return beside the interval for these episodes,
comparisons as crossed differences (two seeded sides, a one-seed side, one seed each) with their unit, estimand, n,
Satterthwaite df and MDE, Holm, per-slot ZSC rows, the ZSC gap paired by seed and episode, pooled partners, the
partner table, and what report.md says about each."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from envs.hemac.config import make_config
from rpt_cli.errors import RptError
from rpt_cli.report import (
    COMPARISON_COLUMNS,
    ESTIMAND_METHOD,
    ESTIMAND_POLICY,
    ESTIMAND_POOLED,
    GAP_COLUMNS,
    TEST_CROSSED,
    Condition,
    RunInfo,
    _markdown,
    build_tables,
    collect_conditions,
    partner_table,
    zsc_gaps,
)
from rpt_cli.stats import DF_QUANTILE, min_detectable_difference

SCENARIO = make_config("simple_fleet_2q2o")


def frame(returns: list[float], slots: list[str] | None = None) -> pd.DataFrame:
    return pd.DataFrame({
        "episode": range(len(returns)), "episode_seed": range(len(returns)),
        "swapped_slot": slots or [""] * len(returns), "team_return": returns,
    })  # fmt: skip


def info(method: str, seed: int) -> RunInfo:
    return RunInfo(Path(f"/runs/{method}_{seed}"), method, seed, SCENARIO, {"timesteps": 10}, {})


def condition(kind: str, runs: list[tuple[str, int, pd.DataFrame]], partner_name: str | None = None,
              partner_run: str | None = None) -> Condition:  # fmt: skip
    cond = Condition(kind, "ddqn" if kind == "zsc" else None, "all" if kind == "zsc" else None, False,
                     partner_name=partner_name, partner_run=partner_run)  # fmt: skip
    for method, seed, df in runs:
        cond.runs.append((info(method, seed), df, {"seed": 0, "episodes": len(df), "_path": f"{method}{seed}"}))
    return cond


def satterthwaite(*terms: tuple[float, float, int]) -> float:
    """The df of sum(sign * MS) from (sign, MS, df) terms, each MS scaled by df / chi2_df(DF_QUANTILE) (its
    one-sided upper bound, rpt_cli.stats' choice by simulation); one term alone gives its own df."""
    u = [(sign * ms * df / stats.chi2.ppf(DF_QUANTILE, df), df) for sign, ms, df in terms if ms > 0]
    return sum(v for v, _ in u) ** 2 / sum(v**2 / df for v, df in u)


def two_way(y: np.ndarray) -> tuple[float, float, float]:
    """MS_seed, MS_episode, MS_residual of a seeds x episodes array, by the textbook sums."""
    s, e = y.shape
    g = y.mean()
    rows, cols = y.mean(axis=1), y.mean(axis=0)
    ms_s = e * ((rows - g) ** 2).sum() / (s - 1)
    ms_e = s * ((cols - g) ** 2).sum() / (e - 1)
    resid = y - rows[:, None] - cols[None, :] + g
    ms_r = (resid**2).sum() / ((s - 1) * (e - 1))
    return ms_s, ms_e, ms_r


def test_aggregation_and_intervals_against_hand_computed_values() -> None:
    cond = condition("selfplay", [
        ("ippo", 0, frame([1, 2, 3])), ("ippo", 1, frame([4, 5, 6])),
        ("rpt", 0, frame([0, 2, 1])),
        ("shared-ppo", 0, frame([0, 0, 0])), ("shared-ppo", 1, frame([1, 1, 1])),
    ])  # fmt: skip
    results, comps = build_tables([cond], {})
    r = results.set_index("label")
    # ippo: seed means 2 and 5, grand mean 3.5; pooled std of 1..6 = sqrt(3.5).
    assert r.loc["ippo", "seeds"] == 2 and r.loc["ippo", "episodes"] == 6
    assert r.loc["ippo", "mean"] == pytest.approx(3.5) and r.loc["ippo", "std"] == pytest.approx(math.sqrt(3.5))
    # Crossed seeds x episodes: seed effects +-1.5 -> MS_seed = 3 * 4.5 / 1 = 13.5; episode effects -1, 0, 1 ->
    # MS_episode = 2 * 2 / 2 = 2; the array is additive -> MS_residual = 0. Var(mean) = (13.5 + 2 - 0) / 6, with
    # Satterthwaite's df over the two terms (plain: 15.5² / (13.5² / 1 + 2² / 2) = 1.30; scaled, lower).
    se, df = math.sqrt(15.5 / 6), satterthwaite((1, 13.5, 1), (1, 2.0, 2))
    assert df < 240.25 / 184.25
    assert r.loc["ippo", "se"] == pytest.approx(se) and r.loc["ippo", "ci_df"] == pytest.approx(df)
    crossed_half = stats.t.ppf(0.975, df) * se
    assert (r.loc["ippo", "ci_unit"], r.loc["ippo", "ci_estimand"]) == ("seeds x episodes", ESTIMAND_METHOD)
    # Beside it, the interval for these episodes: t over the seed means 3.5 +- t(1) * 1.5 = 3.5 +- 19.06. The
    # crossed one, 3.5 +- t(df) * se, is narrower here (df 1.2 > 1): an interval for the broader target may not be,
    # so ci_low/ci_high are widened to hold the one for these episodes.
    half = stats.t.ppf(0.975, 1) * 1.5
    assert crossed_half < half
    assert (r.loc["ippo", "ci_low_these_episodes"], r.loc["ippo", "ci_high_these_episodes"]) == pytest.approx(
        (3.5 - half, 3.5 + half)
    )
    assert (r.loc["ippo", "ci_low"], r.loc["ippo", "ci_high"]) == pytest.approx((3.5 - half, 3.5 + half))
    # rpt: one seed -> that policy over its episodes: sd 1, se 1 / sqrt(3), t with 2 df.
    assert r.loc["rpt", "mean"] == pytest.approx(1.0) and r.loc["rpt", "se"] == pytest.approx(1 / math.sqrt(3))
    assert (r.loc["rpt", "ci_unit"], r.loc["rpt", "ci_estimand"], r.loc["rpt", "ci_df"]) == (
        "episodes", ESTIMAND_POLICY, 2.0)  # fmt: skip
    assert pd.isna(r.loc["rpt", "ci_low_these_episodes"])
    assert list(results["label"]) == ["ippo", "shared-ppo", "rpt"]  # the paper's order, whatever the input order

    assert list(comps.columns) == list(COMPARISON_COLUMNS)
    c = comps.set_index(["a", "b"])
    # ippo vs rpt (one seed, taken as fixed): Z = ippo - rpt per episode: [1, 0, 2] and [4, 3, 5]: mean 2.5;
    # again seed effects +-1.5, episode effects 0, -1, 1 and no residual -> the same variance and df as above.
    ir = c.loc[("ippo", "rpt")]
    assert (ir["unit"], ir["test"], ir["n"], ir["episodes"]) == ("seeds x episodes", TEST_CROSSED, 3, 3)
    assert ir["diff"] == pytest.approx(2.5) and ir["se"] == pytest.approx(se) and ir["df"] == pytest.approx(df)
    assert ir["p"] == pytest.approx(2 * stats.t.sf(2.5 / se, df))
    assert ir["mde"] == pytest.approx(min_detectable_difference(se, df))
    assert ir["seed_diffs"] == "1.00 4.00" and "seed fixed" in ir["estimand"]
    assert (ir["mean_a"], ir["mean_b"]) == (pytest.approx(3.5), pytest.approx(1.0))
    # ippo vs shared-ppo, two seeds each: Z[sa, sb, e] = 3 + a(+-1.5) - b(+-0.5) + e(-1, 0, 1), N = 12:
    # MS_sa = 6 * 4.5 = 27, MS_sb = 6 * 0.5 = 3, MS_e = 4 * 2 / 2 = 4, interactions 0 -> Var = 34 / 12,
    # df from those three terms. (Per side: 4.5 / 2 + 0.5 / 2 + 1 / 3 = 34 / 12.)
    isp = c.loc[("ippo", "shared-ppo")]
    assert (isp["unit"], isp["n"], isp["diff"]) == ("seeds x episodes", 4, pytest.approx(3.0))
    assert isp["se"] == pytest.approx(math.sqrt(34 / 12)) and isp["df"] == pytest.approx(
        satterthwaite((1, 27, 1), (1, 3, 1), (1, 4, 2))
    )
    assert isp["hedges_g"] == pytest.approx(3 / math.sqrt(2.5) * (1 - 3 / 7))
    assert isp["estimand"].startswith("difference in expected return")
    # Holm over the three comparisons of the condition.
    p = comps["p"].to_numpy()
    order = np.argsort(p)
    assert comps["p_holm"].to_numpy()[order[0]] == pytest.approx(min(1.0, 3 * p[order[0]]))
    assert (comps["p_holm"] >= comps["p"] - 1e-12).all()
    assert all(v in ("no significant difference", "not testable") or "higher" in v for v in comps["verdict"])


def test_declared_bounds_clip_intervals_and_bound_a_sample_with_no_variance() -> None:
    # Five IPPO seeds that all score 2 of a 0..2 game: no interval without bounds (not a zero-width one); with
    # them the bounded one over 5 draws, q = 1 - 0.025 ** 0.2 = 0.521824: [2 - 2q, 2] = [0.956, 2.000].
    runs = [("ippo", k, frame([2.0] * 6)) for k in range(5)]
    runs += [("rpt", k, frame([1.8 if k == 0 else 2.0] * 6)) for k in range(5)]
    results, comps = build_tables([condition("selfplay", runs)], {})
    r = results.set_index("label")
    assert r.loc["ippo", "mean"] == 2.0 and pd.isna(r.loc["ippo", "ci_low"]) and pd.isna(r.loc["ippo", "ci_high"])
    results, comps = build_tables([condition("selfplay", runs)], {}, bounds=(0.0, 2.0))
    r = results.set_index("label")
    assert (r.loc["ippo", "ci_low"], r.loc["ippo", "ci_high"]) == pytest.approx((0.956352, 2.0), rel=1e-6)
    # RPT varies (seed 0 at 1.8): its t interval [1.85, 2.07] is clipped at the game's maximum.
    assert r.loc["rpt", "ci_high"] == 2.0 and r.loc["rpt", "ci_low"] == pytest.approx(1.96 - 2.776445 * 0.04)
    # The difference of the two: bounded by -2..2, an ordinary interval (RPT varies).
    c = comps.set_index(["a", "b"]).loc[("ippo", "rpt")]
    assert c["diff"] == pytest.approx(0.04) and -2.0 <= c["ci_low"] < 0.04 < c["ci_high"] <= 2.0


def test_runs_whose_returns_leave_the_declared_bounds_are_refused() -> None:
    from rpt_cli.report import _check_bounds_hold

    _check_bounds_hold([condition("selfplay", [("ippo", 0, frame([0.0, 2.0 + 4e-16]))])], (0.0, 2.0))  # round-off
    with pytest.raises(RptError, match=r"team returns run from 0 to 3, outside the bounds its env declares \(0 to 2"):
        _check_bounds_hold([condition("selfplay", [("ippo", 0, frame([0.0, 3.0]))])], (0.0, 2.0))


def test_crossed_interval_against_the_textbook_sums_with_a_residual() -> None:
    # Three seeds on episode seeds 0..3; the baseline was played on 1..4: the common episodes are 1, 2, 3.
    base = frame([0, 0, 0, 0]).assign(episode_seed=[1, 2, 3, 4], team_return=[5.0, 1.0, 3.0, 100.0])
    cond = condition("selfplay", [
        ("ippo", 0, frame([9, 6, 2, 4])), ("ippo", 1, frame([9, 5, 5, 8])), ("ippo", 2, frame([9, 8, 3, 9])),
    ])  # fmt: skip
    results, comps = build_tables([cond], {0: {"scripted:greedy": base}})
    row = comps.set_index("b").loc["scripted:greedy"]
    z = np.array([[6, 2, 4], [5, 5, 8], [8, 3, 9]], float) - np.array([5, 1, 3], float)
    ms_s, ms_e, ms_r = two_way(z)
    var = (ms_s + ms_e - ms_r) / z.size
    df = satterthwaite((1, ms_s, 2), (1, ms_e, 2), (-1, ms_r, 4))
    assert (row["unit"], row["n"], row["episodes"]) == ("seeds x episodes", 4, 3)
    assert row["diff"] == pytest.approx(z.mean()) and row["se"] == pytest.approx(math.sqrt(var))
    assert row["df"] == pytest.approx(df)
    assert row["mean_b"] == pytest.approx(3.0)  # the baseline over the common episodes, not its episode 4
    # The method's own row uses all four of its episodes.
    y = np.array([[9, 6, 2, 4], [9, 5, 5, 8], [9, 8, 3, 9]], float)
    ms_s, ms_e, ms_r = two_way(y)
    ippo = results.set_index("label").loc["ippo"]
    assert ippo["se"] == pytest.approx(math.sqrt((ms_s + ms_e - ms_r) / y.size))


def test_baselines_rows_and_zsc_slots() -> None:
    slots = ["drone_0", "drone_1", "drone_0", "observer_0"]
    cond = condition("zsc", [("ippo", 0, frame([10, 20, 30, 40], slots))])
    baseline = {0: {"scripted:greedy": frame([0, 0, 0, 0], slots)}}
    results, comps = build_tables([cond], baseline)
    any_slot = results[results["swapped_slot"] == "any"].set_index("label")
    assert any_slot.loc["scripted:greedy", "kind"] == "baseline" and any_slot.loc["ippo", "kind"] == "method"
    by_slot = results[(results["swapped_slot"] != "any") & (results["label"] == "ippo")].set_index("swapped_slot")
    # drone_0 was swapped in episodes 0 and 2: mean (10 + 30) / 2 = 20.
    assert by_slot.loc["drone_0", "mean"] == pytest.approx(20.0) and by_slot.loc["drone_0", "episodes"] == 2
    assert by_slot.loc["observer_0", "mean"] == pytest.approx(40.0)
    assert cond.name == "ZSC (ddqn, all slots)"
    row = comps.iloc[0]
    assert (row["a"], row["b"]) == ("ippo", "scripted:greedy") and row["diff"] == pytest.approx(25.0)
    # One seed each: the paired t over the 4 common episodes, labelled with its unit (episodes) and df.
    # differences [10, 20, 30, 40]: sd sqrt(500 / 3) = 12.910, se 6.455 -> t = 3.873 with 3 df.
    assert (row["unit"], row["test"], row["n"], row["df"]) == ("episodes", TEST_CROSSED, 2, 3.0)
    se = math.sqrt(500 / 3) / 2
    assert row["se"] == pytest.approx(se) and row["p"] == pytest.approx(2 * stats.t.sf(25 / se, df=3))
    assert row["mde"] == pytest.approx(min_detectable_difference(se, 3))
    assert row["d_z"] == pytest.approx(25 / math.sqrt(500 / 3))
    assert row["estimand"] == "the difference between these two policies (episodes random)"


def test_one_seed_side_first_keeps_the_sign() -> None:
    # a (ippo) has one seed, b (rpt) two: the per-seed differences are still a - b, one per seed of b.
    cond = condition("selfplay", [("ippo", 0, frame([4, 6])), ("rpt", 0, frame([1, 1])), ("rpt", 1, frame([2, 4]))])
    _, comps = build_tables([cond], {})
    row = comps.iloc[0]
    assert (row["a"], row["b"], row["seeds_a"], row["seeds_b"]) == ("ippo", "rpt", 1, 2)
    # 5 - 1 = 4 and 5 - 3 = 2
    assert (row["unit"], row["seed_diffs"], row["diff"]) == ("seeds x episodes", "4.00 2.00", 3.0)
    assert (row["mean_a"], row["mean_b"]) == (5.0, 2.0)


def test_untestable_pairs_say_so() -> None:
    # One seed each on disjoint episodes; and two seeds against a one-seed run that shares no episode.
    other = frame([1, 2]).assign(episode_seed=[10, 11])
    cond = condition("selfplay", [("ippo", 0, frame([1, 2])), ("ippo", 1, frame([3, 4])), ("rpt", 0, other)])
    _, comps = build_tables([cond], {0: {"scripted:greedy": frame([0, 1])}})
    c = comps.set_index(["a", "b"])
    assert c.loc[("ippo", "rpt"), "unit"] == "none" and "not testable" in c.loc[("ippo", "rpt"), "test"]
    assert c.loc[("rpt", "scripted:greedy"), "unit"] == "none"
    assert c.loc[("ippo", "rpt"), "verdict"] == "not testable"
    assert c.loc[("ippo", "scripted:greedy"), "unit"] == "seeds x episodes"


def test_report_markdown_states_unit_estimand_n_df_and_mde() -> None:
    sp = condition("selfplay", [("ippo", 0, frame([1, 2, 3])), ("ippo", 1, frame([4, 5, 7])),
                                ("rpt", 0, frame([0, 2, 1]))])  # fmt: skip
    slots = ["drone_0"] * 3
    z = condition("zsc", [("ippo", 0, frame([1, 1, 2], slots)), ("ippo", 1, frame([2, 5, 5], slots)),
                          ("rpt", 0, frame([0, 1, 1], slots))])  # fmt: skip
    results, comps = build_tables([sp, z], {})
    gaps = zsc_gaps([sp, z], {})
    md = _markdown([sp, z], results, comps, "runs", [], None, gaps)
    header = next(ln for ln in md.splitlines() if ln.startswith("| a | b |"))
    for col in ("unit", "n", "df", "ci_low", "ci_high", "p", "mde", "p_holm", "verdict"):
        assert f"| {col} |" in header, col
    gap_header = next(ln for ln in md.splitlines() if ln.startswith("| label | seeds |"))
    for col in ("unit", "n", "df", "zsc_minus_self", "p", "mde"):
        assert f"| {col} |" in gap_header, col
    result_header = next(ln for ln in md.splitlines() if ln.startswith("| kind | label |"))
    for col in ("ci_unit", "ci_df", "ci_low_these_episodes"):
        assert f"| {col} |" in result_header, col
    assert "80 % probability at alpha 0.05" in md and "the method's expected return" in md
    assert "an interval for the method on these fixed episodes" in md


def test_zsc_gap_against_hand_computed_values() -> None:
    slots = ["drone_0", "observer_0", "drone_1"]
    sp = condition("selfplay", [
        ("ippo", 0, frame([10, 20, 30])), ("ippo", 1, frame([0, 10, 20])),
        ("rpt", 0, frame([5, 5, 5])),
    ])  # fmt: skip
    z = condition("zsc", [
        ("ippo", 0, frame([4, 16, 28], slots)), ("ippo", 1, frame([-8, 4, 16], slots)),
        ("rpt", 0, frame([6, 7, 5], slots)),
    ])  # fmt: skip
    base = {0: {"scripted:greedy": frame([1, 1, 1])}, 1: {"scripted:greedy": frame([3, 1, 2], slots)}}
    gaps = zsc_gaps([sp, z], base)
    assert list(gaps.columns) == list(GAP_COLUMNS)
    gaps = gaps.set_index("label")
    assert list(gaps.index) == ["ippo", "rpt", "scripted:greedy"]
    # ippo: gaps (-6, -4, -2) and (-8, -6, -4): mean -5; seed effects +-1 -> MS_seed = 3 * 2 = 6; episode effects
    # -2, 0, 2 -> MS_episode = 2 * 8 / 2 = 8; additive -> Var = 14 / 6.
    ippo = gaps.loc["ippo"]
    assert ippo["seeds"] == 2 and ippo["zsc_minus_self"] == pytest.approx(-5.0) and ippo["seed_gaps"] == "-4.00 -6.00"
    assert ippo["self_play"] == pytest.approx(15.0) and ippo["zsc"] == pytest.approx(10.0)
    se, df = math.sqrt(14 / 6), satterthwaite((1, 6, 1), (1, 8, 2))
    assert (ippo["unit"], ippo["test"], ippo["n"], ippo["episodes"]) == ("seeds x episodes", TEST_CROSSED, 2, 3)
    assert ippo["se"] == pytest.approx(se) and ippo["df"] == pytest.approx(df)
    assert ippo["p"] == pytest.approx(2 * stats.t.sf(5.0 / se, df))
    half = stats.t.ppf(0.975, df) * se
    assert (ippo["ci_low"], ippo["ci_high"]) == pytest.approx((-5 - half, -5 + half))
    # rpt, one seed: gaps (1, 2, 0) -> mean 1, sd 1 -> t = sqrt(3), over episodes (df 2).
    rpt = gaps.loc["rpt"]
    assert (rpt["unit"], rpt["df"], rpt["zsc_minus_self"]) == ("episodes", 2, pytest.approx(1.0))
    assert rpt["p"] == pytest.approx(2 * stats.t.sf(math.sqrt(3), df=2))
    assert rpt["mde"] == pytest.approx(min_detectable_difference(1 / math.sqrt(3), 2))
    # The baseline: gaps (2, 0, 1) over episodes.
    assert gaps.loc["scripted:greedy", "zsc_minus_self"] == pytest.approx(1.0)
    # Holm over the three rows.
    p = gaps["p"].to_numpy()
    assert gaps["p_holm"].min() == pytest.approx(min(1.0, 3 * p.min()))


def _pooled_study() -> tuple[Condition, list[Condition]]:
    """ippo seeds 0, 1 with partners p0, p1 on 2 episodes: Y = 10 + seed (-1, 1) + partner (-2, 2) + episode
    (-0.5, 0.5), exactly additive; rpt seed 0 the same as ippo seed 0 minus 3."""
    s_eff, p_eff, e_eff = [-1.0, 1.0], [-2.0, 2.0], [-0.5, 0.5]
    members = []
    for p, pe in enumerate(p_eff):
        runs = [("ippo", k, frame([10 + se + pe + ee for ee in e_eff], ["drone_0"] * 2)) for k, se in enumerate(s_eff)]
        runs.append(("rpt", 0, frame([7 + s_eff[0] + pe + ee for ee in e_eff], ["drone_0"] * 2)))
        members.append(condition("zsc", runs, partner_name=f"ddqn_seed10{p}", partner_run=f"/runs/ddqn_seed10{p}"))
    pooled = Condition("zsc", "ddqn", "all", False, members=members)
    return pooled, [*members, pooled]


def test_pooled_partners_are_a_random_factor() -> None:
    pooled, conditions = _pooled_study()
    assert pooled.name == "ZSC (ddqn, 2 partners pooled, all slots)"
    assert conditions[0].name == "ZSC (ddqn_seed100, all slots)"
    results, comps = build_tables(conditions, {})
    rows = results[(results["condition"] == pooled.name) & (results["swapped_slot"] == "any")].set_index("label")
    ippo = rows.loc["ippo"]
    # N = 8 cells: MS_seed = 4 * 2 = 8, MS_partner = 4 * 8 = 32, MS_episode = 4 * 0.5 = 2, interactions 0 ->
    # Var = 42 / 8.
    assert (ippo["mean"], ippo["partners"], ippo["seeds"]) == (pytest.approx(10.0), 2, 2)
    assert ippo["se"] == pytest.approx(math.sqrt(42 / 8)) and ippo["ci_df"] == pytest.approx(
        satterthwaite((1, 8, 1), (1, 32, 1), (1, 2, 1))
    )
    assert (ippo["ci_unit"], ippo["ci_estimand"]) == ("seeds x partners x episodes", ESTIMAND_POOLED)
    # rpt (one seed) with partners random: partner and episode effects only -> (32 + 2) / 4 over N = 4 cells.
    assert rows.loc["rpt", "ci_unit"] == "partners x episodes"
    assert rows.loc["rpt", "se"] == pytest.approx(math.sqrt((2 * 8 + 2 * 0.5) / 4))
    # ippo - rpt pooled: the shared partner and episode effects cancel; only ippo's seeds vary (+-1), so
    # Var = MS_sa / N with MS_sa = 4 * 2 = 8 over the 2 x 1 x 2 x 2 = 8 cells of Z.
    row = comps[comps["condition"] == pooled.name].set_index(["a", "b"]).loc[("ippo", "rpt")]
    assert row["diff"] == pytest.approx(4.0) and row["se"] == pytest.approx(1.0) and row["partners"] == 2
    assert row["unit"] == "seeds x partners x episodes"


def test_collect_conditions_keys_by_partner_run_and_pools(tmp_path: Path) -> None:
    a, b = info("ippo", 0), info("ippo", 1)
    for run in (a, b):
        for p in (100, 101):
            meta = {"condition": "zsc", "partner": "ddqn", "partner_run": str(tmp_path / f"ddqn_seed{p}"),
                    "slots": "all", "deterministic": False, "seed": 0, "episodes": 2}  # fmt: skip
            run.evals.append((frame([1, 2]), meta, tmp_path / f"{run.seed}_{p}.csv"))
        scripted = {"condition": "zsc", "partner": "scripted:greedy", "partner_run": None, "slots": "all",
                    "deterministic": False, "seed": 0, "episodes": 2}  # fmt: skip
        run.evals.append((frame([1, 2]), scripted, tmp_path / f"{run.seed}_g.csv"))
    names = [c.name for c in collect_conditions([a, b])]
    assert names == ["ZSC (ddqn_seed100, all slots)", "ZSC (ddqn_seed101, all slots)",
                     "ZSC (ddqn, 2 partners pooled, all slots)", "ZSC (scripted:greedy, all slots)"]  # fmt: skip


def test_a_partner_evaluated_elsewhere_is_the_reports_run_of_its_name(tmp_path: Path) -> None:
    # The sidecars name the partner where the evaluation ran (/elsewhere/...: another machine, or a checkout the
    # study ran from); the report's own run of that folder name is the partner, so a study restored from its
    # store reports the same wherever it lies.
    a = info("ippo", 0)
    partner = RunInfo(tmp_path / "ddqn_seed100", "ddqn", 100, SCENARIO, {"timesteps": 10}, {})
    meta = {"condition": "zsc", "partner": "ddqn", "partner_run": "/elsewhere/runs/ddqn_seed100", "slots": "all",
            "deterministic": False, "seed": 0, "episodes": 2}  # fmt: skip
    a.evals.append((frame([1, 2]), meta, tmp_path / "z.csv"))
    (cond,) = collect_conditions([a, partner])
    assert cond.partner_run == str((tmp_path / "ddqn_seed100").resolve())
    (cond,) = collect_conditions([a])  # without that run in the report: the sidecar's path, as it was
    assert cond.partner_run == str(Path("/elsewhere/runs/ddqn_seed100").resolve())


def test_partner_table_prints_each_partners_self_play(tmp_path: Path) -> None:
    from rpt_cli.evaluate import write_eval

    _, conditions = _pooled_study()
    run = tmp_path / "ddqn_seed100"
    csv = run / "eval" / "selfplay_stochastic.csv"
    csv.parent.mkdir(parents=True)
    write_eval(frame([10, 20, 30]), {"kind": "rpt-eval", "condition": "selfplay"}, csv)
    conditions[0].partner_run = str(run)
    results, _ = build_tables(conditions, {})
    table = partner_table(conditions, results).set_index("partner")
    assert list(table.index) == ["ddqn_seed100", "ddqn_seed101"]
    half = stats.t.ppf(0.975, 2) * 10 / math.sqrt(3)
    row = table.loc["ddqn_seed100"]
    assert (row["partner_self_play"], row["partner_episodes"]) == (20.0, 3)
    assert (row["partner_self_play_ci_low"], row["partner_self_play_ci_high"]) == pytest.approx((20 - half, 20 + half))
    assert row["zsc ippo"] == pytest.approx(8.0) and row["zsc rpt"] == pytest.approx(4.0)
    assert pd.isna(table.loc["ddqn_seed101", "partner_self_play"])  # no evaluation in that folder


def test_a_scripted_partners_self_play_is_its_baseline_row() -> None:
    from rpt_cli.report import Condition

    cond = Condition("zsc", "scripted:greedy", "all", False, partner_name="scripted:greedy")
    results = pd.DataFrame([
        {"condition": "self-play", "mode": "stochastic", "swapped_slot": "any", "label": "scripted:greedy",
         "mean": 55.5, "ci_low": 50.1, "ci_high": 60.9, "episodes": 200},
        {"condition": cond.name, "mode": "stochastic", "swapped_slot": "any", "label": "ippo", "mean": 40.0,
         "ci_low": 30.0, "ci_high": 50.0, "episodes": 200},
    ])  # fmt: skip
    row = partner_table([cond], results).iloc[0]
    assert (row["partner_self_play"], row["partner_self_play_ci_low"], row["partner_self_play_ci_high"]) == (
        55.5, 50.1, 60.9)  # fmt: skip
    assert row["partner_episodes"] == 200 and row["zsc ippo"] == 40.0
    # Without baselines the cell stays blank, and the report says where it would come from.
    blank = partner_table([cond], results.iloc[1:]).iloc[0]
    assert pd.isna(blank["partner_self_play"])


def test_crossplay_seed_table(tmp_path: Path) -> None:
    """Cross-play between seeds per method from a cross-play folder: from the matrix alone the seed jackknife
    (these episodes), from the per-episode cells the seeds x episodes estimate; partners as a group of their own;
    means only with 2 seeds; nothing for a one-seed method."""
    from rpt_cli.report import crossplay_seed_table
    from rpt_cli.stats import crossplay_estimate, crossplay_jackknife

    labels = ["ippo/s0", "ippo/s1", "ippo/s2", "rpt/s0", "rpt/s1", "ddqn/s100", "ddqn/s101", "ddqn/s102"]
    rng = np.random.default_rng(3)
    cells = rng.normal(0, 5, (8, 8, 4))
    matrix = pd.DataFrame(cells.mean(axis=2), index=labels, columns=labels)
    matrix.to_csv(tmp_path / "crossplay_matrix.csv")
    meta = {"labels": labels, "runs": [None] * 8, "partners": labels[5:]}
    table = crossplay_seed_table(tmp_path, meta).set_index("method")
    assert list(table.index) == ["ippo", "rpt", "partners"]
    want = crossplay_jackknife(matrix.iloc[:3, :3].to_numpy())
    assert table.loc["ippo", "cross_play"] == pytest.approx(want.cross_play)
    assert (table.loc["ippo", "cross_minus_self_ci_low"], table.loc["ippo", "cross_minus_self_ci_high"]) == (
        pytest.approx(want.gap_ci))  # fmt: skip
    assert table.loc["ippo", "df"] == 2 and table.loc["ippo", "unit"] == "seeds (jackknife)"
    two = matrix.iloc[3:5, 3:5].to_numpy()
    assert table.loc["rpt", "cross_play"] == pytest.approx((two[0, 1] + two[1, 0]) / 2)
    assert table.loc["rpt", "cross_minus_self"] == pytest.approx((two[0, 1] + two[1, 0]) / 2 - np.trace(two) / 2)
    assert pd.isna(table.loc["rpt", "cross_play_ci_low"]) and table.loc["rpt", "unit"] == "none (fewer than 3 seeds)"
    assert table.loc["partners", "kind"] == "partners" and table.loc["partners", "seeds"] == 3

    # With the per-episode cells (one slot each), the estimate over seeds and episodes.
    rows = [{"host": labels[h], "guest": labels[g], "slot": "drone_0", "episode_seed": e, "team_return": cells[g, h, e]}
            for g in range(8) for h in range(8) for e in range(4)]  # fmt: skip
    pd.DataFrame(rows).to_csv(tmp_path / "crossplay_episodes.csv", index=False)
    table = crossplay_seed_table(tmp_path, meta).set_index("method")
    want = crossplay_estimate(cells[:3, :3])
    assert table.loc["ippo", "unit"] == "seeds x episodes"
    assert table.loc["ippo", "cross_minus_self"] == pytest.approx(want.gap)
    assert (table.loc["ippo", "cross_play_ci_low"], table.loc["ippo", "cross_play_ci_high"]) == (
        pytest.approx(want.cross_play_ci))  # fmt: skip
    assert json.loads(json.dumps(meta))["partners"] == labels[5:]


# ------------------------------------------------------------------ malformed inputs and failed reports (B2)


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny ippo run with a self-play evaluation in eval/."""
    from typer.testing import CliRunner

    from rpt_cli.cli import app

    out = tmp_path_factory.mktemp("report") / "ippo_seed0"
    for args in (["train", "--method", "ippo", "--timesteps", "600", "--num-envs", "2", "--learner-processes", "0",
                  "--no-progress", "--out", str(out)], ["eval", str(out), "--episodes", "2"]):  # fmt: skip
        r = CliRunner().invoke(app, args)
        assert r.exit_code == 0, r.output
    return out


def run_together(data: bytes, line: int) -> bytes:
    """Line ``line`` (1-based) torn mid-row and the next row appended to it, as a resume once left it."""
    lines = data.split(b"\n")
    return b"\n".join([*lines[: line - 1], lines[line - 1][:20] + lines[line], *lines[line + 1 :]])


def files_of(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def report(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    from conftest import rpt_in_process

    return rpt_in_process(capsys, "report", *args, "--no-baselines", "--window", "2")


@pytest.mark.parametrize(
    ("name", "damage", "line"),
    [
        # A torn row with the next run's rows appended to it (pandas: "Error tokenizing data ... line 5").
        ("episodes.csv", lambda b: run_together(b, 5), 5),
        ("episodes.csv", lambda b: b[: len(b) - 30], -1),  # a torn last row (pandas would read it as NaN)
        ("updates.csv", lambda b: b[: len(b) - 30], -1),
        ("eval/selfplay_stochastic.csv", lambda b: b + b"1,2\n", -1),
    ],
)
def test_a_malformed_csv_is_named_with_its_line_and_nothing_is_written(
    name: str, damage: Any, line: int, evaluated: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import shutil

    run = tmp_path / "ippo_seed0"
    shutil.copytree(evaluated, run)
    path = run / name
    path.write_bytes(damage(path.read_bytes()))
    lines = path.read_bytes().split(b"\n")
    bad = len(lines) - (0 if lines[-1] else 1) if line == -1 else line
    out = tmp_path / "new" / "report"
    code, _, err = report(capsys, str(run), "--out", str(out))
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith(f"error: cannot read {path}: line {bad} has "), err
    assert "where the header has" in err and ("rerun that evaluation" if "eval/" in name else "train that run") in err
    assert not (tmp_path / "new").exists()  # not even the parent folder


def test_a_failed_report_leaves_the_old_one_and_no_half_written_folder(
    evaluated: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "report"
    code, _, err = report(capsys, str(evaluated), "--out", str(out))
    assert code == 0, err
    assert {"results.csv", "report.md", "provenance.json", "bars_stochastic.png"} <= set(files_of(out))
    (out / "notes.txt").write_text("mine\n")  # not a report file: it stays whatever happens
    before = files_of(out)

    import rpt_cli.plots

    def boom(*args: Any, **kwargs: Any) -> None:
        raise RptError("plotting failed")

    monkeypatch.setattr(rpt_cli.plots, "plot_bars", boom)
    # results.csv and the other tables are written before the bar plots: none of them reaches the folder.
    code, _, err = report(capsys, str(evaluated), "--out", str(out), "--force")
    assert code == 2 and err == "error: plotting failed\n"
    assert files_of(out) == before
    assert [p.name for p in tmp_path.iterdir()] == ["report"]  # no staging folder left beside it
    fresh = tmp_path / "deeper" / "report"
    code, _, err = report(capsys, str(evaluated), "--out", str(fresh))
    assert code == 2 and not (tmp_path / "deeper").exists()
    monkeypatch.undo()

    # Without --force the report is refused before anything is computed; with it, it replaces the old one's files
    # (a report file it does not write again goes too) and leaves the others.
    code, _, err = report(capsys, str(evaluated), "--out", str(out))
    assert code == 2 and "already exists; pass --force" in err and files_of(out) == before
    (out / "diagnostics_dqn.png").write_bytes(b"from an older report")
    code, _, err = report(capsys, str(evaluated), "--out", str(out), "--force")
    assert code == 0, err
    after = files_of(out)
    assert set(after) == set(before) and after["notes.txt"] == b"mine\n"
    assert after["results.csv"] == before["results.csv"]
    assert [p.name for p in tmp_path.iterdir()] == ["report"]
