"""``rpt export``: plain SB3 ``PPO.load`` / ``A2C.load`` / ``DQN.load`` of an exported learner acts on raw env
observations exactly as rpt's own ``predict`` does, in a Python process that cannot import rpt at all."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import rpt_in_process

from envs.hemac import parallel_env
from rpt_cli.learners.base import Learner

N_OBS = 1000

#: Runs in a fresh interpreter where importing rpt_cli or envs fails, so the exported files must stand alone.
CHECK = r"""
import importlib.abc, json, sys
import numpy as np

class NoRpt(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name.split(".")[0] in ("rpt_cli", "envs"):
            raise ImportError(f"{name} is blocked in this check")

sys.meta_path.insert(0, NoRpt())
import stable_baselines3 as sb3

out = {}
for case in json.loads(sys.argv[1]):
    cls = getattr(sb3, case["sb3_class"])
    obs = np.load(case["obs"])
    exported, _ = cls.load(case["exported"]).predict(obs, deterministic=True)
    plain, _ = cls.load(case["plain"]).predict(obs, deterministic=True)
    single, _ = cls.load(case["exported"]).predict(obs[0], deterministic=True)
    out[case["member"]] = {"exported": exported.tolist(), "plain": plain.tolist(), "single": int(single)}
print(json.dumps(out))
"""


def raw_observations(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    """``n`` raw observations per agent from random play of HeMAC Simple Fleet, over several episodes."""
    rng = np.random.default_rng(seed)
    env = parallel_env()
    rows: dict[str, list[np.ndarray]] = {a: [] for a in env.possible_agents}
    obs, _ = env.reset(seed=seed)
    for a in env.possible_agents:
        env.action_space(a).seed(seed)
    while min(len(v) for v in rows.values()) < n:
        for agent, o in obs.items():
            rows[agent].append(o)
        obs, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})
        if not env.agents:
            obs, _ = env.reset(seed=int(rng.integers(2**31)))
    return {a: np.asarray(v[:n], dtype=np.float32) for a, v in rows.items()}


def rpt(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str]:
    code, out, _ = rpt_in_process(capsys, *args)
    return code, out


@pytest.fixture(scope="module")
def rpt_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An RPT run: a PPO, an A2C and a DQN member per slot, each with standardiser statistics and updated
    weights (the DQN's learning starts early)."""
    root = tmp_path_factory.mktemp("export")
    config = root / "c.toml"
    config.write_text("[dqn]\nlearning_starts = 100\nrandom_steps = 100\n\n[a2c]\nn_steps = 64\n\n[ppo]\nn_steps = 64\n"
                      )  # fmt: skip
    code = subprocess.run(
        [sys.executable, "-m", "rpt_cli.cli", "train", "--method", "rpt", "--timesteps", "600", "--num-envs", "4",
         "--eval-every", "0", "--checkpoint-every", "300", "--config", str(config), "--out", str(root / "rpt"),
         "--no-progress"],
        capture_output=True, text=True, check=False, timeout=600,
    )  # fmt: skip
    assert code.returncode == 0, code.stderr
    return root / "rpt"


def test_plain_sb3_load_acts_as_rpt_predict(rpt_run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out = rpt(capsys, "export", str(rpt_run))
    assert code == 0, out
    export = rpt_run / "export" / "final"
    index = json.loads((export / "export.json").read_text())
    assert index["targets"] == {s: f"ppo_{s}.zip" for s in index["slots"]}
    assert {f["sb3_class"] for f in index["files"]} == {"PPO", "A2C", "DQN"}
    assert "use: from stable_baselines3 import PPO; PPO.load(" in out
    observations = raw_observations(N_OBS)
    cases, want = [], {}
    for f in index["files"]:
        member = f["member"]
        learner = Learner.load(rpt_run / "learners" / f["file"])
        assert learner.n_updates > 0 and learner.normalizer is not None, member
        (agent,) = f["slots"]
        obs_path = export / f"{member}.obs.npy"
        np.save(obs_path, observations[agent])
        want[member] = learner.predict(observations[agent], deterministic=True)
        cases.append({"member": member, "sb3_class": f["sb3_class"], "obs": str(obs_path),
                      "exported": str(export / f["file"]), "plain": str(rpt_run / "learners" / f["file"])})  # fmt: skip
    proc = subprocess.run([sys.executable, "-c", CHECK, json.dumps(cases)], capture_output=True, text=True,
                          check=False, timeout=600)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout)
    for member, actions in want.items():
        assert actions.shape == (N_OBS,)
        np.testing.assert_array_equal(np.asarray(got[member]["exported"]), actions, err_msg=member)
        assert got[member]["single"] == int(actions[0]), member
        # The learner's own file, loaded plainly, skips the standardiser: it acts differently on raw observations.
        assert (np.asarray(got[member]["plain"]) != actions).any(), member


def test_export_of_a_checkpoint_and_force(rpt_run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out = rpt(capsys, "export", str(rpt_run), "--checkpoint", "latest")
    assert code == 0, out
    (folder,) = (rpt_run / "export").glob("step_*")
    index = json.loads((folder / "export.json").read_text())
    assert index["checkpoint"] == folder.name and len(index["files"]) == 12
    before = (folder / "ppo_drone_0.zip").stat().st_mtime_ns
    code, _ = rpt(capsys, "export", str(rpt_run), "--checkpoint", "latest", "--force")
    assert code == 0 and (folder / "ppo_drone_0.zip").stat().st_mtime_ns >= before
    assert not list((rpt_run / "export").glob(".*tmp*"))
