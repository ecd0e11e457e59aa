"""Scripted baselines on a scenario: mean team return, episode length and captures over fixed episode seeds.

Usage: python experiments/baselines.py [--scenario simple_fleet_2q2o] [--episodes 200] [--seed 0] [--out FILE.csv]
Episode j is seeded seed + j for every policy (common random numbers), so the rows are paired.
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

from envs.hemac.config import make_config
from envs.hemac.scripted import SCRIPTED_POLICIES
from rpt_cli.evaluate import scripted_team, selfplay
from rpt_cli.vecenv import EnvSpec


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="simple_fleet_2q2o")
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None, help="also write the table as CSV")
    args = ap.parse_args()
    env = EnvSpec(scenario=make_config(args.scenario))
    rows = []
    for name in SCRIPTED_POLICIES:
        df = selfplay(scripted_team(name, env), args.episodes, seed=args.seed)
        ret = df["team_return"]
        n = len(df)
        rows.append(
            {
                "policy": name,
                "episodes": n,
                "team_return_mean": round(float(ret.mean()), 2),
                "team_return_std": round(float(ret.std(ddof=1)), 2),
                "team_return_sem": round(float(ret.std(ddof=1)) / math.sqrt(n), 2),
                "length_mean": round(float(df["length"].mean()), 1),
                "captures_mean": round(float(df["captures"].mean()), 3),
                "full_length_fraction": round(float((df["end_reason"] == "time_limit").mean()), 3),
            }
        )
    print(f"# {args.scenario}, {args.episodes} episodes, seeds {args.seed}..{args.seed + args.episodes - 1}")
    print("| " + " | ".join(rows[0]) + " |")
    print("|" + "---|" * len(rows[0]))
    for r in rows:
        print("| " + " | ".join(str(v) for v in r.values()) + " |")
    if args.out:
        with open(args.out, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)


if __name__ == "__main__":
    main()
