"""Every bad input a user can give: one line on stderr naming the problem and the fix, a non-zero exit, no
traceback, and nothing written or overwritten. Each row of CASES is one test."""

from __future__ import annotations

import re
import shutil
import sys
from pathlib import Path

import pytest
from conftest import rpt_in_process

from rpt_cli import cli
from rpt_cli.config import load_train_config
from rpt_cli.train import run

# (id, command line with {tmp} and run-folder fields, files to create first {name: text}, expected stderr (regex), exit code)
CASES: list[tuple[str, str, dict[str, str], str, int]] = [
    ("unknown method", "train --method ipo --out {tmp}/o", {}, r"unknown method 'ipo'; did you mean 'ippo'\?", 2),
    ("unknown scripted policy", "train --method scripted:gredy --out {tmp}/o", {},
     r"did you mean 'scripted:greedy'\?", 2),
    ("unknown scenario", "train --scenario simple_fleet_2q3o --out {tmp}/o", {}, r"did you mean", 2),
    ("missing config file", "train --config {tmp}/nope.toml --out {tmp}/o", {}, r"config file .*nope.toml does not exist", 2),
    ("config: invalid TOML", "train --config {tmp}/c.toml --out {tmp}/o", {"c.toml": "[ppo\n"}, r"is not valid TOML", 2),
    ("config: unknown section", "train --config {tmp}/c.toml --out {tmp}/o", {"c.toml": "[ppoo]\n"},
     r"unknown section \[ppoo\]; did you mean '\[ppo\]'\?", 2),
    ("config: unknown key", "train --config {tmp}/c.toml --out {tmp}/o", {"c.toml": "[ppo]\nlearning_rat = 1e-3\n"},
     r"unknown key 'learning_rat' in \[ppo\]; did you mean 'learning_rate'\?", 2),
    ("config: wrong type", "train --config {tmp}/c.toml --out {tmp}/o", {"c.toml": '[ppo]\nn_epochs = "three"\n'},
     r"PPOConfig.n_epochs='three' is invalid: use an integer >= 1", 2),
    ("config: out of range", "train --config {tmp}/c.toml --out {tmp}/o", {"c.toml": "[ppo]\nlearning_rate = -1\n"},
     r"PPOConfig.learning_rate=-1 is invalid", 2),
    ("config: bad [train] value", "train --config {tmp}/c.toml --out {tmp}/o", {"c.toml": "[train]\nnum_envs = 0\n"},
     r"num_envs must be an integer in 1..4096", 2),
    ("config: unknown scenario field", "train --config {tmp}/c.toml --out {tmp}/o",
     {"c.toml": "[scenario]\ndrone_sped = 3\n"}, r"drone_sped.*did you mean", 2),
    ("DQN on continuous actions", "train --method dqn --config {tmp}/c.toml --out {tmp}/o",
     {"c.toml": "[scenario]\ndrone_discrete_actions = false\n"}, r"DQN-family learners need a Discrete action space", 2),
    ("zero timesteps", "train --timesteps 0 --out {tmp}/o", {}, r"timesteps must be a positive integer", 2),
    ("cuda without a GPU", "train --device cuda --timesteps 10 --out {tmp}/o", {}, r"sees no CUDA device; use --device cpu", 2),
    ("unknown option", "train --methd ippo", {}, r"No such option: --methd", 2),
    ("--env without module:factory", "train --env nomodule --out {tmp}/o", {}, r"--env must look like 'module:factory'", 2),
    ("--env module missing", "train --env no_such_mod:make --out {tmp}/o", {}, r"cannot import module 'no_such_mod'", 2),
    ("--out is a file", "train --timesteps 10 --out {tmp}/afile", {"afile": "x"}, r"exists and is not a folder", 2),
    ("--out cannot be created", "train --timesteps 10 --out /proc/rpt-test/run", {}, r"cannot create run folder", 2),
    ("--out holds a finished run", "train --timesteps 10 --out {done}", {}, r"already holds a finished run.*--force", 2),
    ("--resume without --out", "train --resume", {}, r"--resume needs --out", 2),
    ("--resume of a missing run", "train --resume --out {tmp}/none", {}, r"holds no run to resume", 2),
    ("--resume of a finished run", "train --resume --out {done}", {}, r"finished run; nothing to resume", 2),
    ("--resume and --force", "train --resume --force --out {done}", {}, r"pass one of them", 2),
    ("truncated checkpoint", "train --resume --out {corrupt}", {}, r"checkpoint .* is damaged .*delete that folder", 2),
    ("eval: missing run", "eval {tmp}/nope", {}, r"no run folder at .*; make one with: rpt train", 2),
    ("eval: not a run folder", "eval {tmp}", {}, r"is not a run folder \(no team.json\)", 2),
    ("eval: unfinished run", "eval {corrupt}", {}, r"unfinished run .*--resume", 2),
    ("eval: corrupt learner file", "eval {badzip}", {}, r"is not a zip file", 2),
    ("eval: unknown checkpoint", "eval {done} --checkpoint step_7", {}, r"no checkpoint 'step_7'", 2),
    ("zsc: unknown partner", "zsc {done} --partner ddqm", {}, r"did you mean 'ddqn'\?", 2),
    ("zsc: missing partner run", "zsc {done} --partner-run {tmp}/ddqn_seed0", {},
     r"make it with: rpt train --method ddqn --scenario simple_fleet_2q2o --seed 100 --out", 2),
    ("zsc: partner on another scenario", "zsc {done} --partner-run {other}", {}, r"trained on scenario simple_fleet_1q1o", 2),
    ("zsc: bad --slots", "zsc {done} --slots drone", {}, r"did you mean 'drones'\?", 2),
    ("report: nothing evaluated", "report {done} --out {tmp}/r", {}, r"none of the 1 runs has evaluations", 2),
    ("export: unfinished run", "export {corrupt}", {}, r"unfinished run .*--resume", 2),
    ("export: --out exists", "export {done} --out {tmp}/x", {"x": "keep"}, r"already exists; pass --force", 2),
    ("export: --force on a folder that is no export", "export {done} --out {tmp} --force", {"keep.txt": "k"},
     r"is not an rpt export \(no export.json\); refusing to replace it", 2),
    ("sweep: no [sweep] table", "sweep {tmp}/c.toml", {"c.toml": "[train]\n"}, r"has no \[sweep\] table", 2),
    ("sweep: bad --seeds", "sweep experiments/paper.toml --seeds 4-1", {}, r"is not a seed list like 0-4", 2),
    ("sweep: unknown backend", "sweep {tmp}/c.toml --backend slurm --out {tmp}/s", {"c.toml": "[sweep]\n"},
     r"unknown --backend 'slurm'", 2),
]  # fmt: skip


