"""A study's Tables 1-2 beside the paper's, in the paper's terms: each method's mean ± the SD over its evaluation
episodes, with our interval and what it covers.

    python experiments/beside_paper.py experiments/results/full        # the markdown table, on stdout

The paper reports one run per method: its mean return over evaluation episodes ± their SD, in self-play (Table 1)
and with the held-out DDQN partner swapped into one random slot per episode (Table 2). Ours come from the
report's ``results.csv``: self-play, and ZSC with the DDQN partners pooled where there are several (else the one
partner), every slot drawn. The interval column is the report's 95 % interval; its estimand (what it covers: the
method's expected return over seeds and episodes, or one policy's over episodes where a method has one seed) is
named under the table, from the same file.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import pandas as pd

#: The paper's Tables 1-2: mean ± SD over the evaluation episodes of one run per method (3M steps per policy).
PAPER = {
    "self-play": {"shared-ppo": (-4.20, 24.71), "ippo": (125.06, 141.62), "rpt": (153.38, 157.39)},
    "zsc": {"shared-ppo": (6.00, 35.93), "ippo": (129.38, 153.70), "rpt": (174.52, 180.29)},
}
NAMES = {"shared-ppo": "shared PPO", "ippo": "IPPO", "rpt": "RPT"}


def zsc_condition(results: pd.DataFrame) -> str:
    """The ZSC condition that stands for Table 2: the DDQN partners pooled, else the only DDQN partner."""
    conditions = sorted(set(results["condition"]))
    pooled = [c for c in conditions if c.startswith("ZSC (ddqn,") and "pooled" in c and "all slots" in c]
    single = [c for c in conditions if c.startswith("ZSC (ddqn_seed") and "all slots" in c]
    if pooled:
        return pooled[0]
    if len(single) == 1:
        return single[0]
    raise SystemExit(f"no single ZSC condition with the DDQN partner(s) among {conditions}")


def table(folder: Path) -> str:
    """The markdown table of ``folder`` (a report: results.csv, sweep.json) beside the paper's."""
    results = pd.read_csv(folder / "results.csv")
    sweep = json.loads((folder / "sweep.json").read_text())
    steps = int(sweep["timesteps_per_policy"])
    rows = results[(results["mode"] == "stochastic") & (results["swapped_slot"] == "any")]
    zsc = zsc_condition(rows)
    lines = [
        f"| | paper, 3M/policy (1 run): mean ± episode SD | ours, {steps:,}/policy: mean ± episode SD | ours: 95 % "
        "interval |",
        "|---|---:|---:|---:|",
    ]
    estimands: dict[str, str] = {}
    for key, condition, title in (("self-play", "self-play", "Table 1, self-play"), ("zsc", zsc, f"Table 2, {zsc}")):
        lines.append(f"| **{title}** | | | |")
        for method, (mean, sd) in PAPER[key].items():
            got = rows[(rows["condition"] == condition) & (rows["label"] == method)]
            if got.empty:
                lines.append(f"| {NAMES[method]} | {mean:.2f} ± {sd:.2f} | not run | |")
                continue
            r = got.iloc[0]
            seeds = int(r["seeds"])
            estimands.setdefault(r["ci_estimand"], f"{seeds} seed{'s' * (seeds != 1)}, {int(r['episodes']):,} episodes")
            mark = "*" * (list(estimands).index(r["ci_estimand"]) + 1)
            lines.append(
                f"| {NAMES[method]} | {mean:.2f} ± {sd:.2f} | {r['mean']:.1f} ± {r['std']:.1f} | "
                f"[{r['ci_low']:.1f}, {r['ci_high']:.1f}]{mark} |"
            )
    lines.append("")
    for k, (estimand, size) in enumerate(estimands.items(), 1):
        lines.append(f"{'*' * k} The interval for {estimand}; {size}.")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("folder", type=Path, help="a study's report folder (results.csv, sweep.json)")
    args = parser.parse_args(argv)
    if not (args.folder / "results.csv").is_file():
        print(f"error: {args.folder} holds no results.csv; pass a report folder", file=sys.stderr)
        return 2
    sys.stdout.write(table(args.folder))
    return 0


if __name__ == "__main__":
    sys.exit(main())
