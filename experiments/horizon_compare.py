"""The rollout horizon's effect on one learner at one budget: two IPPO runs with the same seed and code, one on 64
copies (8 consecutive own steps per stream between updates) and one on 4 (128), compared on their training
curves, their periodic self-play, their final self-play on the same 200 episodes and their speed.

    python experiments/horizon_compare.py BEFORE_RUN AFTER_RUN --out experiments/results/horizon

Each run needs ``eval/selfplay_stochastic.csv`` (``rpt eval RUN``). Writes ``horizon.csv``, ``horizon.md``,
``training_curves.png``, ``eval_over_training.png`` and ``provenance.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd

from rpt_cli.plots import plot_eval_over_training, plot_training_curves
from rpt_cli.provenance import relative_path, write_provenance
from rpt_cli.stats import summarize


def describe(run: Path, out: Path) -> dict[str, object]:
    summary = json.loads((run / "summary.json").read_text())
    config = (run / "config.toml").read_text()
    episodes = pd.read_csv(run / "episodes.csv")
    selfplay = pd.read_csv(run / "eval" / "selfplay_stochastic.csv")["team_return"].to_numpy()
    s = summarize([selfplay])
    horizon = next(iter(summary["horizon"].values()))
    return {
        "run": relative_path(run, out),  # relative to the results folder, as every results file names a run
        "num_envs": summary["num_envs"],
        "horizon": horizon.get("horizon_mean"),
        "env_steps": summary["env_steps"],
        "seconds": summary["seconds"],
        "env_steps_per_s": round(summary["env_steps"] / summary["seconds"], 1),
        "train_return_last_500": round(float(episodes["team_return"].tail(500).mean()), 2),
        "selfplay_mean": round(s.mean, 2),
        "selfplay_ci_low": round(s.ci_low, 2),
        "selfplay_ci_high": round(s.ci_high, 2),
        "config_horizon": "horizon = 0" not in config,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before", type=Path, help="the 64-copy run (horizon 8)")
    parser.add_argument("after", type=Path, help="the 4-copy run (horizon 128)")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    rows = [describe(args.before, args.out), describe(args.after, args.out)]
    labels = [f"{r['num_envs']} copies, horizon {r['horizon']:g}" for r in rows]
    table = pd.DataFrame(rows, index=labels)
    table.to_csv(args.out / "horizon.csv", index_label="setting")
    # Paired on the 200 common evaluation episodes: after minus before.
    a = pd.read_csv(args.before / "eval" / "selfplay_stochastic.csv")["team_return"].to_numpy()
    b = pd.read_csv(args.after / "eval" / "selfplay_stochastic.csv")["team_return"].to_numpy()
    d = b - a
    se = float(d.std(ddof=1) / np.sqrt(len(d)))
    lines = ["| setting | copies | horizon | env steps/s (as run) | training return, last 500 episodes | "
             "self-play, 200 episodes [95 % CI] |", "|---|---:|---:|---:|---:|---:|"]  # fmt: skip
    for label, r in zip(labels, rows, strict=True):
        lines.append(f"| {label} | {r['num_envs']} | {r['horizon']:g} | {r['env_steps_per_s']:,} | "
                     f"{r['train_return_last_500']} | {r['selfplay_mean']} [{r['selfplay_ci_low']}, "
                     f"{r['selfplay_ci_high']}] |")  # fmt: skip
    lines += ["", f"Self-play, 128 minus 8, paired over the 200 common episodes (one seed: says nothing about "
              f"seed-to-seed spread): {d.mean():+.2f} ± {1.96 * se:.2f} (95 % normal interval)."]  # fmt: skip
    (args.out / "horizon.md").write_text("\n".join(lines) + "\n")
    curves = {
        label: [(pd.read_csv(run / "episodes.csv")["env_steps"], pd.read_csv(run / "episodes.csv")["team_return"])]
        for label, run in zip(labels, (args.before, args.after), strict=True)
    }
    plot_training_curves(curves, args.out / "training_curves.png", window=200, xlabel="env steps",
                         title="IPPO seed 0: training return by rollout horizon")  # fmt: skip
    points = []
    for label, run in zip(labels, (args.before, args.after), strict=True):
        ev = pd.read_csv(run / "eval_during_training.csv")
        ev = ev[ev["condition"] == "selfplay"]
        points.append(pd.DataFrame({"label": label, "seed": 0, "condition": "self-play", "x": ev["env_steps"],
                                    "mean": ev["mean"], "se": ev["se"]}))  # fmt: skip
    plot_eval_over_training(pd.concat(points), args.out / "eval_over_training.png", xlabel="env steps",
                            title="IPPO seed 0: periodic self-play (50 episodes) by rollout horizon")  # fmt: skip
    write_provenance(args.out, [args.before, args.after])
    print((args.out / "horizon.md").read_text())


if __name__ == "__main__":
    main()
