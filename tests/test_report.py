"""`rpt report` aggregation against hand-computed values on a small fixed table: seed means, pooled std,
seed-level SE and t interval, the three kinds of comparison (Welch on seed means, per-seed differences against a
one-seed reference, paired over episodes for one seed each) with their unit, n, df and MDE, Holm, per-slot ZSC
rows, the ZSC gap paired by seed, and what report.md says about each."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from envs.hemac.config import make_config
from rpt_cli.report import (
    COMPARISON_COLUMNS,
    GAP_COLUMNS,
    TEST_EPISODES,
    TEST_SEED_DIFFS,
    TEST_WELCH,
    Condition,
    RunInfo,
    _markdown,
    build_tables,
    zsc_gaps,
)
from rpt_cli.stats import min_detectable_difference

SCENARIO = make_config("simple_fleet_2q2o")


def frame(returns: list[float], slots: list[str] | None = None) -> pd.DataFrame:
    return pd.DataFrame({
        "episode": range(len(returns)), "episode_seed": range(len(returns)),
        "swapped_slot": slots or [""] * len(returns), "team_return": returns,
    })  # fmt: skip


def info(method: str, seed: int) -> RunInfo:
    return RunInfo(Path(f"/runs/{method}_{seed}"), method, seed, SCENARIO, {"timesteps": 10}, {})


def condition(kind: str, runs: list[tuple[str, int, pd.DataFrame]]) -> Condition:
    cond = Condition(kind, "ddqn" if kind == "zsc" else None, "all" if kind == "zsc" else None, False)
    for method, seed, df in runs:
        cond.runs.append((info(method, seed), df, {"seed": 0, "episodes": len(df), "_path": f"{method}{seed}"}))
    return cond


def test_aggregation_and_tests_against_hand_computed_values() -> None:
    cond = condition("selfplay", [
        ("ippo", 0, frame([1, 2, 3])), ("ippo", 1, frame([4, 5, 6])),
        ("rpt", 0, frame([0, 2, 1])),
        ("shared-ppo", 0, frame([0, 0, 0])), ("shared-ppo", 1, frame([1, 1, 1])),
    ])  # fmt: skip
    results, comps = build_tables([cond], {})
    r = results.set_index("label")
    # ippo: seed means 2 and 5 -> mean 3.5; pooled std of 1..6 = sqrt(17.5 / 5) = sqrt(3.5);
    # SE across seeds = std([2, 5], ddof=1) / sqrt(2) = 2.1213 / 1.4142 = 1.5.
    assert r.loc["ippo", "seeds"] == 2 and r.loc["ippo", "episodes"] == 6
    assert r.loc["ippo", "mean"] == pytest.approx(3.5)
    assert r.loc["ippo", "std"] == pytest.approx(math.sqrt(3.5))
    assert r.loc["ippo", "se"] == pytest.approx(1.5)
    assert r.loc["ippo", "median"] == pytest.approx(3.5)
    # CI over seeds: the t interval 3.5 ± t(0.975, df=1) * 1.5 = 3.5 ± 19.059.
    half = stats.t.ppf(0.975, 1) * 1.5
    assert (r.loc["ippo", "ci_low"], r.loc["ippo", "ci_high"]) == pytest.approx((3.5 - half, 3.5 + half))
    assert (r.loc["ippo", "ci_unit"], r.loc["ippo", "ci_df"]) == ("seeds", 1.0)
    assert r.loc["rpt", "ci_unit"] == "episodes"
    # rpt: one seed -> SE across episodes = 1 / sqrt(3).
    assert r.loc["rpt", "mean"] == pytest.approx(1.0) and r.loc["rpt", "se"] == pytest.approx(1 / math.sqrt(3))
    assert list(results["label"]) == ["ippo", "shared-ppo", "rpt"]  # the paper's order, whatever the input order

    assert list(comps.columns) == list(COMPARISON_COLUMNS)
    c = comps.set_index(["a", "b"])
    # ippo vs rpt: rpt has one seed -> per-seed differences on the common episodes, then a t over seeds.
    # seed 0: [1, 2, 3] - [0, 2, 1] = [1, 0, 2] -> 1; seed 1: [4, 5, 6] - [0, 2, 1] = [4, 3, 5] -> 4.
    # Differences [1, 4]: mean 2.5, sd sqrt(4.5), se 1.5 -> t = 1.6667 with 1 df (p = 0.344). The episode-level
    # analysis of seed-averaged episodes would have said t = 4.33 with 2 df (p = 0.049): it leaves out the seeds.
    ir = c.loc[("ippo", "rpt")]
    assert (ir["unit"], ir["test"], ir["n"], ir["df"], ir["episodes"]) == ("seeds", TEST_SEED_DIFFS, 2, 1.0, 3)
    assert ir["diff"] == pytest.approx(2.5) and ir["se"] == pytest.approx(1.5)
    assert ir["t"] == pytest.approx(2.5 / 1.5) and ir["p"] == pytest.approx(2 * stats.t.sf(2.5 / 1.5, df=1))
    assert ir["seed_diffs"] == "1.00 4.00" and ir["d_z"] == pytest.approx(2.5 / math.sqrt(4.5))
    assert (ir["mean_a"], ir["mean_b"]) == (pytest.approx(3.5), pytest.approx(1.0))
    half = stats.t.ppf(0.975, 1) * 1.5
    assert (ir["ci_low"], ir["ci_high"]) == pytest.approx((2.5 - half, 2.5 + half))
    # MDE with 1 df: 16.334 * se = 24.5; no episode-level column is filled for a seed-level row.
    assert ir["mde"] == pytest.approx(min_detectable_difference(1.5, 1)) and ir["mde"] == pytest.approx(24.5, abs=0.01)
    assert np.isnan(ir["p_paired_t"]) and np.isnan(ir["p_wilcoxon"])
    # shared-ppo vs rpt: per seed, shared-ppo - rpt = 0 - 1 = -1 and 1 - 1 = 0.
    rs = c.loc[("shared-ppo", "rpt")]
    assert (rs["unit"], rs["seed_diffs"], rs["diff"]) == ("seeds", "-1.00 0.00", pytest.approx(-0.5))
    # ippo vs shared-ppo: two seeds each -> Welch on seed means [2, 5] vs [0, 1]: diff 3,
    # se = sqrt(4.5 / 2 + 0.5 / 2) = sqrt(2.5) -> t = 1.8974; Hedges g = 3 / sqrt(2.5) * (1 - 3 / 7) = 1.0842.
    # Welch-Satterthwaite df = 2.5² / (2.25² / 1 + 0.25² / 1) = 6.25 / 5.125 = 1.2195.
    isp = c.loc[("ippo", "shared-ppo")]
    assert (isp["unit"], isp["test"], isp["n"]) == ("seeds", TEST_WELCH, 4)
    assert isp["diff"] == pytest.approx(3.0)
    assert isp["welch_t"] == pytest.approx(3 / math.sqrt(2.5)) and isp["t"] == isp["welch_t"]
    assert isp["df"] == pytest.approx(6.25 / 5.125) and isp["se"] == pytest.approx(math.sqrt(2.5))
    assert isp["mde"] == pytest.approx(min_detectable_difference(math.sqrt(2.5), 6.25 / 5.125))
    assert isp["hedges_g"] == pytest.approx(3 / math.sqrt(2.5) * (1 - 3 / 7))
    # Holm over the three comparisons of the condition: the smallest p times 3, capped and monotone.
    p = comps["p"].to_numpy()
    order = np.argsort(p)
    assert comps["p_holm"].to_numpy()[order[0]] == pytest.approx(min(1.0, 3 * p[order[0]]))
    assert (comps["p_holm"] >= comps["p"] - 1e-12).all()
    assert all(v in ("no significant difference", "not testable") or "higher" in v for v in comps["verdict"])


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
    # One seed each: the paired t over the 4 common episodes, labelled with its unit (episodes), n and df.
    # differences [10, 20, 30, 40]: sd sqrt(500 / 3) = 12.910, se 6.455 -> t = 3.873 with 3 df.
    assert (row["unit"], row["test"], row["n"], row["df"]) == ("episodes", TEST_EPISODES, 4, 3.0)
    se = math.sqrt(500 / 3) / 2
    assert row["se"] == pytest.approx(se) and row["p_paired_t"] == pytest.approx(2 * stats.t.sf(25 / se, df=3))
    assert row["p"] == row["p_paired_t"] and row["mde"] == pytest.approx(min_detectable_difference(se, 3))


def test_method_vs_baseline_uses_per_seed_differences_on_common_episodes() -> None:
    # Three seeds on episode seeds 0..3; the baseline was played on 1..4: the common episodes are 1, 2, 3.
    base = frame([0, 0, 0, 0]).assign(episode_seed=[1, 2, 3, 4], team_return=[5.0, 1.0, 3.0, 100.0])
    cond = condition("selfplay", [
        ("ippo", 0, frame([9, 6, 2, 4])), ("ippo", 1, frame([9, 5, 5, 8])), ("ippo", 2, frame([9, 8, 3, 9])),
    ])  # fmt: skip
    _, comps = build_tables([cond], {0: {"scripted:greedy": base}})
    row = comps.set_index("b").loc["scripted:greedy"]
    # seed 0: [6, 2, 4] - [5, 1, 3] = 1; seed 1: [5, 5, 8] - [5, 1, 3] -> (0 + 4 + 5) / 3 = 3; seed 2: [8, 3, 9] -> 11/3
    diffs = np.array([1.0, 3.0, 11 / 3])
    ref = stats.ttest_1samp(diffs, 0.0)
    assert (row["unit"], row["n"], row["df"], row["episodes"]) == ("seeds", 3, 2.0, 3)
    assert row["diff"] == pytest.approx(diffs.mean()) and row["p"] == pytest.approx(float(ref.pvalue))
    assert row["mean_b"] == pytest.approx(3.0)  # the baseline over the common episodes, not its episode 4


def test_one_seed_side_first_keeps_the_sign() -> None:
    # a (ippo) has one seed, b (rpt) two: the per-seed differences are still a - b, one per seed of b.
    cond = condition("selfplay", [("ippo", 0, frame([4, 6])), ("rpt", 0, frame([1, 1])), ("rpt", 1, frame([2, 4]))])
    _, comps = build_tables([cond], {})
    row = comps.iloc[0]
    assert (row["a"], row["b"], row["seeds_a"], row["seeds_b"]) == ("ippo", "rpt", 1, 2)
    # 5 - 1 = 4 and 5 - 3 = 2
    assert (row["unit"], row["seed_diffs"], row["diff"], row["df"]) == ("seeds", "4.00 2.00", 3.0, 1.0)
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
    assert c.loc[("ippo", "scripted:greedy"), "unit"] == "seeds"


def test_report_markdown_states_unit_n_df_and_mde() -> None:
    sp = condition("selfplay", [("ippo", 0, frame([1, 2, 3])), ("ippo", 1, frame([4, 5, 7])),
                                ("rpt", 0, frame([0, 2, 1]))])  # fmt: skip
    slots = ["drone_0"] * 3
    z = condition("zsc", [("ippo", 0, frame([1, 1, 2], slots)), ("ippo", 1, frame([2, 5, 5], slots)),
                          ("rpt", 0, frame([0, 1, 1], slots))])  # fmt: skip
    results, comps = build_tables([sp, z], {})
    gaps = zsc_gaps([sp, z], {})
    md = _markdown([sp, z], results, comps, "runs", [], None, gaps)
    header = next(ln for ln in md.splitlines() if ln.startswith("| a | b |"))
    for col in ("unit", "test", "n", "df", "ci_low", "ci_high", "p", "mde", "p_holm", "verdict"):
        assert f"| {col} |" in header, col
    gap_header = next(ln for ln in md.splitlines() if ln.startswith("| label | seeds |"))
    for col in ("unit", "n", "df", "p", "mde"):
        assert f"| {col} |" in gap_header, col
    assert "80% probability at alpha 0.05" in md and "noncentral t" in md
    assert "says nothing about the variance between seeds" in md
    assert f"| {TEST_SEED_DIFFS} |" in md


def test_zsc_gap_against_hand_computed_values() -> None:
    slots = ["drone_0", "observer_0", "drone_1"]
    sp = condition("selfplay", [
        ("ippo", 0, frame([10, 20, 30])), ("ippo", 1, frame([0, 10, 20])),
        ("rpt", 0, frame([5, 5, 5])),
    ])  # fmt: skip
    z = condition("zsc", [
        ("ippo", 0, frame([4, 14, 30], slots)), ("ippo", 1, frame([0, 4, 8], slots)),
        ("rpt", 0, frame([6, 7, 5], slots)),
    ])  # fmt: skip
    base = {0: {"scripted:greedy": frame([1, 1, 1])}, 1: {"scripted:greedy": frame([1, 1, 1], slots)}}
    gaps = zsc_gaps([sp, z], base)
    assert list(gaps.columns) == list(GAP_COLUMNS)
    gaps = gaps.set_index("label")
    assert list(gaps.index) == ["ippo", "rpt", "scripted:greedy"]
    # ippo: seed 0 gaps (-6, -6, 0) -> -4; seed 1 gaps (0, -6, -12) -> -6; mean gap -5.
    ippo = gaps.loc["ippo"]
    assert ippo["seeds"] == 2 and ippo["gap"] == pytest.approx(-5.0) and ippo["seed_gaps"] == "-4.00 -6.00"
    assert ippo["self_play"] == pytest.approx(15.0) and ippo["zsc"] == pytest.approx(10.0)
    # Two seeds: the one-sample t over the per-seed gaps (-4, -6): mean -5, sd sqrt(2), se 1 -> t = -5, df = 1.
    # (Over seed-averaged episodes, (-3, -6, -6), it would have been t = -5 with 2 df: seeds left out.)
    assert (ippo["unit"], ippo["test"], ippo["n"], ippo["df"], ippo["episodes"]) == ("seeds", TEST_SEED_DIFFS, 2, 1, 3)
    assert ippo["p"] == pytest.approx(2 * stats.t.sf(5.0, df=1)) and ippo["se"] == pytest.approx(1.0)
    assert ippo["mde"] == pytest.approx(min_detectable_difference(1.0, 1))
    half = stats.t.ppf(0.975, 1)
    assert (ippo["gap_ci_low"], ippo["gap_ci_high"]) == pytest.approx((-5 - half, -5 + half))
    # rpt, one seed: gaps (1, 2, 0) -> mean 1, sd 1 -> t = sqrt(3), over episodes (df 2).
    rpt = gaps.loc["rpt"]
    assert (rpt["unit"], rpt["test"], rpt["n"], rpt["df"]) == ("episodes", TEST_EPISODES, 3, 2)
    assert rpt["gap"] == pytest.approx(1.0)
    assert rpt["p"] == pytest.approx(2 * stats.t.sf(math.sqrt(3), df=2))
    assert rpt["mde"] == pytest.approx(min_detectable_difference(1 / math.sqrt(3), 2))
    # A baseline with the same play in both: a zero gap, p = 1.
    assert gaps.loc["scripted:greedy", "gap"] == 0.0 and gaps.loc["scripted:greedy", "p"] == 1.0
    # Holm over the three rows.
    p = gaps["p"].to_numpy()
    assert gaps["p_holm"].min() == pytest.approx(min(1.0, 3 * p.min()))
    # ippo's p over 2 seeds is 0.126 and rpt's 0.225: none is significant.
    assert set(gaps["verdict"]) == {"no significant gap"}


def test_crossplay_seed_table(tmp_path: Path) -> None:
    """Seed-level cross-play per method from a cross-play folder: the jackknife with 3 seeds, means only with 2,
    nothing for a one-seed method."""
    from rpt_cli.report import crossplay_seed_table
    from rpt_cli.stats import crossplay_jackknife

    labels = ["ippo/s0", "ippo/s1", "ippo/s2", "rpt/s0", "rpt/s1", "ddqn/s100"]
    rng = np.random.default_rng(3)
    matrix = pd.DataFrame(rng.normal(0, 5, (6, 6)), index=labels, columns=labels)
    matrix.to_csv(tmp_path / "crossplay_matrix.csv")
    table = crossplay_seed_table(tmp_path, {"labels": labels, "runs": [None] * 6}).set_index("method")
    assert list(table.index) == ["ippo", "rpt"]
    want = crossplay_jackknife(matrix.iloc[:3, :3].to_numpy())
    assert table.loc["ippo", "cross_play"] == pytest.approx(want.cross_play)
    assert (table.loc["ippo", "gap_ci_low"], table.loc["ippo", "gap_ci_high"]) == pytest.approx(want.gap_ci)
    assert table.loc["ippo", "df"] == 2 and table.loc["ippo", "unit"] == "seeds (jackknife)"
    two = matrix.iloc[3:5, 3:5].to_numpy()
    assert table.loc["rpt", "cross_play"] == pytest.approx((two[0, 1] + two[1, 0]) / 2)
    assert table.loc["rpt", "gap"] == pytest.approx((two[0, 1] + two[1, 0]) / 2 - np.trace(two) / 2)
    assert pd.isna(table.loc["rpt", "cross_play_ci_low"]) and table.loc["rpt", "unit"] == "none (fewer than 3 seeds)"
