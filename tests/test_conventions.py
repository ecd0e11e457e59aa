"""The positive-control games of ``envs/conventions.py``: their payoff tables worked by hand (every lever pair,
every state/token/act), seeding, PettingZoo's Parallel API checker, rpt's replay of an episode from its seed and
actions, and both games usable as ``--scenario NAME`` and ``--env module:factory`` through ``rpt train``."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
from conftest import load_script, rpt_in_process
from pettingzoo.test import parallel_api_test

from envs.conventions import LeverGame, LewisGame, lever_game, lewis_game
from rpt_cli.errors import RptError
from rpt_cli.runfolder import run_env
from rpt_cli.vecenv import EnvSpec, ParallelVecEnv, scenario_env

# ---------------------------------------------------------------- payoffs by hand


def _lever(left: int, right: int) -> tuple[float, float]:
    env = LeverGame()
    env.reset(seed=0)
    _, rew, term, trunc, _ = env.step({"left_0": left, "right_0": right})
    assert term == {"left_0": True, "right_0": True} and trunc == {"left_0": False, "right_0": False}
    assert env.agents == []  # one step per episode
    return rew["left_0"], rew["right_0"]


def test_every_lever_pair_pays_as_the_table_says() -> None:
    # Hu et al. 2020: the same lever pays both players 1.0 for levers 0-8 and 0.9 for lever 9; any mismatch 0.
    for left in range(10):
        for right in range(10):
            expected = (1.0 if left < 9 else 0.9) if left == right else 0.0
            assert _lever(left, right) == (expected, expected), (left, right)


def test_the_lever_observation_is_constant() -> None:
    env = LeverGame()
    first, _ = env.reset(seed=1)
    assert all(np.array_equal(o, [1.0]) for o in first.values())
    after, *_ = env.step({"left_0": 3, "right_0": 4})
    second, _ = env.reset(seed=2)
    assert all(np.array_equal(o, [1.0]) for o in (*after.values(), *second.values()))


def _seed_with_state(state: int) -> int:
    """The smallest episode seed whose Lewis state is ``state``."""
    for seed in range(100):
        env = LewisGame()
        env.reset(seed=seed)
        if env.state == state:
            return seed
    raise AssertionError(f"no seed below 100 draws state {state}")


def test_every_state_token_act_pays_as_the_table_says() -> None:
    for state in range(3):
        seed = _seed_with_state(state)
        for token in range(3):
            for act in range(3):
                env = LewisGame()
                obs, _ = env.reset(seed=seed)
                assert obs["sender_0"].tolist() == [float(state == i) for i in range(3)] + [0.0]
                assert obs["receiver_0"].tolist() == [0.0, 0.0, 0.0, 0.0]  # no token yet
                # Step 1: the sender's token; the receiver's action (here the act, to show it is ignored).
                obs, rew, term, _, _ = env.step({"sender_0": token, "receiver_0": act})
                assert rew == {"sender_0": 0.0, "receiver_0": 0.0} and not any(term.values())
                assert obs["receiver_0"].tolist() == [float(token == i) for i in range(3)] + [1.0]
                assert obs["sender_0"].tolist() == [float(state == i) for i in range(3)] + [1.0]
                # Step 2: the receiver's act; the sender's action (the token again) is ignored.
                _, rew, term, trunc, _ = env.step({"sender_0": (token + 1) % 3, "receiver_0": act})
                paid = 1.0 if act == state else 0.0
                assert rew == {"sender_0": paid, "receiver_0": paid}, (state, token, act)
                assert all(term.values()) and not any(trunc.values()) and env.agents == []


def test_out_of_space_and_missing_actions_are_refused() -> None:
    env = LeverGame()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="outside Discrete"):
        env.step({"left_0": 10, "right_0": 0})
    with pytest.raises(ValueError, match="no action for agent 'right_0'"):
        env.step({"left_0": 0})
    env.step({"left_0": 0, "right_0": 0})
    with pytest.raises(ValueError, match="finished episode"):
        env.step({"left_0": 0, "right_0": 0})


# ---------------------------------------------------------------- seeding and the API


def _states(seed: int, episodes: int) -> list[int]:
    env = LewisGame()
    env.reset(seed=seed)
    states = [env.state]
    for _ in range(episodes - 1):
        env.reset()  # seedless: continues the seeded stream
        states.append(env.state)
    return states


def test_lewis_states_are_a_function_of_the_seed() -> None:
    assert _states(7, 50) == _states(7, 50)
    assert _states(7, 50) != _states(8, 50)
    assert set(_states(7, 50)) == {0, 1, 2}
    assert [s for seed in range(30) for s in _states(seed, 1)] == [s for seed in range(30) for s in _states(seed, 1)]


@pytest.mark.parametrize("factory", [lever_game, lewis_game], ids=["lever", "lewis"])
def test_parallel_api(factory: object) -> None:
    parallel_api_test(factory(), num_cycles=200)  # type: ignore[operator]


@pytest.mark.parametrize("factory", ["envs.conventions:lever_game", "envs.conventions:lewis_game"])
def test_rpt_replays_a_mid_episode_checkpoint(factory: str) -> None:
    # rpt's checkpoint of an --env copy is its reset seed and the actions since; restoring replays them.
    vec = EnvSpec(factory=factory).make(3)
    assert isinstance(vec, ParallelVecEnv)
    vec.reset(seed=5)
    gen = np.random.default_rng(0)
    for _ in range(3):
        vec.step([gen.integers(sp.n, size=3) for sp in vec.action_spaces])  # type: ignore[attr-defined]
    state = vec.get_state()
    again = EnvSpec(factory=factory).make(3)
    rows = again.set_state(state)
    assert all(np.array_equal(a, b) for a, b in zip(rows, vec._rows(vec._last), strict=True))


# ---------------------------------------------------------------- --scenario and --env


def test_scenario_names_resolve_to_the_factories() -> None:
    assert scenario_env("lever_game") == EnvSpec(factory="envs.conventions:lever_game")
    assert scenario_env("lewis_game").slots == ["sender_0", "receiver_0"]
    assert scenario_env("simple_fleet_2q2o").is_hemac
    with pytest.raises(RptError, match="unknown scenario 'lever_gme'; did you mean 'lever_game'"):
        scenario_env("lever_gme")
    with pytest.raises(RptError, match="takes no \\[scenario\\] overrides"):
        scenario_env("lever_game", {"n_drones": 3})


@pytest.mark.parametrize(
    ("how", "slots"),
    [
        (("--scenario", "lever_game"), ["left_0", "right_0"]),
        (("--env", "envs.conventions:lever_game"), ["left_0", "right_0"]),
        (("--scenario", "lewis_game"), ["sender_0", "receiver_0"]),
        (("--env", "envs.conventions:lewis_game"), ["sender_0", "receiver_0"]),
    ],
    ids=["lever-scenario", "lever-env", "lewis-scenario", "lewis-env"],
)
def test_rpt_train_plays_the_game(
    how: tuple[str, str], slots: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    args = ("train", *how, "--method", "ippo", "--timesteps", "200", "--num-envs", "4", "--out", str(out))
    code, _, err = rpt_in_process(capsys, *args, "--learner-processes", "0")
    assert code == 0, err
    assert json.loads((out / "team.json").read_text())["slots"] == slots
    train = tomllib.loads((out / "config.toml").read_text())["train"]
    game = "lever_game" if slots[0] == "left_0" else "lewis_game"
    assert train["env"] == f"envs.conventions:{game}"  # every command that loads the run plays the factory
    assert run_env(out)[0] == EnvSpec(factory=f"envs.conventions:{game}")


def test_rpt_train_refuses_an_unknown_scenario_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = rpt_in_process(capsys, "train", "--scenario", "levers", "--out", str(tmp_path / "x"))
    assert code != 0
    assert err.strip().count("\n") == 0 and "lever_game" in err and "simple_fleet_2q2o" in err


def test_rpt_render_refuses_the_games_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = rpt_in_process(capsys, "render", "--scenario", "lever_game", "--out", str(tmp_path / "a.gif"))
    assert code != 0 and err.strip().count("\n") == 0 and "cannot be rendered" in err


def _lever_choices_script() -> ModuleType:
    return load_script(Path(__file__).resolve().parents[1] / "experiments" / "lever_choices.py", "lever_choices")


def test_agreement_bound_by_hand() -> None:
    # Five runs on five different levers: with nine equally likely levers that happens with probability
    # 1 * 8/9 * 7/9 * 6/9 * 5/9 = 0.256; it falls to 5 % (one-sided) where P(two agree) = a solves
    # (1 - a)(1 - 2a)(1 - 3a)(1 - 4a) = 0.05: a = 0.1913 (at 0.19: 0.81 * 0.62 * 0.43 * 0.24 = 0.0518).
    lc = _lever_choices_script()
    assert lc.all_distinct_probability(5, 1 / 9) == pytest.approx(15120 / 59049)
    bound = lc.agreement_bound(5)
    assert bound == pytest.approx(0.19127, abs=1e-4)
    assert lc.all_distinct_probability(5, bound) == pytest.approx(0.05)
    assert lc.agreement_bound(2) == pytest.approx(0.95)  # two different levers: 1 - a >= 0.05
    assert lc.agreement_bound(1) == 1.0


def test_the_games_declare_their_return_bounds() -> None:
    from rpt_cli.vecenv import EnvSpec, declared_return_bounds

    for factory in ("envs.conventions:lever_game", "envs.conventions:lewis_game"):
        spec = EnvSpec(factory=factory)
        assert spec.return_bounds == (0.0, 1.0)
        assert spec.team_return_bounds() == (0.0, 2.0)  # two players, each 0..1
        assert spec.team_return_bounds(("left",) if "lever" in factory else ("sender",)) == (0.0, 1.0)
    game = LeverGame()
    game.metadata = {**game.metadata, "return_bounds": (1.0, 0.0)}
    with pytest.raises(RptError, match=r"metadata\['return_bounds'\] = \(1.0, 0.0\) is invalid; declare two finite"):
        declared_return_bounds(game, "my:env")
