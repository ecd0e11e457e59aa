"""What the command line does with input that used to be mishandled (the refusals are rows of
tests/test_bad_input.py): a config file's [train] method, a run's own config.toml as --config, the partner method a
--partner-run names, English role plurals in --slots, rpt render's output path, and cross-play cells with nothing
to average."""

from __future__ import annotations

import json
import math
import textwrap
from pathlib import Path
from typing import Any

import pytest
from conftest import rpt_in_process

from rpt_cli.config import load_train_config
from rpt_cli.crossplay import NO_ESTIMATE, split_lines
from rpt_cli.team import role_of_plural, role_plural


def _rpt(capsys: pytest.CaptureFixture[str], *args: object) -> tuple[int, str, str]:
    return rpt_in_process(capsys, *(str(a) for a in args))


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    from rpt_cli.train import run

    root = tmp_path_factory.mktemp("trained")
    ippo, ddqn = root / "ippo_seed0", root / "ddqn_seed100"
    run(load_train_config(None, {"timesteps": 400, "num_envs": 4, "out": ippo, "checkpoint_every": 0}),
        progress=False, command="rpt train")  # fmt: skip
    run(load_train_config(None, {"method": "ddqn", "timesteps": 50, "num_envs": 2, "seed": 100, "out": ddqn}),
        progress=False)  # fmt: skip
    return {"root": root, "ippo": ippo, "ddqn": ddqn}


# ------------------------------------------------------------------------------------ [train] method precedence


def test_method_comes_from_the_command_line_then_the_file_then_paper_toml(tmp_path: Path) -> None:
    toml = tmp_path / "m.toml"
    toml.write_text('[train]\ntimesteps = 600\nmethod = "shared-ppo"\n')
    assert load_train_config(None, {"method": None}).method == "ippo"  # paper.toml
    from_file = load_train_config(toml, {"method": None})
    assert (from_file.method, from_file.out) == ("shared-ppo", Path("runs/shared-ppo_seed0"))
    assert load_train_config(toml, {"method": "rpt"}).method == "rpt"


