"""Env throughput: the PettingZoo facade (one copy) against the batched core (64 and 256 copies), in one run.

Usage: python experiments/bench/bench_env.py [--seconds S]    (or: make bench-env)

Actions are uniform random, drawn in advance so that the figure measures the environment, not the sampler; the
facade is also timed with gymnasium's ``action_space.sample()`` per agent, as a user's random loop would run.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from envs.hemac import HeMACCore, parallel_env


def bench_facade(seconds: float, sample: bool) -> float:
    env = parallel_env("simple_fleet_2q2o")
    rng = np.random.default_rng(0)
    agents = env.possible_agents
    for a in agents:
        env.action_space(a).seed(0)
    table = rng.integers(0, 5, size=(4096, len(agents)))
    env.reset(seed=0)
    cycles = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(256):
            if sample:
                actions = {a: env.action_space(a).sample() for a in agents}
            else:
                row = table[cycles % 4096]
                actions = {a: int(row[k]) for k, a in enumerate(agents)}
            env.step(actions)
            cycles += 1
            if not env.agents:
                env.reset()
    return cycles / (time.perf_counter() - t0)


def bench_core(num_envs: int, seconds: float) -> float:
    core = HeMACCore("simple_fleet_2q2o", num_envs)
    core.reset(seeds=0)
    rng = np.random.default_rng(0)
    oa = rng.integers(0, 5, size=(64, num_envs, 2))
    da = rng.integers(0, 5, size=(64, num_envs, 2))
    steps = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for k in range(64):
            core.step(oa[k], da[k])
        steps += 64
    return steps * num_envs / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=3.0, help="time per measurement")
    args = ap.parse_args()
    # Warm up (numba's compiled kernels load from cache on the first call).
    bench_core(4, 0.2)
    bench_facade(0.2, sample=False)
    facade = bench_facade(args.seconds, sample=False)
    facade_sample = bench_facade(args.seconds, sample=True)
    core64 = bench_core(64, args.seconds)
    core256 = bench_core(256, args.seconds)
    reference = 1300.0  # cycles/s of the reference code, SPEC.md section 14 (not re-measured here)
    print(f"# make bench-env on {platform.processor() or platform.machine()}, {os.cpu_count()} cores")
    print("| what | cycles/s | vs facade | vs reference 1,300 |")
    print("|---|---:|---:|---:|")
    rows = [
        ("facade, 1 copy, pre-drawn actions", facade),
        ("facade, 1 copy, action_space.sample()", facade_sample),
        ("batched core, 64 copies", core64),
        ("batched core, 256 copies", core256),
    ]
    for name, v in rows:
        print(f"| {name} | {v:,.0f} | {v / facade:.1f}x | {v / reference:.1f}x |")


if __name__ == "__main__":
    main()
