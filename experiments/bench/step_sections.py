"""Where a gradient step's time goes: CPU time per part of a DQN gradient step and of a PPO minibatch.

Usage: python experiments/bench/step_sections.py [--reps N]

The learners are those of ``bench_train.py`` (a drone's spaces, the paper's configs, one torch thread; the DQN
member after 4 own transitions per ``maybe_update``, its replay holding 10,000). Each part is called ``--reps``
times on fixed tensors and timed by ``time.process_time`` (this process's CPU time, so another job on the other
core does not count as ours, though it still slows the shared caches). Parts:

* DQN: the whole ``maybe_update`` per gradient step, with the update in C++ (``native``, the default), and of
  that the CPU time outside its C++ ``dqn_update`` call (the update's Python work: the whole less the call, less
  a separately timed act and record), and that work timed by itself with the call answered from a saved result
  (``maybe_update`` alone, after each act and record); the whole on the Python
  path, and its parts: one step's fit (``_dense_fit``: forward, loss, backward, clip,
  Adam); the online net's forward, and forward + backward; the fused Adam step; the target net's forward over
  one update's 4 minibatches; drawing them from the replay (numpy's gathers, and the C++ update's); the NaN/inf
  weight check (with its list of weights made, and on the chains' list, as the update calls it).
* PPO: the whole update per minibatch; one dense minibatch (``_dense_ppo_minibatch``) in C++ and in Python; the
  actor's and critic's forward, and forward + backward; the fused Adam step.

The share column is each part over the whole step; parts nest (a fit holds a forward), so shares do not add up.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_train


def cpu_us(fn: Callable[[], object], reps: int) -> float:
    for _ in range(max(5, reps // 50)):
        fn()
    start = time.process_time()
    for _ in range(reps):
        fn()
    return (time.process_time() - start) / reps * 1e6


def dqn_sections(reps: int) -> list[tuple[str, float]]:
    from rpt_cli.learners import DQNConfig, densegrad, native, offpolicy
    from rpt_cli.learners.base import all_finite, optimizer_step

    cfg = DQNConfig(learning_starts=10_000, random_steps=0)
    learner, feed = bench_train.filled_dqn_learner(cfg)
    _, act_space = bench_train._spaces()
    policy = learner._policy
    chains = offpolicy._q_chains(policy)
    assert chains is not None
    block = offpolicy.sample_block(learner._buffer, 4, cfg.batch_size)
    assert block is not None
    obs, actions = block.observations[: cfg.batch_size], block.actions[: cfg.batch_size]
    target = torch.randn(cfg.batch_size, 1)
    grad_out = torch.randn(cfg.batch_size, act_space.n)

    def update() -> None:
        feed()
        learner.maybe_update()

    def python_update() -> None:
        ext, native._MODULE = native._MODULE, None
        try:
            update()
        finally:
            native._MODULE = ext

    def fit() -> None:
        with torch.no_grad():
            offpolicy._dense_fit(policy, chains, obs, actions, target, loss=cfg.loss, max_grad_norm=cfg.max_grad_norm,
                                 diagnostics=None, measure_norm=False)  # fmt: skip

    def forward() -> None:
        with torch.no_grad():
            densegrad.forward(chains.online, obs)

    def forward_backward() -> None:
        with torch.no_grad():
            out, inputs = densegrad.forward(chains.online, obs)
            densegrad.backward(chains.online, inputs, out, grad_out)

    def target_forward() -> None:
        with torch.no_grad():
            densegrad.output(chains.target, block.next_observations)

    steps_per_update = 4 * cfg.gradient_steps // cfg.update_interval

    def sample() -> None:
        offpolicy.sample_block(learner._buffer, 4, cfg.batch_size, learner._rng.own_numpy())

    buffer = learner._buffer

    def sample_cpp() -> None:
        # The C++ update's draw (OffPolicyLearner._native_update): numpy's rows, gathered in C++.
        rows = learner._rng.own_numpy().randint(0, buffer.buffer_size, size=4 * cfg.batch_size)
        ext = native.module()
        assert ext is not None
        ext.replay_rows(*offpolicy.replay_tensors(buffer), torch.from_numpy(rows), cfg.gamma)

    feed_us = cpu_us(feed, reps // 4)

    def per_step(fn: Callable[[], None]) -> float:
        return (cpu_us(fn, reps // 4) - feed_us) / steps_per_update

    @contextlib.contextmanager
    def dqn_update_replaced(wrap: Callable[[Callable[..., object]], Callable[..., object]]) -> Iterator[None]:
        """The C++ module, while the body runs, with its ``dqn_update`` replaced by ``wrap(dqn_update)``."""
        ext = native.module()
        assert ext is not None
        replacement = wrap(ext.dqn_update)

        class Replaced:
            def __getattr__(self, name: str) -> object:
                return replacement if name == "dqn_update" else getattr(ext, name)

        native._MODULE = Replaced()
        try:
            yield
        finally:
            native._MODULE = ext

    calls = reps // 4

    def outside_the_call() -> float:
        """Per gradient step, ``maybe_update``'s CPU time less that inside its C++ ``dqn_update`` call, less a
        separately timed act and record: the update's Python work (the replay draw, the weight check, the
        bookkeeping), plus what the act and record cost more after a real update."""
        if native.module() is None:
            return float("nan")
        inside = [0.0]

        def timing(fn: Callable[..., object]) -> Callable[..., object]:
            def timed(*args: object) -> object:
                start = time.process_time()
                try:
                    return fn(*args)
                finally:
                    inside[0] += time.process_time() - start

            return timed

        with dqn_update_replaced(timing):
            for _ in range(max(5, calls // 50)):
                update()
            inside[0] = 0.0
            start = time.process_time()
            for _ in range(calls):
                update()
            whole = time.process_time() - start
        return ((whole - inside[0]) / calls * 1e6 - feed_us) / steps_per_update

    def python_in_the_loop() -> float:
        """Per gradient step, ``maybe_update`` alone (not the act and record before it) with the C++
        ``dqn_update`` call answered from a saved result: the update's Python work as it runs in the loop, after
        the act and record calls have evicted its code and data. The weights are cold for the NaN/inf pass here,
        where the real update has just written them, so this overstates that pass a little."""
        if native.module() is None:
            return float("nan")
        saved: list[object] = []

        def saving(fn: Callable[..., object]) -> Callable[..., object]:
            def answer(*args: object) -> object:
                if not saved:
                    saved.append(fn(*args))
                return saved[0]

            return answer

        with dqn_update_replaced(saving):
            spent = bench_train.update_cpu_seconds(learner, feed, calls, warmup=max(5, calls // 50))
        return spent / calls * 1e6 / steps_per_update

    return [
        ("maybe_update, per gradient step (the update in C++)", per_step(update)),
        ("of which outside the C++ update call (Python: replay draw, weight check, bookkeeping)", outside_the_call()),
        ("the same Python work timed by itself in the loop (the C++ call answered from a saved result)",
         python_in_the_loop()),
        ("maybe_update, per gradient step, Python path", per_step(python_update)),
        ("Python path's parts: one step's fit (forward, loss, backward, clip, Adam)", cpu_us(fit, reps)),
        ("online forward", cpu_us(forward, reps)),
        ("online forward + backward", cpu_us(forward_backward, reps)),
        ("fused Adam step", cpu_us(lambda: optimizer_step(policy.optimizer), reps)),
        ("target forward, 4 minibatches, per step", cpu_us(target_forward, reps) / 4),
        ("replay rows of 4 minibatches, per step", cpu_us(sample, reps) / 4),
        ("the same rows gathered in C++ (the C++ update's), per step",
         cpu_us(sample_cpp, reps) / 4 if hasattr(native.module(), "replay_rows") else float("nan")),
        ("weight check, per step", cpu_us(lambda: learner._check_finite({"loss": 0.0}), reps) / 4),
        ("its pass on the chains' listed weights (as the update calls it), per step",
         cpu_us(lambda: all_finite(chains.params), reps) / 4),
    ]  # fmt: skip


def ppo_sections(reps: int) -> list[tuple[str, float]]:
    from rpt_cli.learners import PPOConfig, densegrad, native, onpolicy
    from rpt_cli.learners.base import fused_adam_state, optimizer_step

    obs_space, act_space = bench_train._spaces()
    cfg = PPOConfig()
    learner, rollout = bench_train.ppo_learner_with_rollout(cfg)
    rng = np.random.default_rng(0)
    dim = obs_space.shape[0]

    per_minibatch: list[float] = []
    for _ in range(max(3, reps // 200)):
        rollout()
        start = time.process_time()
        stats = learner.maybe_update()
        assert stats is not None
        per_minibatch.append((time.process_time() - start) / stats["n_gradient_steps"] * 1e6)
    policy = learner._policy
    chains = onpolicy._actor_critic_chains(policy)
    assert chains is not None
    n = cfg.batch_size
    obs = torch.as_tensor(rng.normal(size=(n, dim)).astype(np.float32))
    actions = torch.as_tensor(rng.integers(act_space.n, size=n))
    old_log_prob = torch.full((n,), -float(np.log(act_space.n)))
    advantages, returns = torch.randn(n), torch.randn(n)
    grad_raw, grad_value = torch.randn(n, act_space.n), torch.randn(n, 1)

    def minibatch() -> None:
        with torch.no_grad():
            onpolicy._dense_ppo_minibatch(policy, chains, cfg, obs, actions, old_log_prob, advantages, returns)

    ext = native.module()
    one_order = [torch.arange(n)]

    def cpp_minibatch() -> None:
        # One epoch of one minibatch: the C++ update's work per minibatch.
        adam = fused_adam_state(policy.optimizer)
        assert ext is not None and adam is not None
        onpolicy.cpp_epochs(ext, chains, cfg, adam, [obs, actions, old_log_prob, advantages, returns], one_order, True)

    def forward() -> None:
        with torch.no_grad():
            densegrad.forward(chains.actor, obs)
            densegrad.forward(chains.critic, obs)

    def forward_backward() -> None:
        with torch.no_grad():
            raw, actor_inputs = densegrad.forward(chains.actor, obs)
            value, critic_inputs = densegrad.forward(chains.critic, obs)
            densegrad.backward(chains.actor, actor_inputs, raw, grad_raw)
            densegrad.backward(chains.critic, critic_inputs, value, grad_value)

    return [
        ("update, per minibatch (median)", float(np.median(per_minibatch))),
        ("one dense minibatch in C++ (forward, loss, backward, clip, Adam)", cpu_us(cpp_minibatch, reps)),
        ("one dense minibatch in Python", cpu_us(minibatch, reps)),
        ("actor + critic forward", cpu_us(forward, reps)),
        ("actor + critic forward + backward", cpu_us(forward_backward, reps)),
        ("fused Adam step", cpu_us(lambda: optimizer_step(policy.optimizer), reps)),
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--reps", type=int, default=1000, help="calls per part (default 1000)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(f"{bench_train.cpu_line()}; one thread, CPU time per call, {args.reps} calls per part")
    for title, rows in (("DQN gradient step", dqn_sections(args.reps)), ("PPO minibatch", ppo_sections(args.reps))):
        whole = rows[0][1]
        print(f"\n| {title}: part | µs | share |\n|---|---:|---:|")
        for name, us in rows:
            print(f"| {name} | {us:,.0f} | {us / whole:.0%} |")


if __name__ == "__main__":
    main()