def test_train_honours_the_files_method(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Every [train] key of --config reaches the run unless an option is given: the options default to None."""
    import rpt_cli.train

    seen = []

    def fake_run(cfg: Any, progress: bool = True, **_: Any) -> object:
        seen.append(cfg)
        from types import SimpleNamespace

        return SimpleNamespace(env_steps=600, episodes=1, seconds=0.0, out=cfg.out)

    monkeypatch.setattr(rpt_cli.train, "run", fake_run)
    toml = tmp_path / "m.toml"
    keys = {"method": '"shared-ppo"', "scenario": '"simple_fleet_1q1o"', "timesteps": "600", "seed": "3",
            "device": '"auto"', "checkpoint_every": "7", "learner_processes": "0", "eval_every": "5",
            "eval_episodes": "2", "eval_partner": '"scripted:greedy"', "schedule_scale": "0.5",
            "diagnostics": "false", "tensorboard": "true", "num_envs": "3"}  # fmt: skip
    toml.write_text("[train]\n" + "".join(f"{k} = {v}\n" for k, v in keys.items()))
    code, out, err = _rpt(capsys, "train", "--config", toml, "--out", tmp_path / "m")
    assert code == 0, err
    assert out.startswith("trained shared-ppo: ")
    cfg = seen[0]
    for key, literal in keys.items():
        assert json.dumps(getattr(cfg, key)) == literal, key
    code, out, err = _rpt(capsys, "train", "--config", toml, "--method", "ippo", "--out", tmp_path / "m")
    assert code == 0 and out.startswith("trained ippo: "), err


def test_a_runs_config_toml_as_config_trains_the_same_run(
    trained: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Its out and force are the command line's; every other value (None written "none") makes the same run."""
    first = trained["ippo"]
    again = tmp_path / "again"
    code, out, err = _rpt(capsys, "train", "--config", first / "config.toml", "--out", again, "--no-progress")
    assert code == 0, err
    assert out.startswith("trained ippo: 400 env steps")
    recorded = (first / "config.toml").read_text().replace(f'out = "{first}"', f'out = "{again}"')
    assert (again / "config.toml").read_text() == recorded
    assert (again / "episodes.csv").read_bytes() == (first / "episodes.csv").read_bytes()


# ---------------------------------------------------------------------------------------------------- rpt zsc


def test_zsc_takes_the_partner_method_from_the_partner_run(
    trained: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = _rpt(capsys, "zsc", trained["ippo"], "--partner-run", trained["ddqn"], "--episodes", "2")
    assert code == 0, err
    meta = json.loads((trained["ippo"] / "eval" / "zsc_ddqn_seed100_all_stochastic.json").read_text())
    assert (meta["partner"], meta["partner_seed"]) == ("ddqn", 100)


# -------------------------------------------------------------------------------------------- role plurals


@pytest.mark.parametrize(
    ("role", "plural"),
    [("drone", "drones"), ("observer", "observers"), ("adversary", "adversaries"), ("key", "keys"),
     ("boss", "bosses"), ("box", "boxes"), ("coach", "coaches"), ("dish", "dishes"), ("y", "ys")],
)  # fmt: skip
def test_role_plural(role: str, plural: str) -> None:
    assert role_plural(role) == plural
    assert role_of_plural(plural, [role]) == role
    assert role_of_plural(f"{role}s", [role]) == role  # the naive form rpt printed before
    assert role_of_plural(role, [role]) is None


ADVERSARY_ENV = """
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv


class Chase(ParallelEnv):
    metadata: ClassVar[dict[str, Any]] = {"name": "chase_v0"}

    def __init__(self) -> None:
        self.possible_agents = ["adversary_0", "adversary_1", "agent_0"]
        self.agents = []
        self._t = 0

    def observation_space(self, agent):
        return spaces.Box(-10.0, 10.0, (2,), np.float32)

    def action_space(self, agent):
        return spaces.Discrete(2)

    def reset(self, seed=None, options=None):
        self.agents = list(self.possible_agents)
        self._t = 0
        return {a: np.zeros(2, np.float32) for a in self.agents}, {a: {} for a in self.agents}

    def step(self, actions):
        self._t += 1
        obs = {a: np.full(2, self._t, np.float32) for a in self.agents}
        rew = {a: float(actions[a]) for a in self.agents}
        done = {a: self._t == 5 for a in self.agents}
        self.agents = [] if self._t == 5 else self.agents
        return obs, rew, done, {a: False for a in obs}, {a: {} for a in obs}


def make():
    return Chase()
"""


def test_slots_take_the_english_plural_and_the_naive_one(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    env = tmp_path / "chase.py"
    env.write_text(textwrap.dedent(ADVERSARY_ENV))
    run = tmp_path / "run"
    code, _, err = _rpt(capsys, "train", "--env", f"{env}:make", "--timesteps", "40", "--num-envs", "2",
                        "--checkpoint-every", "0", "--out", run, "--no-progress")  # fmt: skip
    assert code == 0, err
    for word in ("adversaries", "adversarys"):
        code, _, err = _rpt(capsys, "zsc", run, "--partner", "scripted:random", "--slots", word, "--episodes",
                              "2", "--force")  # fmt: skip
        assert code == 0, (word, err)
    # Both name one evaluation, whose files carry the English plural.
    names = sorted(p.name for p in (run / "eval").glob("zsc_*.csv"))
    assert len(names) == 1 and "_adversaries_" in names[0], names
    code, _, err = _rpt(capsys, "zsc", run, "--partner", "scripted:random", "--slots", "adversary")
    assert code == 2
    assert err == "error: unknown --slots 'adversary'; did you mean 'adversaries'? choices: all, adversaries, agents\n"


# ------------------------------------------------------------------------------------------------- rpt render


def test_render_names_the_gif_after_the_game(
    trained: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    code, out, err = _rpt(capsys, "render", "--scenario", "simple_fleet_1q1o", "--max-frames", "2")
    assert code == 0, err
    assert out.rstrip().endswith("-> simple_fleet_1q1o.gif") and (tmp_path / "simple_fleet_1q1o.gif").is_file()
    code, out, err = _rpt(capsys, "render", trained["ippo"], "--max-frames", "2")
    assert code == 0, err
    assert out.rstrip().endswith("-> simple_fleet_2q2o.gif") and (tmp_path / "simple_fleet_2q2o.gif").is_file()


def test_an_env_gif_is_named_by_its_module_and_factory() -> None:
    from rpt_cli.render import gif_name

    assert gif_name("simple_fleet_2q2o") == Path("simple_fleet_2q2o.gif")
    # Two PettingZoo games whose factories share the name parallel_env get two names.
    assert gif_name("mpe2.simple_adversary_v3:parallel_env") == Path("simple_adversary_v3-parallel_env.gif")
    assert gif_name("mpe2.simple_crypto_v3:parallel_env") == Path("simple_crypto_v3-parallel_env.gif")
    assert gif_name("/home/u/my_envs.py:spread") == Path("my_envs-spread.gif")


# ---------------------------------------------------------------------------------------------- rpt crossplay


def _split_row(method: str, same: float, other: float) -> dict[str, object]:
    return {"method": method, "self_play": 5.0, "cross_play_same_method": same, "cross_play_other_methods": other,
            "cross_play_partners": math.nan}  # fmt: skip


def test_crossplay_prints_no_nan() -> None:
    lines = split_lines([_split_row("ippo", math.nan, 2.0), _split_row("rpt", 4.0, 3.0)], partners=False)
    assert lines == [
        f"  ippo: self-play 5.0, cross-play same method {NO_ESTIMATE} (one seed: no between-seed estimate), "
        "other methods 2.0",
        "  rpt: self-play 5.0, cross-play same method 4.0, other methods 3.0",
    ]
    lines = split_lines([_split_row("ippo", math.nan, math.nan)], partners=True)
    assert "nan" not in " ".join(lines)
    assert lines[0].endswith(
        f"other methods {NO_ESTIMATE} (no other method's runs), partners {NO_ESTIMATE} (no partner run outside the "
        "group)"
    )


def test_crossplay_says_why_cells_are_empty(
    trained: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Two methods, one seed each: the printed table and the Markdown say why, the sidecar too; the CSV keeps NaN."""
    out = tmp_path / "xp"
    code, printed, err = _rpt(capsys, "crossplay", trained["ippo"], trained["ddqn"], "--episodes", "2", "--out", out)
    assert code == 0, err
    assert "nan" not in printed and "cross-play same method — (one seed: no between-seed estimate)" in printed
    notes = json.loads((out / "crossplay.json").read_text())["empty_cells"]
    assert notes == ["cross_play_same_method of a method with one seed: no between-seed estimate",
                     "cross_play_partners: no --partner-run given"]  # fmt: skip
    assert f"Empty cells: {'; '.join(notes)}." in (out / "crossplay.md").read_text()
    ippo = (out / "crossplay_split.csv").read_text().splitlines()[1].split(",")
    assert ippo[:3] == ["ippo", "method", "1"] and ippo[4] == ""  # cross_play_same_method: NaN, written empty
