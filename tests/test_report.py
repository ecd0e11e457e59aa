"""`rpt report` aggregation against hand-computed values on a small fixed table: seed means, pooled std,
seed-level SE, paired and seed-level tests, Holm, per-slot ZSC rows."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from envs.hemac.config import make_config
from rpt_cli.report import Condition, RunInfo, build_tables, zsc_gaps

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
    assert r.loc["ippo", "ci_low"] >= 1.0 and r.loc["ippo", "ci_high"] <= 6.0
    # rpt: one seed -> SE across episodes = 1 / sqrt(3).
    assert r.loc["rpt", "mean"] == pytest.approx(1.0) and r.loc["rpt", "se"] == pytest.approx(1 / math.sqrt(3))
    assert list(results["label"]) == ["ippo", "shared-ppo", "rpt"]  # the paper's order, whatever the input order

    c = comps.set_index(["a", "b"])
    # ippo vs rpt: rpt has one seed -> paired over episodes. ippo's per-episode mean over seeds is [2.5, 3.5, 4.5];
    # differences [2.5, 1.5, 3.5]: mean 2.5, sd 1 -> t = 2.5 / (1 / sqrt 3) = 4.3301, d_z = 2.5.
    ir = c.loc[("ippo", "rpt")]
    assert ir["unit"] == "episodes (paired t)"
    assert ir["diff"] == pytest.approx(2.5) and ir["paired_t"] == pytest.approx(2.5 * math.sqrt(3))
    assert ir["d_z"] == pytest.approx(2.5)
    # ippo vs shared-ppo: two seeds each -> Welch on seed means [2, 5] vs [0, 1]: diff 3,
    # se = sqrt(4.5 / 2 + 0.5 / 2) = sqrt(2.5) -> t = 1.8974; Hedges g = 3 / sqrt(2.5) * (1 - 3 / 7) = 1.0842.
    isp = c.loc[("ippo", "shared-ppo")]
    assert isp["unit"] == "seeds (Welch)"
    assert isp["diff"] == pytest.approx(3.0)
    assert isp["welch_t"] == pytest.approx(3 / math.sqrt(2.5))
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
    gaps = zsc_gaps([sp, z], base).set_index("label")
    assert list(gaps.index) == ["ippo", "rpt", "scripted:greedy"]
    # ippo: seed 0 gaps (-6, -6, 0) -> -4; seed 1 gaps (0, -6, -12) -> -6; mean gap -5. Per episode over seeds:
    # (-3, -6, -6): the paired t over episodes has mean -5, sd sqrt(3) -> t = -5 / (sqrt(3) / sqrt(3)) = -5.
    ippo = gaps.loc["ippo"]
    assert ippo["seeds"] == 2 and ippo["gap"] == pytest.approx(-5.0) and ippo["seed_gaps"] == "-4.00 -6.00"
    assert ippo["self_play"] == pytest.approx(15.0) and ippo["zsc"] == pytest.approx(10.0)
    assert ippo["p_paired_t"] == pytest.approx(2 * stats.t.sf(5.0, df=2))
    # Two seeds: the test is the paired t over seed means, gaps (-4, -6): mean -5, sd sqrt(2) -> t = -5, df = 1.
    assert ippo["unit"].startswith("seeds") and ippo["p_seeds"] == pytest.approx(2 * stats.t.sf(5.0, df=1))
    # rpt, one seed: gaps (1, 2, 0) -> mean 1, sd 1 -> t = sqrt(3), over episodes.
    rpt = gaps.loc["rpt"]
    assert rpt["unit"] == "episodes (paired t)" and rpt["gap"] == pytest.approx(1.0)
    assert rpt["p"] == pytest.approx(2 * stats.t.sf(math.sqrt(3), df=2))
    # A baseline with the same play in both: a zero gap, p = 1.
    assert gaps.loc["scripted:greedy", "gap"] == 0.0 and gaps.loc["scripted:greedy", "p"] == 1.0
    # Holm over the three rows.
    p = gaps["p"].to_numpy()
    assert gaps["p_holm"].min() == pytest.approx(min(1.0, 3 * p.min()))
    # ippo's p over 2 seeds is 0.126 and rpt's 0.225: none is significant.
    assert set(gaps["verdict"]) == {"no significant gap"}
