"""Learning check for a training run: its training curve against the scripted baselines, and its final target
policies evaluated on the baselines' episode seeds, paired episode by episode.

Usage: python experiments/learning_check.py RUN [--episodes 200] [--out DIR]
Writes DIR/curve.png, DIR/curve.csv (team return per 10,000 env steps) and DIR/summary.json, and prints them.
"""

from __future__ import annotations

import argparse
import json
import tomllib
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from envs.hemac.config import make_config
from rpt_cli.evaluate import load_team, scripted_team, selfplay
from rpt_cli.vecenv import EnvSpec


def paired(diff: np.ndarray, rng: np.random.Generator, n_boot: int = 10_000) -> dict[str, float]:
    means = rng.choice(diff, size=(n_boot, diff.size), replace=True).mean(axis=1)
    lo, hi = np.percentile(means, [2.5, 97.5])
    return {"mean_difference": float(diff.mean()), "ci95_low": float(lo), "ci95_high": float(hi)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", type=Path)
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("experiments/learning_check"))
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    df = pd.read_csv(args.run / "episodes.csv")
    bins = (df["env_steps"] // 10_000) * 10_000
    curve = df.groupby(bins)["team_return"].agg(["mean", "count"]).rename_axis("env_steps").reset_index()
    curve.to_csv(args.out / "curve.csv", index=False, float_format="%.3f")

    base = {
        name: selfplay(
            scripted_team(name, EnvSpec(scenario=make_config("simple_fleet_2q2o"))), args.episodes, args.seed
        )["team_return"].to_numpy()
        for name in ("random", "brake-circle", "greedy")
    }
    team = load_team(args.run)
    det = selfplay(team, args.episodes, args.seed, deterministic=True)
    sto = selfplay(team, args.episodes, args.seed, deterministic=False)
    rng = np.random.default_rng(0)
    bc = base["brake-circle"]
    det_r, sto_r = det["team_return"].to_numpy(), sto["team_return"].to_numpy()
    summary = {
        "run": str(args.run),
        "episodes": args.episodes,
        "episode_seeds": f"{args.seed}..{args.seed + args.episodes - 1}",
        "env_steps": int(df["env_steps"].max()),
        "training_return_last_100_episodes": float(df["team_return"].tail(100).mean()),
        "eval_deterministic_mean": float(det.team_return.mean()),
        "eval_deterministic_std": float(det.team_return.std(ddof=1)),
        "eval_stochastic_mean": float(sto.team_return.mean()),
        "eval_stochastic_std": float(sto.team_return.std(ddof=1)),
        "eval_stochastic_length_mean": float(sto.length.mean()),
        "eval_stochastic_captures_mean": float(sto.captures.mean()),
        "baselines_mean": {k: float(v.mean()) for k, v in base.items()},
        "deterministic_minus_brake_circle": paired(det_r - bc, rng),
        "stochastic_minus_brake_circle": paired(sto_r - bc, rng),
    }
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")

    fig, ax = plt.subplots(figsize=(7, 4))
    ma = df["team_return"].rolling(200, min_periods=20).mean()
    ax.plot(df["env_steps"], df["team_return"], ".", ms=1, alpha=0.15, color="grey", label="episodes")
    ax.plot(df["env_steps"], ma, color="C0", lw=2, label="training team return (200-episode moving average)")
    styles = {"brake-circle": "C3", "greedy": "C2", "random": "C7"}
    for name, stats in base.items():
        ax.axhline(stats.mean(), ls="--", color=styles[name], label=f"{name} ({stats.mean():.0f})")
    ax.set_xlabel("env steps")
    ax.set_ylabel("team return")
    ax.set_ylim(-40, 320)
    train = tomllib.loads((args.run / "config.toml").read_text())["train"]
    ax.set_title(f"{train['method']} on {train['scenario']}, seed {train['seed']}")
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(args.out / "curve.png", dpi=120)
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
