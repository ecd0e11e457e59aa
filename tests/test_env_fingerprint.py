"""The env fingerprint of an ``--env`` run: what it records (the factory's source hash, slots and spaces), and the
one-line refusal to evaluate or resume a run on a factory file edited since it was trained (``--allow-changed-env``
evaluates anyway). A run recorded before fingerprints existed is evaluated without a word."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import pandas as pd
import pytest
from conftest import rpt_in_process

from envs.hemac.config import make_config
from rpt_cli.config import load_train_config
from rpt_cli.errors import RptError
from rpt_cli.evaluate import load_team, selfplay
from rpt_cli.runfolder import (
    ENV_FINGERPRINT,
    check_env_fingerprint,
    record_env_fingerprint,
    recorded_fingerprint,
    run_env,
)
from rpt_cli.train import run
from rpt_cli.vecenv import EnvSpec

CONVENTION = Path(__file__).parent / "convention_env.py"


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A copy of the tests' convention game and a finished ippo run on it whose team.json holds the fingerprint,
    as training records it (``record_env_fingerprint``)."""
    root = tmp_path_factory.mktemp("fingerprint")
    game = root / "game.py"
    shutil.copy(CONVENTION, game)
    out = root / "ippo_seed0"
    cfg = load_train_config(None, {"method": "ippo", "env": f"{game}:make", "timesteps": 200, "num_envs": 2,
                                   "seed": 0, "out": out})  # fmt: skip
    run(cfg, progress=False)
    record_env_fingerprint(out, run_env(out)[0])
    return game, out


def _copy(trained: tuple[Path, Path], tmp_path: Path) -> tuple[Path, Path]:
    """The game and the run copied into ``tmp_path``, the run's config naming the copied game."""
    game, out = trained
    game2, out2 = tmp_path / "game.py", tmp_path / out.name
    shutil.copy(game, game2)
    shutil.copytree(out, out2)
    config = out2 / "config.toml"
    config.write_text(config.read_text().replace(str(game), str(game2)))
    team = json.loads((out2 / "team.json").read_text())
    team[ENV_FINGERPRINT]["factory"] = f"{game2}:make"
    team[ENV_FINGERPRINT]["source"] = str(game2.resolve())
    (out2 / "team.json").write_text(json.dumps(team, indent=2) + "\n")
    return game2, out2


def _lengthen(game: Path) -> None:
    """The same game with longer episodes: the same slots and spaces, other source bytes."""
    text = game.read_text()
    assert "LENGTH = 8\n" in text
    game.write_text(text.replace("LENGTH = 8\n", "LENGTH = 12\n"))


def test_the_fingerprint_records_the_source_hash_and_the_spaces(trained: tuple[Path, Path]) -> None:
    game, out = trained
    fp = recorded_fingerprint(out)
    assert fp is not None
    assert fp == {
        "factory": f"{game}:make",
        "source": str(game.resolve()),
        "source_sha256": hashlib.sha256(game.read_bytes()).hexdigest(),
        "slots": ["speaker_0", "listener_0"],
        "observation_spaces": ["Box(0.0, 1.0, (3,), float32)", "Box(0.0, 1.0, (4,), float32)"],
        "action_spaces": ["Discrete(3)", "Discrete(4)"],
    }
    # The rest of team.json is the team's record, as before.
    assert {"method", "slots", "members", "pools", "targets"} <= set(json.loads((out / "team.json").read_text()))
    # Recording it again for the same game changes no byte.
    before = (out / "team.json").read_bytes()
    record_env_fingerprint(out, run_env(out)[0])
    assert (out / "team.json").read_bytes() == before
    # A module named on sys.path is hashed by its source file; HeMAC scenarios record none.
    mod = EnvSpec(factory="envs.conventions:lever_game").fingerprint()
    assert mod is not None and mod["source"] is not None and mod["source"].endswith("envs/conventions.py")
    assert EnvSpec(scenario=make_config("simple_fleet_2q2o")).fingerprint() is None


def test_the_unedited_factory_is_evaluated(trained: tuple[Path, Path]) -> None:
    _, out = trained
    df = selfplay(load_team(out), 3, seed=0, deterministic=True)
    assert list(df["length"]) == [8, 8, 8]


