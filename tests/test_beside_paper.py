"""experiments/beside_paper.py: the paper's Tables 1-2 beside a study's, on the committed 0.1 study (whose table in
docs/results.md it must reproduce) and on a one-seed, one-partner study as the full-budget one is."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
from conftest import load_script

ROOT = Path(__file__).resolve().parents[1]
beside = load_script(ROOT / "experiments" / "beside_paper.py", "beside_paper")


def test_the_committed_study_gives_the_table_the_results_page_shows() -> None:
    text = beside.table(ROOT / "experiments" / "results" / "reproduce")
    page = (ROOT / "docs" / "results.md").read_text()
    # Each method's row, in the page's own rounding: paper, ours ± episode SD, our interval.
    for ours in ("50.6 ± 64.8 | [22.7, 78.5]", "54.4 ± 75.5 | [35.3, 73.4]", "54.5 ± 70.6 | [40.1, 69.0]",
                 "53.6 ± 72.2 | [29.9, 77.2]", "48.9 ± 70.4 | [30.9, 67.0]", "53.6 ± 71.9 | [31.9, 75.2]"):  # fmt: skip
        assert ours in text and ours in page, ours
    assert "| shared PPO | -4.20 ± 24.71 | 50.6 ± 64.8 |" in text
    assert "**Table 2, ZSC (ddqn, 3 partners pooled, all slots)**" in text
    assert "5 seeds, 3,000 episodes" in text


def test_one_seed_and_one_partner(tmp_path: Path) -> None:
    """The full-budget design: the only DDQN partner's condition stands for Table 2, the interval is one policy's
    over its episodes and says so, and a method not run is said to be."""
    one = "this policy's expected return (its seed fixed; episodes random)"
    rows = []
    for condition in ("self-play", "ZSC (ddqn_seed100, all slots)", "ZSC (scripted:greedy, all slots)"):
        for k, label in enumerate(("ippo", "rpt")):
            rows.append({"condition": condition, "mode": "stochastic", "swapped_slot": "any", "label": label,
                         "seeds": 1, "episodes": 200, "mean": 100.0 + k, "std": 50.0, "ci_low": 90.0 + k,
                         "ci_high": 110.0 + k, "ci_estimand": one})  # fmt: skip
    pd.DataFrame(rows).to_csv(tmp_path / "results.csv", index=False)
    (tmp_path / "sweep.json").write_text(json.dumps({"timesteps_per_policy": 3_000_000}))
    text = beside.table(tmp_path)
    assert "ours, 3,000,000/policy" in text and "**Table 2, ZSC (ddqn_seed100, all slots)**" in text
    assert "| RPT | 153.38 ± 157.39 | 101.0 ± 50.0 | [91.0, 111.0]* |" in text
    assert "| shared PPO | -4.20 ± 24.71 | not run | |" in text
    assert text.rstrip().endswith(f"* The interval for {one}; 1 seed, 200 episodes.")
    assert beside.main([str(tmp_path / "nothing")]) == 2
