"""Training throughput: env steps/s of IPPO with the paper's hyperparameters, against a naive baseline measured
in the same run, plus RPT's and DDQN's env steps/s and the peak resident memory of each.

Usage: python experiments/bench/bench_train.py [--steps N] [--num-envs E]    (or: make bench-train)

* naive: the loop a user would write with plain SB3 — one env copy through the PettingZoo facade, one SB3 PPO
  per agent, a single-sample ``policy(obs)`` per agent per step, ``rollout_buffer.add`` and, every 512 steps,
  ``compute_returns_and_advantage`` + ``train()``. Same hyperparameters, one torch thread.
* rpt: ``rpt train`` 's core (``rpt_cli.train.run``) on the batched core with E copies.
Each case runs in its own process so that its peak RSS is its own; env steps/s is the training loop's own rate
(process start-up, learner construction and learner-process start-up are excluded).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def naive_ippo(steps: int) -> float:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.utils import obs_as_tensor

    from envs.hemac import parallel_env
    from rpt_cli.learners.base import build_sb3_algorithm
    from rpt_cli.learners.hparams import PPOConfig

    torch.set_num_threads(1)
    cfg = PPOConfig()
    env = parallel_env("simple_fleet_2q2o")
    hp = {
        "learning_rate": cfg.learning_rate, "n_steps": cfg.n_steps, "batch_size": cfg.batch_size,
        "n_epochs": cfg.n_epochs, "gamma": cfg.gamma, "gae_lambda": cfg.gae_lambda, "clip_range": cfg.clip_range,
        "ent_coef": cfg.ent_coef, "max_grad_norm": cfg.max_grad_norm,
        "policy_kwargs": {"net_arch": {"pi": [256, 256], "vf": [256, 256]}},
    }  # fmt: skip
    models = {
        a: build_sb3_algorithm(PPO, env.observation_space(a), env.action_space(a), torch.device("cpu"), hp)
        for a in env.possible_agents
    }
    t0 = time.perf_counter()
    obs, _ = env.reset(seed=0)
    starts = dict.fromkeys(env.possible_agents, True)
    for _ in range(steps):
        actions, cache = {}, {}
        for a, m in models.items():
            with torch.no_grad():
                act, value, logp = m.policy(obs_as_tensor(obs[a][None], m.device))
            actions[a] = int(act[0])
            cache[a] = (act.numpy(), value, logp)
        nxt, rew, term, trunc, _ = env.step(actions)
        done = any(term.values()) or any(trunc.values())
        for a, m in models.items():
            act, value, logp = cache[a]
            m.rollout_buffer.add(obs[a][None], act, np.array([rew[a]]), np.array([starts[a]]), value, logp)
            starts[a] = done
            if m.rollout_buffer.full:
                with torch.no_grad():
                    last = m.policy.predict_values(obs_as_tensor(nxt[a][None], m.device))
                m.rollout_buffer.compute_returns_and_advantage(last, np.array([done]))
                m.train()
                m.rollout_buffer.reset()
        obs = env.reset()[0] if done else nxt
    return steps / (time.perf_counter() - t0)


def rpt_run(method: str, steps: int, num_envs: int, processes: int = 0) -> float:
    from rpt_cli.config import load_train_config
    from rpt_cli.train import run

    with tempfile.TemporaryDirectory() as tmp:
        cfg = load_train_config(
            None,
            {
                "method": method,
                "timesteps": steps,
                "num_envs": num_envs,
                "out": Path(tmp) / "run",
                "learner_processes": processes,
            },
        )
        result = run(cfg, progress=False)
        return result.env_steps / result.seconds


def child(case: str, steps: int, num_envs: int) -> None:
    if case == "naive-ippo":
        rate = naive_ippo(steps)
    else:
        # rpt counts --timesteps per trained policy: RPT runs pool-size (3) x that many env steps.
        method, _, procs = case.partition("@")
        per_policy = steps // 3 if method == "rpt" else steps
        rate = rpt_run(method, per_policy, num_envs, int(procs or 0))
    # Peak RSS of this process; with learner processes, plus (number of workers x the largest worker's peak),
    # an upper bound of their sum.
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    if "@" in case:
        rss_mb += resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024 * int(case.partition("@")[2])
    print(json.dumps({"case": case, "env_steps_per_s": rate, "peak_rss_mb": rss_mb}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=60_000, help="env steps of the rpt ippo and rpt cases")
    ap.add_argument("--ddqn-steps", type=int, default=40_000, help="env steps of the ddqn cases (updates from 16,000)")
    ap.add_argument("--naive-steps", type=int, default=6_000, help="env steps of the naive baseline")
    ap.add_argument("--num-envs", type=int, default=64)
    ap.add_argument("--case", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.case:
        child(args.case, args.naive_steps if args.case == "naive-ippo" else args.steps, args.num_envs)
        return
    rows = {}
    for case in ("naive-ippo", "ippo", "ippo@2", "rpt", "rpt@2", "ddqn", "ddqn@2"):
        steps = args.ddqn_steps if case.startswith("ddqn") else args.steps
        cmd = [sys.executable, __file__, "--case", case, "--steps", str(steps)]
        cmd += ["--naive-steps", str(args.naive_steps), "--num-envs", str(args.num_envs)]
        out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.strip().splitlines()[-1]
        rows[case] = json.loads(out)
    base = rows["naive-ippo"]["env_steps_per_s"]
    print(
        f"# make bench-train on {platform.machine()}, {os.cpu_count()} cores, --steps {args.steps}, --ddqn-steps "
        f"{args.ddqn_steps}, --num-envs {args.num_envs}, naive baseline {args.naive_steps} steps"
    )
    print("| case | env steps/s | vs naive IPPO | peak RSS (MB) |")
    print("|---|---:|---:|---:|")
    names = {"naive-ippo": "naive IPPO (plain SB3, 1 copy via the facade)"}
    for case in rows:
        method, _, procs = case.partition("@")
        if method != "naive-ippo":
            extra = f", --learner-processes {procs}" if procs else ""
            names[case] = f"rpt train --method {method} ({args.num_envs} copies{extra})"
    for case, r in rows.items():
        rate = r["env_steps_per_s"]
        print(f"| {names[case]} | {rate:,.0f} | {rate / base:.2f}x | {r['peak_rss_mb']:,.0f} |")


if __name__ == "__main__":
    main()
