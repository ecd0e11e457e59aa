"""Evaluation speed: self-play through the one rollout loop against the episode runner evaluation used before it
(kept in tests/oracles), on the same trained IPPO team, episodes and process.

Usage: python experiments/bench/bench_eval.py [--episodes 200] [--num-envs 256] [--timesteps 20000] [--repeats 3]
Prints the best of ``--repeats`` wall times per action mode and the ratio loop / old runner.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests"))

from oracles.hemac_episodes import run_team_episodes

from rpt_cli.config import load_train_config
from rpt_cli.evaluate import load_team, selfplay
from rpt_cli.train import run


class _Actor:
    def __init__(self, policy: object, deterministic: bool) -> None:
        self.policy, self.deterministic = policy, deterministic

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.asarray(self.policy.predict(obs, deterministic=self.deterministic))  # type: ignore[attr-defined]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--num-envs", type=int, default=256)
    ap.add_argument("--timesteps", type=int, default=20_000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "ippo"
        cfg = load_train_config(None, {"method": "ippo", "timesteps": args.timesteps, "out": out, "eval_every": 0,
                                       "learner_processes": 0})  # fmt: skip
        run(cfg, progress=False)
        team = load_team(out)
        scenario = team.env.scenario
        print(f"IPPO trained {args.timesteps:,} steps; {args.episodes} episodes on {args.num_envs} copies")
        print("| actions | one loop (s) | old runner (s) | loop / old |")
        print("|---|---:|---:|---:|")
        for det in (True, False):
            new, old = [], []
            for _ in range(args.repeats):
                t = time.perf_counter()
                selfplay(team, args.episodes, 0, det, num_envs=args.num_envs)
                new.append(time.perf_counter() - t)
                for k in range(len(team.slots)):
                    team.target(k).policy.seed_eval(0)
                actors = [[_Actor(team.target(k).policy, det)] for k in range(len(team.slots))]
                t = time.perf_counter()
                run_team_episodes(scenario, actors, None, list(range(args.episodes)), num_envs=args.num_envs)
                old.append(time.perf_counter() - t)
            mode = "deterministic" if det else "sampled"
            print(f"| {mode} | {min(new):.2f} | {min(old):.2f} | {min(new) / min(old):.2f} |")


if __name__ == "__main__":
    main()
