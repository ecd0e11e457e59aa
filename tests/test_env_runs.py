"""Every command on a run made with ``--env``: a sweep (train -> eval -> zsc -> zsc curve -> crossplay -> report) on
a PettingZoo convention game the tests define, each file it writes checked, the commands run by hand on its runs,
and the refusals (a partner from another game, HeMAC-only options). The same path on mpe2's speaker-listener
where mpe2 is installed (``make install`` installs it)."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pandas as pd
import pytest
from conftest import rpt_in_process

CONVENTION = f"{Path(__file__).parent / 'convention_env.py'}:make"
MPE = "mpe2.simple_speaker_listener_v4:parallel_env"

PROTOCOL = """
[train]
env = "{env}"
num_envs = 4

[ddqn]
learning_starts = 100
buffer_size = 400

[eval]
episodes = 6
num_envs = 8

[sweep]
methods = ["ippo", "rpt"]
seeds = [0]
timesteps = {timesteps}
checkpoint_every = {every}
eval_every = {every}
eval_episodes = 6
curve_episodes = 4
crossplay_episodes = 4
partner = "ddqn"
partner_seeds = [100]
"""


def rpt(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rpt_cli.cli", *args], capture_output=True, text=True, timeout=600, check=False, cwd=cwd
    )


def _sweep(root: Path, env: str, timesteps: int, every: int) -> Path:
    config = root / "protocol.toml"
    config.write_text(PROTOCOL.format(env=env, timesteps=timesteps, every=every))
    out = root / "runs"
    r = rpt("sweep", str(config), "--workers", "2", "--out", str(out))
    assert r.returncode == 0, r.stdout + r.stderr
    return out


@pytest.fixture(scope="module")
def sweep(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _sweep(tmp_path_factory.mktemp("env"), CONVENTION, 800, 400)


def _check_sweep(out: Path, slots: list[str]) -> None:
    runs = ["ddqn_seed100", "ippo_seed0", "rpt_seed0"]
    for name in runs:
        run = out / name
        for f in ("DONE", "config.toml", "team.json", "episodes.csv", "summary.json", "eval_during_training.csv"):
            assert (run / f).is_file(), (name, f)
        assert json.loads((run / "team.json").read_text())["slots"] == slots
        sp = pd.read_csv(run / "eval" / "selfplay_stochastic.csv", keep_default_na=False)
        # HeMAC's captures column only where the env has captures; the end reason is the env's flag.
        assert "captures" not in sp.columns and set(sp["end_reason"]) <= {"terminated", "truncated"}
        assert list(sp["episode_seed"]) == list(range(len(sp)))
        meta = json.loads((run / "eval" / "selfplay_stochastic.json").read_text())
        assert meta["env"] and meta["scenario"] is None
    for name in runs[1:]:
        zsc = pd.read_csv(out / name / "eval" / "zsc_ddqn_seed100_all_stochastic.csv", keep_default_na=False)
        assert set(zsc["swapped_slot"]) <= set(slots) and (zsc["partner"] == "ddqn").all()
        meta = json.loads((out / name / "eval" / "zsc_ddqn_seed100_all_stochastic.json").read_text())
        assert meta["partner_run"] == str((out / "ddqn_seed100").resolve())
        curve = pd.read_csv(out / name / "eval" / "over_training_zsc_ddqn_seed100_all_stochastic.csv")
        assert len(curve) >= 2 and curve["env_steps"].is_monotonic_increasing
    matrix = pd.read_csv(out / "crossplay" / "crossplay_matrix.csv", index_col=0)
    assert matrix.shape == (3, 3)  # the methods' runs and the partner
    episodes = pd.read_csv(out / "crossplay" / "crossplay_episodes.csv", keep_default_na=False)
    assert set(episodes["slot"]) == set(slots)
    results = pd.read_csv(out / "report" / "results.csv", keep_default_na=False)
    # Learned methods, and the one scripted baseline a game without HeMAC's scripted policies has.
    assert set(results["label"]) == {"ddqn", "ippo", "rpt", "scripted:random"}
    assert {"self-play", "ZSC (ddqn_seed100, all slots)"} <= set(results["condition"])
    for f in ("comparisons.csv", "report.md", "training_curves.png", "crossplay.png", "sweep.json"):
        assert (out / "report" / f).is_file(), f


def test_sweep_on_an_env_run_writes_every_file(sweep: Path) -> None:
    _check_sweep(sweep, ["speaker_0", "listener_0"])


def test_commands_by_hand_on_env_runs(sweep: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # In this process (the sweep above runs the commands in subprocesses).

    def rpt(*args: str) -> SimpleNamespace:
        code, out, err = rpt_in_process(capsys, *args)
        return SimpleNamespace(returncode=code, stdout=out, stderr=err)

    run, partner = sweep / "ippo_seed0", sweep / "ddqn_seed100"
    r = rpt("zsc", str(run), "--partner", "ddqn", "--partner-run", str(partner), "--slots", "listeners",
            "--episodes", "5", "--deterministic", "--out", str(tmp_path / "z.csv"))  # fmt: skip
    assert r.returncode == 0, r.stderr
    df = pd.read_csv(tmp_path / "z.csv", keep_default_na=False)
    assert set(df["swapped_slot"]) == {"listener_0"} and len(df) == 5
    r = rpt("eval", str(run), "--checkpoint", "latest", "--episodes", "3", "--out", str(tmp_path / "c.csv"))
    assert r.returncode == 0, r.stderr
    r = rpt("zsc", str(run), "--partner", "scripted:random", "--episodes", "3", "--out", str(tmp_path / "r.csv"))
    assert r.returncode == 0, r.stderr
    # Refusals, one line each: a HeMAC-only scripted partner, a role the game has not, a partner from another game.
    r = rpt("zsc", str(run), "--partner", "scripted:greedy", "--episodes", "3", "--out", str(tmp_path / "g.csv"))
    assert r.returncode == 2 and "scripted:greedy is HeMAC-specific" in r.stderr and "Traceback" not in r.stderr
    r = rpt("zsc", str(run), "--partner", "ddqn", "--slots", "drones", "--episodes", "3")
    assert r.returncode == 2 and "choices: all, listeners, speakers" in r.stderr
    hemac = tmp_path / "hemac_ddqn"
    r = rpt("train", "--method", "ddqn", "--timesteps", "200", "--num-envs", "2", "--eval-every", "0", "--out",
            str(hemac), "--no-progress")  # fmt: skip
    assert r.returncode == 0, r.stderr
    r = rpt("zsc", str(run), "--partner", "ddqn", "--partner-run", str(hemac), "--episodes", "3")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert f"was trained on scenario simple_fleet_2q2o, but {run} on --env {CONVENTION}" in r.stderr
    assert not (run / "eval" / "zsc_ddqn_seed100_all_stochastic.csv").read_text() == ""  # the sweep's file is untouched


@pytest.mark.slow  # the same path as the convention game's sweep, on a slower env (make test-slow)
@pytest.mark.skipif(importlib.util.find_spec("mpe2") is None, reason="mpe2 is not installed (make install adds it)")
def test_sweep_on_mpe2_speaker_listener(tmp_path: Path) -> None:
    out = _sweep(tmp_path, MPE, 500, 250)
    _check_sweep(out, ["speaker_0", "listener_0"])


@pytest.mark.skipif(importlib.util.find_spec("mpe2") is None, reason="mpe2 is not installed")
def test_an_aec_env_factory_is_converted_to_parallel(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``module:env`` (the AEC factory, easy to type for ``parallel_env``) trains through PettingZoo's own
    aec_to_parallel where the env allows it, with the episodes of the parallel factory."""
    runs = {}
    for factory in ("env", "parallel_env"):
        out = tmp_path / factory
        code, _, err = rpt_in_process(capsys, "train", "--env", f"mpe2.simple_spread_v4:{factory}", "--timesteps",
                                      "150", "--num-envs", "2", "--eval-every", "0", "--no-progress", "--out",
                                      str(out))  # fmt: skip
        assert code == 0, err
        runs[factory] = out
    a = pd.read_csv(runs["env"] / "episodes.csv")
    b = pd.read_csv(runs["parallel_env"] / "episodes.csv")
    assert len(a) > 0 and a["team_return"].tolist() == b["team_return"].tolist()
