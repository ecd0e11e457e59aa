"""This checkout's C++ gradient steps against another revision's, in one process.

Usage: python experiments/bench/native_ab.py --base REV [--rounds 30] [--block 50]

REV's ``rpt_cli/learners/backend/csrc/dense_steps.cpp`` (``git show``) is built into the extension cache if it is not
there yet (about a minute), and both builds are loaded into this process. The learners are ``bench_train.py``'s
(a drone's spaces, the paper's configs, one torch thread). Each round times, with each build in turn:

* DQN and DDQN: ``--block`` calls of ``maybe_update`` after 4 own transitions (the replay holding 10,000), CPU
  time per gradient step;
* PPO: one update after a 128-step rollout on 4 streams (512 transitions, 24 minibatches), CPU time per
  minibatch.

The two builds train the same learners, switching between blocks, and which goes first alternates round by
round, so a drift of the machine's speed falls on both; one untimed round comes first. CPU time is
``time.process_time`` (this process's own). The Python side is this checkout's for both builds, so REV's C++
functions must take the arguments this checkout passes; where they do not, the first call fails with
pybind11's error naming the function.

Prints, per case, each build's median and 10th percentile over the rounds, and the base's median over this
checkout's.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_train

ROOT = Path(__file__).resolve().parents[2]


def base_module(rev: str) -> Any:
    """REV's build of the C++ steps, from the cache or built into it."""
    from rpt_cli.learners.backend import native

    rel = native.SOURCE.relative_to(ROOT).as_posix()
    shown = subprocess.run(["git", "show", f"{rev}:{rel}"], cwd=ROOT, capture_output=True, check=False)
    if shown.returncode != 0:
        raise SystemExit(f"native_ab: cannot read {rel} at {rev!r}: {shown.stderr.decode().strip()}")
    with tempfile.TemporaryDirectory() as tmp:
        source = Path(tmp) / native.SOURCE.name
        source.write_bytes(shown.stdout)
        return native.load(source)


def dqn_case(double: bool, block: int) -> Callable[[], float]:
    from rpt_cli.learners import DQNConfig

    cfg = DQNConfig(learning_starts=10_000, random_steps=0, double=double)
    learner, feed = bench_train.filled_dqn_learner(cfg)
    steps = 4 * cfg.gradient_steps // cfg.update_interval

    def run() -> float:
        # A few updates untimed first, so that the other build's code and data leave the caches.
        spent = bench_train.update_cpu_seconds(learner, feed, block, warmup=max(2, block // 10))
        return spent / (block * steps) * 1e6

    return run


def ppo_case() -> Callable[[], float]:
    learner, rollout = bench_train.ppo_learner_with_rollout()

    def run() -> float:
        rollout()
        start = time.process_time()
        stats = learner.maybe_update()
        assert stats is not None
        return (time.process_time() - start) / stats["n_gradient_steps"] * 1e6

    return run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--base", required=True, help="git revision whose C++ steps are the baseline")
    parser.add_argument("--rounds", type=int, default=30)
    parser.add_argument("--block", type=int, default=50, help="DQN/DDQN updates per build per round")
    args = parser.parse_args()
    if args.rounds < 1 or args.block < 1:
        raise SystemExit("native_ab: --rounds and --block must be >= 1")
    from rpt_cli.learners.backend import native

    torch.set_num_threads(1)
    this = native.module()
    if this is None:
        raise SystemExit("native_ab: this checkout's C++ steps are off (RPT_NATIVE=0) or could not be built")
    builds = {f"base {args.base}": base_module(args.base), "this checkout": this}
    cases = {
        "DQN gradient step (4 own transitions per update)": dqn_case(False, args.block),
        "DDQN gradient step": dqn_case(True, args.block),
        "PPO minibatch": ppo_case(),
    }
    times: dict[str, dict[str, list[float]]] = {case: {b: [] for b in builds} for case in cases}
    for run in cases.values():  # untimed: each case's first update with each build (plans, caches, lazy imports)
        for mod in builds.values():
            native._MODULE = mod
            run()
    for rnd in range(args.rounds):
        order = list(builds.items()) if rnd % 2 == 0 else list(reversed(builds.items()))
        for case, run in cases.items():
            for tag, mod in order:
                native._MODULE = mod
                times[case][tag].append(run())
    native._MODULE = this
    base_tag, this_tag = builds
    print(f"{args.rounds} rounds, CPU µs per gradient step (DQN, DDQN: {args.block} updates per build per round)\n")
    print(f"| case | {base_tag}: median (p10) | this checkout: median (p10) | base / this |")
    print("|---|---:|---:|---:|")
    for case, per_build in times.items():
        cells = []
        for tag in builds:
            v = sorted(per_build[tag])
            cells.append(f"{statistics.median(v):,.0f} ({v[len(v) // 10]:,.0f})")
        ratio = statistics.median(per_build[base_tag]) / statistics.median(per_build[this_tag])
        print(f"| {case} | {cells[0]} | {cells[1]} | {ratio:.3f} |")


if __name__ == "__main__":
    main()