@pytest.fixture(scope="module")
def folders(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("bad")
    done = root / "done"
    run(load_train_config(None, {"timesteps": 400, "num_envs": 4, "out": done, "checkpoint_every": 200}),
        progress=False)  # fmt: skip
    corrupt = root / "corrupt"
    shutil.copytree(done, corrupt)
    for name in ("DONE", "summary.json"):
        (corrupt / name).unlink()
    state = sorted((corrupt / "checkpoints").glob("step_*"))[-1] / "loop_state.pkl"
    state.write_bytes(state.read_bytes()[:100])  # a checkpoint cut short
    badzip = root / "badzip"
    shutil.copytree(done, badzip)
    (badzip / "learners" / "ppo_drone_0.zip").write_bytes(b"not a zip")
    other = root / "other"
    run(load_train_config(None, {"method": "ddqn", "timesteps": 50, "num_envs": 2, "out": other,
                                 "scenario": "simple_fleet_1q1o"}), progress=False)  # fmt: skip
    return {"done": done, "corrupt": corrupt, "badzip": badzip, "other": other}


def rpt(capsys: pytest.CaptureFixture[str], args: list[str]) -> tuple[int, str]:
    code, _, err = rpt_in_process(capsys, *args)
    return code, err


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.parametrize(("args", "files", "needle", "code"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input(
    args: str, files: dict[str, str], needle: str, code: int, folders: dict[str, Path], tmp_path: Path,
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    monkeypatch.chdir(Path(__file__).resolve().parent.parent)
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    before = {k: snapshot(v) for k, v in folders.items()}
    tmp_before = snapshot(tmp_path)
    argv = args.format(tmp=tmp_path, **folders).split()
    got, err = rpt(capsys, argv)
    assert got == code, (argv, got, err)
    assert re.search(needle, err), (argv, err)
    assert err.count("\n") == 1 and "Traceback" not in err, err
    # Nothing written, nothing changed.
    assert {k: snapshot(v) for k, v in folders.items()} == before
    assert snapshot(tmp_path) == tmp_before
    assert not (tmp_path / "o").exists()


def test_at_least_25_cases() -> None:
    assert len(CASES) >= 25 and len({c[0] for c in CASES}) == len(CASES)


def test_debug_shows_the_traceback(capsys: pytest.CaptureFixture[str]) -> None:
    old = sys.argv
    sys.argv = ["rpt", "--debug", "train", "--method", "ipo"]
    try:
        with pytest.raises(Exception, match="unknown method 'ipo'"):
            cli.main()
    finally:
        sys.argv = old
        cli._DEBUG = False
