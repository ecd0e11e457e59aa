"""Learners in worker processes, so that updates that fall due together run on separate cores.

A :class:`RemoteLearner` is a stand-in with the Learner calls the rollout loop makes; the learner itself lives in
a worker process, built there from the same arguments (and so with the same seed and the same randomness) as an
in-process learner. Commands to one worker run in the order sent: ``record`` and ``maybe_update`` are sent
without waiting, so a worker updates while the loop goes on with other learners; the next call that needs an
answer (``act``) waits for it. Results are identical to in-process learners (``tests/test_remote_learners.py``).

An update's diagnostics (``UpdateRecord``) stay in the worker until ``take_update_records`` asks for them: the
training loop does so every few thousand env steps and before each checkpoint, not per update, so updates stay
pipelined; the records are those an in-process learner makes (``tests/test_updates.py``).
"""

from __future__ import annotations

import multiprocessing as mp
import signal
import traceback
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import numpy as np

from rpt_cli.errors import RptError


def _worker(conn: Connection, torch_threads: int, fast_path: str) -> None:
    import torch

    from rpt_cli.learners.backend import proof
    from rpt_cli.learners.base import Learner
    from rpt_cli.learners.hparams import make_learner

    proof.set_mode(fast_path)
    # Ctrl-C and a scheduler's SIGTERM go to the whole process group; the training process handles them (it
    # checkpoints through these workers, then closes the pool). A worker whose parent is gone exits on EOF.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    torch.set_num_threads(torch_threads)
    learners: dict[int, Any] = {}
    failure: str | None = None
    while True:
        try:
            op, key, args, kwargs = conn.recv()
        except (EOFError, OSError):
            return  # the training process is gone (finished, interrupted or killed): nothing left to do
        if op == "close":
            conn.send(("ok", None))
            return
        try:
            if failure is not None:
                raise RptError(failure)
            if op == "make":
                learners[key] = make_learner(*args, **kwargs)
                value = None
            elif op == "load":
                learners[key] = Learner.load(*args, **kwargs)
                value = None
            elif op == "attr":
                value = getattr(learners[key], args[0])
            else:
                value = getattr(learners[key], op)(*args, **kwargs)
            if op in ("record", "maybe_update"):
                continue  # sent without waiting for an answer
            conn.send(("ok", value))
        except Exception as exc:
            message = str(exc) if isinstance(exc, RptError) else f"{type(exc).__name__}: {exc}"
            if op in ("record", "maybe_update"):
                # Nobody waits for these: report the failure at the next call that does.
                failure = f"learner process: {message}\n{traceback.format_exc()}" if failure is None else failure
                continue
            conn.send(("err", message))


def refuse_replaced(algo: str) -> None:
    """Refuse, in one line, a learner of ``algo`` in a worker process when a function or constant of its update was
    replaced at run time in this process: the worker imports rpt's files afresh and would train without it."""
    from rpt_cli.learners.backend import proof
    from rpt_cli.learners.base import learner_type

    if algo not in ("ppo", "dqn", "ddqn"):
        return
    cls = learner_type(algo)
    replaced = proof.replaced_at_run_time(cls.__new__(cls), "ppo" if algo == "ppo" else "dqn")
    if replaced:
        raise RptError(
            f"{', '.join(replaced)} replaced at run time would not reach the learner processes, which import rpt's "
            "files afresh: edit the file instead, or train in one process (--learner-processes 0)"
        )


class LearnerPool:
    """Worker processes hosting learners, assigned round-robin."""

    def __init__(self, processes: int, torch_threads: int = 1, fast_path: str | None = None) -> None:
        from rpt_cli.learners.backend import proof

        fast_path = fast_path or proof.mode()
        ctx = mp.get_context("spawn")
        self._conns: list[Connection] = []
        self._procs = []
        for _ in range(processes):
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_worker, args=(child, torch_threads, fast_path), daemon=True)
            proc.start()
            child.close()
            self._conns.append(parent)
            self._procs.append(proc)
        self._next = 0
        self._keys = 0

    def _assign(self) -> tuple[Connection, int]:
        conn = self._conns[self._next % len(self._conns)]
        self._next += 1
        self._keys += 1
        return conn, self._keys

    def make(self, *args: Any, **kwargs: Any) -> RemoteLearner:
        refuse_replaced(str(args[0]) if args else str(kwargs.get("algo")))
        conn, key = self._assign()
        learner = RemoteLearner(conn, key)
        learner._call("make", *args, **kwargs)
        learner._fetch_static()
        return learner

    def load(self, path: str | Path, device: str = "cpu") -> RemoteLearner:
        conn, key = self._assign()
        learner = RemoteLearner(conn, key)
        learner._call("load", str(path), device=device)
        learner._fetch_static()
        refuse_replaced(learner.algo)
        return learner

    def close(self) -> None:
        for conn, proc in zip(self._conns, self._procs, strict=True):
            try:
                conn.send(("close", 0, (), {}))
                conn.recv()
            except (OSError, EOFError):
                pass
            proc.join(timeout=10)
            if proc.is_alive():
                proc.kill()
        self._conns, self._procs = [], []

    def __enter__(self) -> LearnerPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class RemoteLearner:
    """The loop's view of a learner that lives in a worker process."""

    def __init__(self, conn: Connection, key: int) -> None:
        self._conn = conn
        self._key = key
        self._k = 0
        self.agent_steps = 0

    def _send(self, op: str, *args: Any, **kwargs: Any) -> None:
        self._conn.send((op, self._key, args, kwargs))

    def _call(self, op: str, *args: Any, **kwargs: Any) -> Any:
        self._send(op, *args, **kwargs)
        try:
            status, value = self._conn.recv()
        except EOFError:
            raise RptError("a learner process died (out of memory?); rerun with --learner-processes 0") from None
        if status == "err":
            raise RptError(value)
        return value

    def _fetch_static(self) -> None:
        self.algo = self._call("attr", "algo")
        self.observation_space = self._call("attr", "observation_space")
        self.action_space = self._call("attr", "action_space")
        self.agent_steps = int(self._call("attr", "agent_steps"))

    @property
    def n_updates(self) -> int:
        return int(self._call("attr", "n_updates"))

    @property
    def horizon_stats(self) -> dict[str, Any] | None:
        """The on-policy learner's achieved rollout horizon (None for other algorithms)."""
        return self._call("attr", "horizon_stats") if self.algo in ("ppo", "a2c") else None

    def act(self, obs_rows: np.ndarray, stream_ids: np.ndarray) -> np.ndarray:
        actions = self._call("act", np.ascontiguousarray(obs_rows), np.ascontiguousarray(stream_ids))
        self._k = len(obs_rows)
        return np.asarray(actions)

    def record(self, rewards: Any, next_obs: Any, terminated: Any, truncated: Any) -> None:
        self._send("record", rewards, next_obs, terminated, truncated)
        self.agent_steps += self._k

    def maybe_update(self, env_steps: int | None = None) -> None:
        self._send("maybe_update", env_steps)

    def enable_diagnostics(self, on: bool = True) -> None:
        self._call("enable_diagnostics", on)

    def take_update_records(self) -> list[Any]:
        """The worker's records since the last call (waits for the updates sent before it)."""
        return list(self._call("take_update_records"))

    def predict(self, obs: Any, deterministic: bool = True) -> np.ndarray:
        return np.asarray(self._call("predict", obs, deterministic=deterministic))

    def seed_eval(self, seed: int) -> None:
        self._call("seed_eval", seed)

    def save(self, path: str | Path) -> Path:
        return Path(self._call("save", str(path)))
