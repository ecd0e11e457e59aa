"""The team, named: ``rpt train --team ROLE`` in a mixed-motive game, on a zero-sum game whose every number is
known by hand (tests/zero_sum_env.py: hero_0 + hero_1 = -villain_0 in every episode).

With ``--team hero`` the team return is the heroes' alone and the villain's is ``opponent_return``; ZSC and
cross-play put a partner only in the heroes' slots. Without it the summed return is 0 in every episode, and
``rpt show`` and the report say that the roles' returns move against each other (a cooperative game is not named:
the negative control)."""

from __future__ import annotations

import json
import math
import shutil
import statistics
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import rpt_in_process

from rpt_cli.errors import RptError
from rpt_cli.evaluate import crossplay_pair, load_team, scripted_team, selfplay, zsc
from rpt_cli.sides import MIN_EPISODES, Opposition, check_team_roles, opposed_roles
from rpt_cli.vecenv import scenario_env

GAME = f"{Path(__file__).parent / 'zero_sum_env.py'}:make"
CONVENTION = f"{Path(__file__).parent / 'convention_env.py'}:make"
SLOTS = ["hero_0", "hero_1", "villain_0"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Two ippo runs with ``--team hero`` (seeds 0 and 1) and one without, 400 env steps each (100 episodes)."""
    from rpt_cli.config import load_train_config
    from rpt_cli.train import run

    root = tmp_path_factory.mktemp("team")
    out = {}
    for name, seed, team in (("team0", 0, ("hero",)), ("team1", 1, ("heroes",)), ("plain", 0, ())):
        cfg = load_train_config(None, {"method": "ippo", "env": GAME, "timesteps": 400, "num_envs": 2, "seed": seed,
                                       "out": root / name, "team": team or None})  # fmt: skip
        run(cfg, progress=False)
        out[name] = root / name
    return out


def test_check_team_roles_names_roles_and_refuses_in_one_line() -> None:
    assert check_team_roles([], SLOTS) == ()
    assert check_team_roles(["hero"], SLOTS) == ("hero",)
    assert check_team_roles(["heroes"], SLOTS) == ("hero",)  # the plural, as --slots takes it
    slots = ["alice_0", "bob_0", "eve_0"]
    assert check_team_roles(["bob,alice"], slots) == ("alice", "bob")  # a comma list, in the game's order
    assert check_team_roles(["bob", "alice", "bob"], slots) == ("alice", "bob")
    with pytest.raises(RptError, match=r"unknown --team role 'hera'; did you mean 'hero'\?.*roles: hero, villain"):
        check_team_roles(["hera"], SLOTS)
    with pytest.raises(RptError, match=r"names every role of the game .*leave it out"):
        check_team_roles(["hero", "villain"], SLOTS)


def test_opposed_roles_against_a_hand_computed_correlation() -> None:
    # Role returns: hero = hero_0 + hero_1 = x, villain = -x + noise. Pearson r by hand from the sums.
    xs = [float(i % 5) for i in range(MIN_EPISODES + 5)]
    noise = [0.5 if i % 3 == 0 else -0.25 for i in range(len(xs))]
    rows = [[x, 0.0, -x + e] for x, e in zip(xs, noise, strict=True)]
    hero, villain = xs, [-x + e for x, e in zip(xs, noise, strict=True)]
    mh, mv = sum(hero) / len(hero), sum(villain) / len(villain)
    cov = sum((a - mh) * (b - mv) for a, b in zip(hero, villain, strict=True))
    r = cov / math.sqrt(sum((a - mh) ** 2 for a in hero) * sum((b - mv) ** 2 for b in villain))
    [found] = opposed_roles(SLOTS, rows)
    assert (found.first, found.second) == ("hero", "villain")
    assert found.r == pytest.approx(r, abs=1e-12) and r < -0.9
    z = math.atanh(r) * math.sqrt(len(rows) - 3)
    assert found.p == pytest.approx(statistics.NormalDist().cdf(z))
    assert found.episodes == len(rows)
    # Too few episodes, roles that rise together, or a role that never varies: nothing is named.
    assert opposed_roles(SLOTS, rows[: MIN_EPISODES - 1]) == []
    assert opposed_roles(SLOTS, [[x, 0.0, x + e] for x, e in zip(xs, noise, strict=True)]) == []
    assert opposed_roles(SLOTS, [[x, 0.0, 1.0] for x in xs]) == []
    # A weak negative correlation is not named: r = -0.1 over 25 episodes is p ~ 0.32, above 0.01.
    weak = [[x, 0.0, (-0.1 * x) + (3.0 if i % 2 else -3.0)] for i, x in enumerate(xs)]
    assert opposed_roles(SLOTS, weak) == []


def test_team_run_records_the_team_and_splits_the_returns(runs: dict[str, Path]) -> None:
    team0, plain = runs["team0"], runs["plain"]
    assert 'team = ["hero"]' in (team0 / "config.toml").read_text()
    assert 'team = ["hero"]' in (runs["team1"] / "config.toml").read_text()  # --team heroes recorded as the role
    assert "team =" not in (plain / "config.toml").read_text()  # a run without --team: the config it always wrote
    assert json.loads((team0 / "team.json").read_text())["team_roles"] == ["hero"]
    assert "team_roles" not in json.loads((plain / "team.json").read_text())
    df = pd.read_csv(team0 / "episodes.csv")
    assert list(df.columns[:6]) == ["episode", "copy", "env_steps", "length", "team_return", "opponent_return"]
    np.testing.assert_allclose(df["team_return"], df["return_hero_0"] + df["return_hero_1"])
    np.testing.assert_allclose(df["opponent_return"], df["return_villain_0"])
    np.testing.assert_allclose(df["opponent_return"], -df["team_return"])  # zero-sum, by the game's rule
    assert df["team_return"].std() > 0
    flat = pd.read_csv(plain / "episodes.csv")
    assert "opponent_return" not in flat.columns
    assert (flat["team_return"] == 0).all()  # every agent summed: the sides cancel


def test_show_names_the_team_or_the_opposed_roles(capsys: pytest.CaptureFixture[str], runs: dict[str, Path]) -> None:
    code, out, _ = rpt_in_process(capsys, "show", str(runs["team0"]))
    assert code == 0
    assert "  team        hero (opponents: villain, reported apart as opponent_return)" in out
    assert "(the opponents', over the same episodes)" in out
    code, out, _ = rpt_in_process(capsys, "show", str(runs["plain"]))
    assert code == 0
    line = next(x for x in out.splitlines() if x.startswith("  team "))
    assert "the returns of hero and villain (r = -1.00 over 100 episodes" in line
    assert "train with --team ROLE" in line


def test_cooperative_game_is_not_named(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """Negative control: the convention game pays both agents alike (r = +1), and HeMAC's scripted teams' roles
    do not move against each other either."""
    code, _, err = rpt_in_process(capsys, "train", "--env", CONVENTION, "--timesteps", "200", "--num-envs", "2",
                                  "--out", str(tmp_path / "conv"))  # fmt: skip
    assert code == 0, err
    code, out, _ = rpt_in_process(capsys, "show", str(tmp_path / "conv"))
    assert code == 0 and "  team " not in out
    df = selfplay(
        scripted_team("greedy", scenario_env("simple_fleet_2q2o", {"max_cycles": 150})), 30, seed=0, num_envs=30
    )
    cols = [c for c in df.columns if c.startswith("return_")]
    slots = [c.removeprefix("return_") for c in cols]
    assert opposed_roles(slots, df[cols].to_numpy(float).tolist()) == []


def test_evaluations_count_the_team_and_swap_only_its_slots(runs: dict[str, Path]) -> None:
    team = load_team(runs["team0"])
    assert team.team_roles == ("hero",) and team.team_slots == [0, 1] and team.opponent_slots == [2]
    df = selfplay(team, 30, seed=0, num_envs=7)
    np.testing.assert_allclose(df["team_return"], df["return_hero_0"] + df["return_hero_1"])
    np.testing.assert_allclose(df["opponent_return"], df["return_villain_0"])
    partner = load_team(runs["team1"])
    z = zsc(team, partner, 60, seed=0)
    assert set(z["swapped_slot"]) == {"hero_0", "hero_1"}  # never the villain's
    np.testing.assert_allclose(z["opponent_return"], -z["team_return"])
    x = crossplay_pair(team, partner, 10, seed=0)
    assert list(dict.fromkeys(x["swapped_slot"])) == ["hero_0", "hero_1"] and len(x) == 20
    with pytest.raises(RptError, match=r"--slots villains: villain is an opponent of the team \(hero\).*: all, heroes"):
        zsc(team, partner, 10, seed=0, slots="villains")
    # A scripted baseline counts the runs' team as the report plays it (the report sets its team_roles).
    base = scripted_team("random", team.env)
    base.team_roles = team.team_roles
    b = selfplay(base, 30, seed=0)
    np.testing.assert_allclose(b["team_return"], b["return_hero_0"] + b["return_hero_1"])
    np.testing.assert_allclose(b["opponent_return"], -b["team_return"])
    plain = load_team(runs["plain"])
    assert plain.team_slots == [0, 1, 2] and "opponent_return" not in selfplay(plain, 5).columns
    assert set(zsc(plain, partner, 60, seed=0)["swapped_slot"]) == set(SLOTS)


def test_cli_team_bad_input_and_report(
    capsys: pytest.CaptureFixture[str], runs: dict[str, Path], tmp_path: Path
) -> None:
    code, _, err = rpt_in_process(capsys, "train", "--env", GAME, "--team", "hera", "--timesteps", "40",
                                  "--out", str(tmp_path / "x"))  # fmt: skip
    assert code != 0 and err.strip().splitlines() == [
        "error: unknown --team role 'hera'; did you mean 'hero'? the game's roles: hero, villain"
    ]
    assert not (tmp_path / "x").exists()
    code, _, err = rpt_in_process(capsys, "train", "--env", GAME, "--team", "hero,villain", "--timesteps", "40",
                                  "--out", str(tmp_path / "x"))  # fmt: skip
    assert code != 0 and len(err.strip().splitlines()) == 1 and "names every role" in err
    # Evaluations of the team runs, then a report: the team named, the opponents' return apart.
    for name in ("team0", "team1"):
        code, out, err = rpt_in_process(capsys, "eval", str(runs[name]), "--episodes", "20")
        assert code == 0, err
        assert "opponents' return" in out  # the printed table has the opponents' row
    team0 = tmp_path / "team0"
    shutil.copytree(runs["team0"], team0)
    code, _, err = rpt_in_process(capsys, "zsc", str(team0), "--partner", "scripted:random", "--episodes", "5")
    assert code == 0, err
    code, out, err = rpt_in_process(capsys, "report", str(team0), str(runs["team1"]), "--no-baselines",
                                    "--out", str(tmp_path / "rep"))  # fmt: skip
    assert code == 0, err
    # ZSC of a team run swaps the team's slots alone, and says so.
    assert "ZSC (scripted:random, all team slots)" in out and "all slots" not in out
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "## Team and opponents" in md and "Team: hero (opponents: villain" in md
    header = next(line for line in md.splitlines() if "opponent_return" in line and line.startswith("|"))
    assert "team_return" in header and "label" in header
    # A report of runs that count the team return differently is refused in one line.
    plain = tmp_path / "plain"
    shutil.copytree(runs["plain"], plain)
    code, _, err = rpt_in_process(capsys, "eval", str(plain), "--episodes", "1")  # one episode: no interval
    assert code == 0, err
    code, _, err = rpt_in_process(capsys, "report", str(runs["team0"]), str(plain), "--out", str(tmp_path / "r2"))
    assert code != 0 and len(err.strip().splitlines()) == 1
    assert "counts the team return of every agent" in err and "of hero" in err
    # Without --team, the report states that the sides' returns cancel.
    code, out, err = rpt_in_process(capsys, "report", str(plain), "--no-baselines", "--out", str(tmp_path / "r3"))
    assert code == 0, err
    assert "episodes 1" in out and "nan" not in out  # the printed summary says "—", as crossplay does
    assert out.startswith("report of 1 run, 1 condition -> ")
    md = (tmp_path / "r3" / "report.md").read_text()
    assert "## Sides" in md and "- plain: hero and villain (r = -1.00" in md


def test_a_vanishing_p_value_is_a_bound_not_zero() -> None:
    assert Opposition("hero", "villain", -1.0, 100, 0.0).text().endswith("(r = -1.00 over 100 episodes, p < 1e-15)")
    assert Opposition("hero", "villain", -0.57, 100, 8e-11).text().endswith("p = 8e-11)")
