"""Training cost: µs per gradient step and env steps/s, each against a baseline measured in the same run.

Usage: python experiments/bench/bench_train.py [--steps N] [--num-envs E] [--baseline REV] [--cases ippo,rpt]
       [--diagnostics on|off|both] [--repeats R] [--dqn-rows K]   (or: make bench-train BENCH_ARGS="...")

Gradient steps (in this process, variants interleaved round by round, median of the rounds):
* PPO minibatch: one paper-config PPO update of 512 transitions (3 epochs x 8 minibatches of 64) on a drone's
  spaces, divided by its 24 minibatches; GAE and the minibatch orders included.
* DQN / DDQN gradient step: ``maybe_update`` after 4 own transitions (4 copies, as at horizon 128; ``--dqn-rows``
  sets another count, 64 for a run on 64 copies), divided by its gradient steps; the replay holds 10,000
  transitions.
* Variants: SB3's own ``PPO.train()`` (``fast_update`` off; PPO only); rpt's update through autograd (the code
  of ``rpt_cli/learners/ppo.py`` and ``dqn.py``, the path an edited update takes); the C++ steps (rpt's default
  where they prove themselves, ``backend/proof.py``); the default with the learner's diagnostics on (updates.csv),
  what they cost per step.
* ``--only proof``: what the proof costs a learner, once per process: the update at which the C++ steps prove
  themselves (run both ways from one state and compared), beside the C++ update after it and an autograd update.
Env steps/s (each case in its own process, as below), for this checkout and for the ``--baseline`` revision run
from a temporary git worktree with the same interpreter:

* naive: the loop a user would write with plain SB3 — one env copy through the PettingZoo facade, one SB3 PPO
  per agent, a single-sample ``policy(obs)`` per agent per step, ``rollout_buffer.add`` and, every 512 steps,
  ``compute_returns_and_advantage`` + ``train()``. Same hyperparameters, one torch thread.
* rpt: ``rpt train`` 's core (``rpt_cli.train.run``) on the batched core with E copies.
Each case runs in its own process so that its peak RSS is its own; env steps/s is the training loop's own rate
(process start-up, learner construction and learner-process start-up are excluded).

``--diagnostics both`` runs every rpt case with ``[train] diagnostics`` on (updates.csv, the default) and off,
alternating, ``--repeats`` times each, and prints the medians and their ratio: what the diagnostics cost. The
baseline revision's cases run as that revision does (it has no diagnostics).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, cast

import numpy as np

#: The revision before the gradient-step changes (fused Adam, direct kernel call, batched replay sampling).
BASELINE_REV = "4d5f75e"
ROOT = Path(__file__).resolve().parents[2]


# ------------------------------------------------------------------------------------------- gradient steps


def cpu_model() -> str:
    """The CPU's model name as the kernel reports it (``/proc/cpuinfo``), else ``platform.processor()``."""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown CPU"


def cpu_line() -> str:
    """What the figures' machine is, for comparing them with another's: the CPU, the vector instructions torch
    uses there, and one 64 x 256 x 256 float32 product on one thread (the size of a [256, 256] layer at batch 64;
    median of 200 after a warm-up), which bounds every gradient step of the paper's networks: the probe that
    ``rpt train`` rescales its time estimate by (rpt_cli.store.probe_seconds)."""
    import torch

    from rpt_cli.store import probe_seconds

    torch.set_num_threads(1)
    product = f"a 64x256x256 product {probe_seconds() * 1e6:.0f} µs"
    return f"CPU {cpu_model()}, torch {torch.__version__} ({torch.backends.cpu.get_cpu_capability()}): {product}"


def _spaces() -> tuple[Any, Any]:
    from envs.hemac import parallel_env

    env = parallel_env("simple_fleet_2q2o")
    return env.observation_space("drone_0"), env.action_space("drone_0")