def test_an_edited_factory_is_refused_in_one_line(
    trained: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    game, out = _copy(trained, tmp_path)
    old = hashlib.sha256(game.read_bytes()).hexdigest()
    _lengthen(game)
    new = hashlib.sha256(game.read_bytes()).hexdigest()
    message = (
        f"run {out} was trained on {game}:make with source hash {old[:12]}; {game}:make now hashes {new[:12]} "
        "(edited since?); restore the file or retrain the run, or pass --allow-changed-env to evaluate anyway"
    )
    with pytest.raises(RptError) as err:
        load_team(out)
    assert str(err.value) == message
    code, stdout, stderr = rpt_in_process(capsys, "eval", str(out), "--episodes", "2")
    assert code == 2, stdout + stderr
    assert stderr == f"error: {message}\n"
    assert not (out / "eval").exists()
    # Resuming says so too, in its own words.
    with pytest.raises(RptError, match=r"\(edited since\?\).*--allow-changed-env to resume anyway$"):
        check_env_fingerprint(out, run_env(out, allow_changed_env=True)[0], doing="resume")
    # Allowed, the run plays the edited game: the same spaces, longer episodes.
    df = selfplay(load_team(out, allow_changed_env=True), 2, seed=0, deterministic=True)
    assert list(df["length"]) == [12, 12]


def test_changed_spaces_are_refused(trained: tuple[Path, Path], tmp_path: Path) -> None:
    """A game whose source file is the same but whose spaces are not (a module it imports changed)."""
    _, out = _copy(trained, tmp_path)
    team = json.loads((out / "team.json").read_text())
    team[ENV_FINGERPRINT]["action_spaces"] = ["Discrete(3)", "Discrete(5)"]
    (out / "team.json").write_text(json.dumps(team, indent=2) + "\n")
    with pytest.raises(RptError, match=r"with action spaces \['Discrete\(3\)', 'Discrete\(5\)'\]; .* now makes "):
        load_team(out)
    load_team(out, allow_changed_env=True)


def test_a_run_without_a_fingerprint_is_evaluated_without_a_word(
    trained: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Runs recorded before the fingerprint existed: no field, no check (even on an edited file)."""
    game, out = _copy(trained, tmp_path)
    team = json.loads((out / "team.json").read_text())
    del team[ENV_FINGERPRINT]
    (out / "team.json").write_text(json.dumps(team, indent=2) + "\n")
    assert recorded_fingerprint(out) is None
    _lengthen(game)
    code, stdout, stderr = rpt_in_process(capsys, "eval", str(out), "--episodes", "2")
    assert code == 0, stdout + stderr
    assert "error" not in stderr


def test_a_factory_file_that_is_gone_is_refused_by_the_loader(
    trained: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """No source to hash: the fingerprint says nothing, and loading the factory says what is wrong, in one line."""
    game, out = _copy(trained, tmp_path)
    game.unlink()
    code, stdout, stderr = rpt_in_process(capsys, "eval", str(out), "--episodes", "2")
    assert code == 2, stdout + stderr
    assert stderr.startswith("error: ") and stderr.count("\n") == 1
    assert f"--env file {game} does not exist" in stderr


def test_every_command_refuses_an_edited_factory_unless_allowed(
    trained: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--allow-changed-env`` on eval, crossplay, report, render and train --resume: refused without it in one line
    naming the option, and played on the factory as it is now with it."""
    game, out = _copy(trained, tmp_path)
    second = tmp_path / "ippo_seed1"
    shutil.copytree(out, second)
    _lengthen(game)
    commands = {
        "eval": ["eval", str(out), "--episodes", "2", "--deterministic"],
        "crossplay": ["crossplay", str(out), str(second), "--episodes", "1", "--out", str(tmp_path / "xp")],
        "report": ["report", str(out), "--no-baselines", "--out", str(tmp_path / "rep")],
        "render": ["render", str(out), "--out", str(tmp_path / "x.gif")],
    }
    for name, argv in commands.items():
        code, stdout, stderr = rpt_in_process(capsys, *argv)
        assert code == 2 and stderr.count("\n") == 1, (name, stdout + stderr)
        assert "(edited since?)" in stderr and stderr.endswith("pass --allow-changed-env to evaluate anyway\n"), name
        code, stdout, stderr = rpt_in_process(capsys, *argv, "--allow-changed-env")
        assert "edited since" not in stderr, (name, stderr)
        if name == "render":  # the test game draws no frames: refused for that, past the fingerprint
            assert code == 2 and "gives no rgb_array frames" in stderr, stderr
        else:
            assert code == 0, (name, stdout + stderr)
    df = pd.read_csv(out / "eval" / "selfplay_deterministic.csv")
    assert list(df["length"]) == [12, 12]  # the edited game: longer episodes
    # A new run records the factory as it is: the option is for --resume only.
    code, _, stderr = rpt_in_process(capsys, "train", "--env", f"{game}:make", "--out", str(tmp_path / "new"),
                                     "--allow-changed-env")  # fmt: skip
    assert code == 2 and stderr == (
        "error: --allow-changed-env is for --resume: a new run records its --env factory as it is now\n"
    )
    (second / "DONE").unlink()
    code, _, stderr = rpt_in_process(capsys, "train", "--resume", "--out", str(second), "--no-progress")
    assert code == 2 and stderr.endswith("pass --allow-changed-env to resume anyway\n"), stderr
