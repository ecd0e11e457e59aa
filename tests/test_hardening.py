"""Runs that lose nothing: one writer per run folder, Ctrl-C and SIGTERM save a checkpoint and exit cleanly (and
the resumed run equals an uninterrupted one), NaN/inf from the env or in the weights stop training with the last
checkpoint intact, and a full disk is reported in one line."""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from rpt_cli.config import load_train_config
from rpt_cli.errors import RptError
from rpt_cli.learners import Learner
from rpt_cli.train import run

ROOT = Path(__file__).resolve().parent.parent
TRAIN = ["train", "--method", "ippo", "--timesteps", "16000", "--num-envs", "4", "--checkpoint-every", "1000",
         "--learner-processes", "0", "--no-progress"]  # fmt: skip


def rpt(*args: str, **kw: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rpt_cli.cli", *args], capture_output=True, text=True, timeout=300,
                          check=False, cwd=ROOT, **kw)  # type: ignore[call-overload]  # fmt: skip


def start(out: Path) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "rpt_cli.cli", *TRAIN, "--out", str(out)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip


def wait_for_episodes(out: Path, proc: subprocess.Popen[str], rows: int) -> None:
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        csv = out / "episodes.csv"
        if csv.is_file() and csv.read_text().count("\n") > rows:
            return
        time.sleep(0.05)
    raise AssertionError(f"the run did not reach {rows} episodes: {proc.poll()}")


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ref") / "run"
    r = rpt(*TRAIN, "--out", str(out))
    assert r.returncode == 0, r.stderr
    return out


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_signal_checkpoints_and_resume_is_exact(sig: int, request: pytest.FixtureRequest, tmp_path: Path) -> None:
    """Either signal checkpoints and exits 130 with a one-line message; the run resumes to the uninterrupted run's
    files and weights. Both signals set the same stop flag, so the (long) resume is compared after Ctrl-C only."""
    out = tmp_path / "run"
    proc = start(out)
    wait_for_episodes(out, proc, 30)
    # A second writer is refused while the first one runs, and touches nothing.
    before = (out / "config.toml").read_bytes()
    second = rpt(*TRAIN, "--out", str(out), "--force")
    assert second.returncode == 2 and "is in use by another rpt process" in second.stderr
    assert second.stderr.count("\n") == 1 and (out / "config.toml").read_bytes() == before
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    word = "interrupted" if sig == signal.SIGINT else "terminated"
    budget, stopped = err.splitlines()  # the budget said before the first step, then why it stopped
    assert budget.startswith("budget: ") and stopped.startswith(f"{word} at env step"), err
    assert "rpt train --resume --out" in stopped and "Traceback" not in err
    assert not (out / "DONE").exists() and list((out / "checkpoints").glob("step_*"))
    if sig != signal.SIGINT:
        return
    reference: Path = request.getfixturevalue("reference")
    r = rpt("train", "--resume", "--out", str(out), "--no-progress")
    assert r.returncode == 0, r.stderr
    assert (out / "episodes.csv").read_bytes() == (reference / "episodes.csv").read_bytes()
    for zip_path in sorted((reference / "learners").glob("*.zip")):
        want = Learner.load(zip_path).model.policy.state_dict()
        got = Learner.load(out / "learners" / zip_path.name).model.policy.state_dict()
        assert all(torch.equal(want[k], got[k]) for k in want), zip_path.name


NAN_ENV = '''
import numpy as np
from envs.hemac import parallel_env


class NaNAfter:
    """HeMAC that returns a NaN {what} from its {after}th step on."""

    def __init__(self):
        self.env = parallel_env()
        self.possible_agents = self.env.possible_agents
        self.metadata = self.env.metadata
        self.t = 0

    def observation_space(self, a):
        return self.env.observation_space(a)

    def action_space(self, a):
        return self.env.action_space(a)

    @property
    def agents(self):
        return self.env.agents

    def reset(self, seed=None, options=None):
        return self.env.reset(seed=seed, options=options)

    def step(self, actions):
        obs, rew, term, trunc, info = self.env.step(actions)
        self.t += 1
        if self.t >= {after}:
            if "{what}" == "reward":
                rew = dict(rew, drone_0=float("nan"))
            else:
                obs = dict(obs, observer_1=np.full_like(obs["observer_1"], np.inf))
        return obs, rew, term, trunc, info


def make():
    return NaNAfter()
'''