def _ppo_variant(cpp: bool, diagnostics: bool = False, sb3: bool = False) -> Callable[[], float]:
    """A timer of one PPO update (per minibatch): rpt's update with the C++ steps (``cpp``), or through autograd
    (the path an edited update takes), or ``sb3``: SB3's own ``PPO.train()`` (``fast_update`` off)."""
    import dataclasses

    from rpt_cli.learners import PPOConfig, make_learner
    from rpt_cli.learners.backend import native

    obs_space, act_space = _spaces()
    cfg = dataclasses.replace(PPOConfig(), fast_update=not sb3)
    learner = make_learner("ppo", obs_space, act_space, seed=0, config=cfg)
    learner.enable_diagnostics(diagnostics)
    rng = np.random.default_rng(0)
    ids = np.arange(4)
    dim = obs_space.shape[0]

    def once() -> float:
        for _ in range(128):
            obs = rng.normal(size=(4, dim)).astype(np.float32)
            learner.act(obs, ids)
            learner.record(rng.normal(size=4), obs, np.zeros(4, bool), np.zeros(4, bool))
        ext = native._MODULE
        if not cpp:
            native._MODULE = None
        try:
            t0 = time.perf_counter()
            stats = learner.maybe_update()
            seconds = time.perf_counter() - t0
        finally:
            native._MODULE = ext
        assert stats is not None
        learner.take_update_records()
        # SB3's PPO.train() does not report its step count: n_epochs passes over the 512 rows.
        steps = stats.get("n_gradient_steps", cfg.n_epochs * -(-512 // cfg.batch_size))
        return seconds / steps

    return once


def filled_dqn_learner(cfg: Any, rows: int = 4) -> tuple[Any, Callable[[], None]]:
    """A DQN-family learner (``cfg.double`` picks DDQN) on a drone's spaces with 10,000 own transitions in its
    replay, ``rows`` per act/record as from that many copies, and the function that adds ``rows`` more."""
    from rpt_cli.learners import make_learner

    obs_space, act_space = _spaces()
    learner = make_learner("ddqn" if cfg.double else "dqn", obs_space, act_space, seed=0, config=cfg)
    rng = np.random.default_rng(0)
    ids = np.arange(rows)
    dim = obs_space.shape[0]

    def feed() -> None:
        obs = rng.normal(size=(rows, dim)).astype(np.float32)
        learner.act(obs, ids)
        learner.record(rng.normal(size=rows), obs, rng.random(rows) < 0.01, np.zeros(rows, bool))

    for _ in range(-(-10_000 // rows)):
        feed()
        learner.maybe_update()
    return learner, feed


def update_cpu_seconds(learner: Any, feed: Callable[[], None], calls: int, warmup: int) -> float:
    """This process's CPU time in ``calls`` calls of ``learner.maybe_update`` alone, each after a ``feed()`` (an
    act and record, not timed), after ``warmup`` such updates untimed."""
    for _ in range(warmup):
        feed()
        learner.maybe_update()
    spent = 0.0
    for _ in range(calls):
        feed()
        start = time.process_time()
        learner.maybe_update()
        spent += time.process_time() - start
    return spent


def ppo_learner_with_rollout(cfg: Any = None) -> tuple[Any, Callable[[], None]]:
    """A PPO learner (the paper's config unless ``cfg``) on a drone's spaces, and the function that plays it one
    rollout: 128 steps on 4 streams (512 transitions, so its next ``maybe_update`` updates)."""
    from rpt_cli.learners import PPOConfig, make_learner

    obs_space, act_space = _spaces()
    learner = make_learner("ppo", obs_space, act_space, seed=0, config=cfg if cfg is not None else PPOConfig())
    rng = np.random.default_rng(0)
    ids, dim = np.arange(4), obs_space.shape[0]

    def rollout() -> None:
        for _ in range(128):
            obs = rng.normal(size=(4, dim)).astype(np.float32)
            learner.act(obs, ids)
            learner.record(rng.normal(size=4), obs, np.zeros(4, bool), np.zeros(4, bool))

    return learner, rollout


def _dqn_variant(double: bool, cpp: bool, diagnostics: bool = False, rows: int = 4) -> Callable[[], float]:
    """A timer of one ``maybe_update`` after ``rows`` own transitions (per gradient step): the C++ steps (``cpp``)
    or autograd's steps one by one (the path an edited update takes)."""
    from rpt_cli.learners import DQNConfig
    from rpt_cli.learners.backend import native

    cfg = DQNConfig(double=double, learning_starts=10_000, random_steps=0)
    learner, feed = filled_dqn_learner(cfg, rows)
    learner.enable_diagnostics(diagnostics)

    def once() -> float:
        total, steps = 0.0, 0
        for _ in range(max(2, 100 // rows)):
            feed()
            ext = native._MODULE
            if not cpp:
                native._MODULE = None
            try:
                t0 = time.perf_counter()
                stats = learner.maybe_update()
                total += time.perf_counter() - t0
            finally:
                native._MODULE = ext
            assert stats is not None
            steps += int(stats["n_gradient_steps"])
        learner.take_update_records()
        return total / steps

    return once


def gradient_steps(rounds: int, dqn_rows: int = 4) -> list[tuple[str, str, float]]:
    """(kind, variant, µs per step), medians over ``rounds`` interleaved rounds; the DQN timers' updates come after
    ``dqn_rows`` own transitions (as from that many copies)."""
    import torch

    torch.set_num_threads(1)
    variants: dict[tuple[str, str], Callable[[], float]] = {}
    variants["PPO minibatch", "SB3's PPO.train() (fast_update off)"] = _ppo_variant(False, sb3=True)
    variants["PPO minibatch", "autograd (an edited update)"] = _ppo_variant(False)
    variants["PPO minibatch", "C++ steps (rpt default)"] = _ppo_variant(True)
    variants["PPO minibatch", "+ diagnostics (updates.csv)"] = _ppo_variant(True, diagnostics=True)
    per = "" if dqn_rows == 4 else f" ({dqn_rows} own transitions per update)"
    for kind, double in ((f"DQN gradient step{per}", False), (f"DDQN gradient step{per}", True)):
        variants[kind, "autograd (an edited update)"] = _dqn_variant(double, False, rows=dqn_rows)
        variants[kind, "C++ steps (rpt default)"] = _dqn_variant(double, True, rows=dqn_rows)
        variants[kind, "+ diagnostics (updates.csv)"] = _dqn_variant(double, True, True, dqn_rows)
    times: dict[tuple[str, str], list[float]] = {key: [] for key in variants}
    for timer in variants.values():
        timer()  # warm-up: first Adam step, allocator
    for _ in range(rounds):
        for key, timer in variants.items():
            times[key].append(timer())
    return [(kind, name, float(np.median(t)) * 1e6) for (kind, name), t in times.items()]


def proof_cost(rounds: int) -> list[tuple[str, str, float]]:
    """Per learner (PPO, DQN, DDQN on a drone's spaces, the paper's configs): ms of the update at which the C++
    steps prove themselves, of the C++ update after it, and of an autograd update (``--fast-path off``); medians
    over ``rounds`` fresh learners, one torch thread."""
    import torch

    from rpt_cli.learners import DQNConfig, PPOConfig
    from rpt_cli.learners.backend import proof

    torch.set_num_threads(1)
    out: list[tuple[str, str, float]] = []
    for name in ("PPO", "DQN", "DDQN"):
        times: dict[str, list[float]] = {"proving (C++ and autograd, compared)": [], "C++ after": [], "autograd": []}
        for _ in range(rounds):
            for mode in ("auto", "off"):
                proof.set_mode(mode)
                if name == "PPO":
                    learner, rollout = ppo_learner_with_rollout(PPOConfig())
                    feed = rollout
                else:
                    cfg = DQNConfig(double=name == "DDQN", learning_starts=10_000, random_steps=0)
                    learner, feed = filled_dqn_learner(cfg)
                spent = []
                for _ in range(3):  # the first makes the optimiser's state; the second proves; the third runs
                    feed()
                    t0 = time.perf_counter()
                    learner.maybe_update()
                    spent.append((time.perf_counter() - t0) * 1e3)
                if mode == "auto":
                    assert learner._fast_path.proven, name
                    times["proving (C++ and autograd, compared)"].append(spent[1])
                    times["C++ after"].append(spent[2])
                else:
                    times["autograd"].append(spent[2])
        proof.set_mode("auto")
        out += [(name, what, float(np.median(t))) for what, t in times.items()]
    return out


# ------------------------------------------------------------------------------------------- env steps/s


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


def rpt_run(method: str, steps: int, num_envs: int, processes: int = 0, diagnostics: bool | None = None) -> float:
    from rpt_cli.config import load_train_config
    from rpt_cli.train import run

    with tempfile.TemporaryDirectory() as tmp:
        overrides: dict[str, Any] = {
            "method": method,
            "timesteps": steps,
            "num_envs": num_envs,
            "out": Path(tmp) / "run",
            "learner_processes": processes,
        }
        if diagnostics is not None:  # None: a revision from before [train] diagnostics
            overrides["diagnostics"] = diagnostics
        result = run(load_train_config(None, overrides), progress=False)
        return result.env_steps / result.seconds


def _cpu_seconds() -> float:
    """CPU time of this process and of its finished children (learner processes are joined when a run ends)."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def child(case: str, steps: int, num_envs: int, diagnostics: bool | None) -> None:
    cpu = _cpu_seconds()
    if case == "naive-ippo":
        rate = naive_ippo(steps)
        env_steps = steps
    else:
        # rpt counts --timesteps per trained policy: RPT runs pool-size (3) x that many env steps.
        method, _, procs = case.partition("@")
        per_policy = steps // 3 if method == "rpt" else steps
        rate = rpt_run(method, per_policy, num_envs, int(procs or 0), diagnostics)
        env_steps = per_policy * (3 if method == "rpt" else 1)
    # Env steps per CPU second (the run's set-up and final save included): a rate that other jobs on the machine
    # disturb far less than the wall-clock one, which waits while they hold the cores.
    per_cpu_s = env_steps / (_cpu_seconds() - cpu)
    # Peak RSS of this process; with learner processes, plus (number of workers x the largest worker's peak),
    # an upper bound of their sum.
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    if "@" in case:
        rss_mb += resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024 * int(case.partition("@")[2])
    print(json.dumps({"case": case, "env_steps_per_s": rate, "env_steps_per_cpu_s": per_cpu_s, "peak_rss_mb": rss_mb}))


@contextlib.contextmanager
def baseline_checkout(rev: str) -> Iterator[Path | None]:
    """A temporary detached worktree of ``rev`` (None, with a note, when git cannot make one)."""
    tmp = Path(tempfile.mkdtemp(prefix="rpt-bench-base-"))
    tree = tmp / "tree"
    made = subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), rev],
                          capture_output=True, text=True, check=False)  # fmt: skip
    if made.returncode != 0:
        print(f"# no baseline: git worktree add {rev} failed: {made.stderr.strip()}", file=sys.stderr)
        yield None
        return
    try:
        yield tree
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], check=False)
        subprocess.run(["rm", "-rf", str(tmp)], check=False)


def run_case(
    case: str, steps: int, args: argparse.Namespace, tree: Path | None = None, diagnostics: bool = True
) -> dict[str, Any]:
    """One case in a child process, from this checkout (with ``[train] diagnostics`` as given) or from the worktree
    ``tree`` (as that revision trains)."""
    root = tree or ROOT
    cmd = [sys.executable, str(root / "experiments/bench/bench_train.py"), "--case", case, "--steps", str(steps)]
    cmd += ["--naive-steps", str(args.naive_steps), "--num-envs", str(args.num_envs)]
    if tree is None:
        cmd += ["--diagnostics", "on" if diagnostics else "off"]
    env = {**os.environ, "PYTHONPATH": str(root)}
    out = subprocess.run(cmd, capture_output=True, text=True, check=True, env=env, cwd=root)
    return cast(dict[str, Any], json.loads(out.stdout.strip().splitlines()[-1]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=60_000, help="env steps of the rpt ippo cases")
    ap.add_argument(
        "--rpt-steps", type=int, default=90_000, help="env steps of the rpt cases (DQN members learn from ~48k on)"
    )
    ap.add_argument("--ddqn-steps", type=int, default=40_000, help="env steps of the ddqn cases (updates from 16,000)")
    ap.add_argument("--naive-steps", type=int, default=6_000, help="env steps of the naive baseline")
    ap.add_argument("--num-envs", type=int, default=64)
    ap.add_argument("--rounds", type=int, default=7, help="interleaved rounds of the gradient-step timings")
    ap.add_argument(
        "--dqn-rows", type=int, default=4, help="own transitions per DQN update in the gradient-step timings"
    )
    ap.add_argument("--baseline", default=BASELINE_REV, help="revision to compare env steps/s against ('' skips)")
    ap.add_argument("--only", choices=("gradient-steps", "env-steps", "proof"), help="run one part")
    ap.add_argument("--cases", default=",".join(CASES), help=f"env-steps cases, comma-separated ({','.join(CASES)})")
    ap.add_argument(
        "--diagnostics",
        choices=("on", "off", "both"),
        default="on",
        help="[train] diagnostics of the rpt cases; both: each case with it on and off, and the ratio",
    )
    ap.add_argument("--repeats", type=int, default=1, help="runs of each case (and setting), alternating; medians")
    ap.add_argument("--case", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.case:
        steps = args.naive_steps if args.case == "naive-ippo" else args.steps
        child(args.case, steps, args.num_envs, {"on": True, "off": False}.get(args.diagnostics))
        return
    cases = [c for c in args.cases.split(",") if c]
    unknown = sorted(set(cases) - set(CASES))
    if unknown:
        ap.error(f"unknown case(s) {', '.join(unknown)}; choose from {', '.join(CASES)}")
    print(f"# {cpu_line()}")
    print(
        f"# make bench-train on {platform.machine()}, {os.cpu_count()} cores, torch threads 1, --steps {args.steps}, "
        f"--rpt-steps {args.rpt_steps}, --ddqn-steps {args.ddqn_steps}, --num-envs {args.num_envs}, "
        f"--rounds {args.rounds}, --dqn-rows {args.dqn_rows}, baseline {args.baseline or 'none'}, "
        f"--cases {','.join(cases)}, "
        f"--diagnostics {args.diagnostics}, --repeats {args.repeats}"
    )
    if args.only == "proof":
        print("\n| learner | update | ms |\n|---|---|---:|")
        for name, what, ms in proof_cost(args.rounds):
            print(f"| {name} | {what} | {ms:,.1f} |", flush=True)
        return
    if args.only != "env-steps":
        print("\n| gradient step | variant | µs | vs before |\n|---|---|---:|---:|")
        before: dict[str, float] = {}
        for kind, name, us in gradient_steps(args.rounds, args.dqn_rows):
            before.setdefault(kind, us)
            print(f"| {kind} | {name} | {us:,.0f} | {before[kind] / us:.2f}x |", flush=True)
    if args.only == "gradient-steps":
        return

    def steps_for(case: str) -> int:
        return {"ddqn": args.ddqn_steps, "rpt": args.rpt_steps}.get(case.partition("@")[0], args.steps)

    settings = {"on": [True], "off": [False], "both": [True, False]}[args.diagnostics]
    # A short run first compiles the env kernels into the checkout's numba cache, outside any timed case.
    run_case("ippo", 256, args)
    runs: dict[tuple[str, bool], list[dict[str, Any]]] = {}
    for repeat in range(args.repeats):
        for case in cases:
            # The naive loop has no diagnostics: it runs once per repeat. Odd repeats run the settings in the other
            # order (on, off, off, on, ...), so a drift in the machine's load does not favour either.
            order = settings[:1] if case == "naive-ippo" else settings[:: -1 if repeat % 2 else 1]
            for on in order:
                runs.setdefault((case, on), []).append(run_case(case, steps_for(case), args, diagnostics=on))

    def median(case: str, on: bool, key: str) -> float:
        return float(np.median([r[key] for r in runs[case, on]]))

    main_setting = settings[0]
    base_rows: dict[str, dict[str, Any]] = {}
    if args.baseline:
        with baseline_checkout(args.baseline) as tree:
            if tree is not None:
                run_case("ippo", 256, args, tree)  # a fresh worktree has an empty numba cache
                base_cases = [c for c in ("ippo", "rpt", "ddqn", "ddqn@2") if c in cases]
                base_rows = {c: run_case(c, steps_for(c), args, tree) for c in base_cases}
    naive = median("naive-ippo", settings[0], "env_steps_per_s") if "naive-ippo" in cases else None
    head = f"case (diagnostics {'on' if main_setting else 'off'}) | env steps/s | at {args.baseline or '-'}"
    print(f"\n| {head} | vs baseline | vs naive IPPO | peak RSS (MB) |\n|---|---:|---:|---:|---:|---:|")
    for case in cases:
        name = _case_name(case, steps_for(case), args.num_envs)
        rate = median(case, main_setting, "env_steps_per_s")
        rss = median(case, main_setting, "peak_rss_mb")
        base = base_rows.get(case, {}).get("env_steps_per_s")
        then = f"{base:,.0f} | {rate / base:.2f}x" if base else "- | -"
        vs_naive = f"{rate / naive:.2f}x" if naive else "-"
        print(f"| {name} | {rate:,.0f} | {then} | {vs_naive} | {rss:,.0f} |")
    if len(settings) == 2:
        for key, what in (("env_steps_per_s", "env steps/s"), ("env_steps_per_cpu_s", "env steps per CPU second")):
            print(f"\n| case: {what} | diagnostics on | off | on / off | median of the {args.repeats} pairs' on / off "
                  "| each pair, on / off |\n|---|---:|---:|---:|---:|---|")  # fmt: skip
            for case in cases:
                if case == "naive-ippo":
                    continue
                on, off = (median(case, s, key) for s in (True, False))
                pairs = list(zip(runs[case, True], runs[case, False], strict=True))
                ratio = float(np.median([a[key] / b[key] for a, b in pairs]))
                each = ", ".join(f"{a[key]:,.0f}/{b[key]:,.0f}" for a, b in pairs)
                name = _case_name(case, steps_for(case), args.num_envs)
                print(f"| {name} | {on:,.0f} | {off:,.0f} | {on / off:.3f} | {ratio:.3f} | {each} |")


#: The env-steps cases: the naive loop, then rpt train per method (``@2``: two learner processes).
CASES = ("naive-ippo", "ippo", "ippo@2", "rpt", "ddqn", "ddqn@2")


def _case_name(case: str, steps: int, num_envs: int) -> str:
    method, _, procs = case.partition("@")
    if method == "naive-ippo":
        return "naive IPPO (plain SB3, 1 copy via the facade)"
    extra = f", --learner-processes {procs}" if procs else ""
    return f"rpt train --method {method} ({num_envs} copies, {steps:,} env steps{extra})"


if __name__ == "__main__":
    main()
