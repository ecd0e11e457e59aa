"""``--env path/to/file.py:factory`` given relative is recorded absolute, so the run is evaluated from any directory,
and runs of one file made with a relative and with an absolute path are runs of one game (zsc, crossplay and
report compare the games of runs). A module name stays as written."""

from __future__ import annotations

import shutil
import tomllib
from pathlib import Path

import pytest
from conftest import rpt_in_process

from rpt_cli.config import TrainConfig
from rpt_cli.runfolder import run_env
from rpt_cli.vecenv import EnvSpec, resolve_env

CONVENTION = Path(__file__).parent / "convention_env.py"


def _recorded_env(run: Path) -> str:
    return str(tomllib.loads((run / "config.toml").read_text())["train"]["env"])


def test_a_relative_env_file_is_recorded_absolute(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    work, elsewhere = tmp_path / "work", tmp_path / "elsewhere"
    work.mkdir()
    elsewhere.mkdir()
    shutil.copy(CONVENTION, work / "tests_env.py")
    monkeypatch.chdir(work)
    args = ["--env", "./tests_env.py:make", "--method", "ippo", "--timesteps", "64", "--num-envs", "2",
            "--eval-every", "0", "--out", "run", "--no-progress"]  # fmt: skip
    code, _, err = rpt_in_process(capsys, "train", *args)
    assert code == 0, err
    assert _recorded_env(work / "run") == f"{(work / 'tests_env.py').resolve()}:make"

    monkeypatch.chdir(elsewhere)
    code, _, err = rpt_in_process(capsys, "eval", "../work/run", "--episodes", "2")
    assert code == 0, err
    assert list((work / "run" / "eval").glob("selfplay_*.csv"))


def test_relative_and_absolute_paths_of_one_file_are_one_game(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    shutil.copy(CONVENTION, tmp_path / "tests_env.py")
    monkeypatch.chdir(tmp_path)
    absolute = f"{(tmp_path / 'tests_env.py').resolve()}:make"
    assert resolve_env("./tests_env.py:make") == resolve_env("tests_env.py:make") == absolute
    assert EnvSpec(factory="./tests_env.py:make") == EnvSpec(factory=absolute)
    # A run recorded before paths were resolved (relative) and one recorded absolute: one game.
    for name, env in (("old", "./tests_env.py:make"), ("new", absolute)):
        (tmp_path / name).mkdir()
        (tmp_path / name / "config.toml").write_text(f'[train]\nenv = "{env}"\n')
    assert run_env(tmp_path / "old")[0] == run_env(tmp_path / "new")[0]
    # Another factory of the same file is another game.
    assert EnvSpec(factory="./tests_env.py:make") != EnvSpec(factory=f"{absolute[:-5]}:ConventionEnv")


def test_a_module_name_stays_as_written() -> None:
    assert resolve_env("envs.conventions:lever_game") == "envs.conventions:lever_game"
    assert TrainConfig(env="tests.convention_env:make").env == "tests.convention_env:make"
    assert resolve_env("nomodule") == "nomodule"  # refused later, as written
    assert TrainConfig(env="./x.py:make").env == f"{Path('x.py').resolve()}:make"