@pytest.mark.parametrize("what", ["reward", "observation"])
def test_non_finite_env_output_stops_training(what: str, tmp_path: Path) -> None:
    env_file = tmp_path / "nan_env.py"
    env_file.write_text(NAN_ENV.format(what=what, after=40))
    out = tmp_path / "run"
    # No periodic evaluation: its rollout would meet the NaN first (tested below).
    cfg = load_train_config(
        None, {"env": f"{env_file}:make", "timesteps": 200, "num_envs": 2, "out": out, "eval_every": 0}
    )
    sys.path.insert(0, str(ROOT))
    with pytest.raises(RptError, match=rf"non-finite \(NaN/inf\) {what} for (drone_0|observer_1) at env step 80"):
        run(cfg, progress=False)
    assert not (out / "DONE").exists()


def test_non_finite_env_output_stops_an_evaluation(tmp_path: Path) -> None:
    """Evaluation plays through the same loop, with the same check: the periodic evaluation at step 0 meets it."""
    env_file = tmp_path / "nan_env.py"
    env_file.write_text(NAN_ENV.format(what="reward", after=40))
    out = tmp_path / "run"
    cfg = load_train_config(
        None, {"env": f"{env_file}:make", "timesteps": 200, "num_envs": 2, "out": out, "eval_every": 100}
    )
    sys.path.insert(0, str(ROOT))
    with pytest.raises(RptError, match=r"non-finite \(NaN/inf\) reward for \w+ at env step [\d,]+ of an? evaluation"):
        run(cfg, progress=False)
    assert not (out / "DONE").exists()


def test_non_finite_weights_stop_training_and_keep_the_checkpoint(tmp_path: Path) -> None:
    # A learning rate this large blows the weights up within a few updates.
    config = tmp_path / "lr.toml"
    config.write_text("[ppo]\nlearning_rate = 1e30\nmax_grad_norm = 1e30\nn_steps = 64\nbatch_size = 64\n")
    out = tmp_path / "run"
    cfg = load_train_config(config, {"timesteps": 4000, "num_envs": 4, "out": out, "checkpoint_every": 4,
                                     "learner_processes": 0})  # fmt: skip
    with pytest.raises(RptError, match=r"became NaN/inf at update \d+; training stopped and the last checkpoint"):
        run(cfg, progress=False)
    last = sorted((out / "checkpoints").glob("step_*"))[-1]
    for zip_path in last.glob("*.zip"):
        params = Learner.load(zip_path).model.policy.parameters()
        assert all(bool(torch.isfinite(p).all()) for p in params), zip_path


def test_full_disk_is_one_line(tmp_path: Path) -> None:
    def limit() -> None:
        # Files may not grow past 200 kB: the first learner checkpoint cannot be written (as on a full disk).
        resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, 200_000))

    out = tmp_path / "run"
    r = rpt("train", "--timesteps", "400", "--num-envs", "4", "--checkpoint-every", "200", "--learner-processes", "0",
            "--out", str(out), "--no-progress", preexec_fn=limit)  # fmt: skip
    assert r.returncode == 1, r.stderr
    budget, error = r.stderr.splitlines()  # the budget said before the first step, then the one-line error
    assert budget.startswith("budget: ") and error.startswith("error: no space to write"), r.stderr
    assert "Traceback" not in r.stderr
    # Nothing half-written passes for a checkpoint.
    assert not [p for p in (out / "checkpoints").glob("step_*") if (p / "loop_state.pkl").exists()]
    assert os.path.isfile(out / "config.toml")
