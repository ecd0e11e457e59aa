"""Overcooked's 2019 cooking rule against the 2019 human games: every logged step replayed one step at a time from
its logged state gives the logged next state, cooking starts included; the package's own rule does not."""

from __future__ import annotations

import pytest

from envs.overcooked import human_data as hd
from envs.overcooked.game import ACTION_NAMES, actions, kitchen, step
from rpt_cli.errors import RptError


def _replay(game: hd.Game, old_dynamics: bool = True) -> tuple[int, list[int]]:
    """(steps whose next state differs from the logged one, the steps at which a pot began cooking)."""
    mdp = kitchen(game.layout)
    wrong, starts = 0, []
    for t, joint in enumerate(game.joint_actions):
        ours, infos = step(mdp, hd.state_from_2019(game.states[t], t), joint, old_dynamics)
        wrong += ours != hd.state_from_2019(game.states[t + 1], t + 1)
        starts += [t] * len(infos["cooking_starts"])
    return wrong, starts


def test_the_2019_rule_replays_every_step_of_cramped_rooms_human_games() -> None:
    games = hd.games("cramped_room", "train")
    assert len(games) == 8 and sum(len(g.joint_actions) for g in games) == 9564
    logged = new_rule = 0
    for game in games:
        wrong, starts = _replay(game)
        assert wrong == 0, game.worker
        assert starts == list(hd.logged_cooking_starts(game)), game.worker
        logged += len(starts)
        new_rule += len(_replay(game, old_dynamics=False)[1])
    # 142 pots began cooking; under the package's rule (INTERACT with empty hands starts a pot) only 10 of them do.
    assert logged == 142 and new_rule == 10


@pytest.mark.parametrize("layout", ["asymmetric_advantages", "coordination_ring", "random0", "random3"])
def test_the_other_layouts_first_human_game_replays_too(layout: str) -> None:
    game = hd.games(layout, "test")[0]
    assert game.layout == hd.LAYOUTS_2019[layout]
    wrong, starts = _replay(game)
    assert wrong == 0 and starts == list(hd.logged_cooking_starts(game)) and starts


def test_2019_states_and_actions_by_hand() -> None:
    state = hd.state_from_2019({
        "players": [
            {"position": [1, 2], "orientation": [0, -1], "held_object": {"name": "soup", "position": [1, 2],
                                                                        "state": ["onion", 3, 24]}},
            {"position": [3, 1], "orientation": [1, 0]},
        ],
        "objects": {"2,0": {"name": "soup", "position": [2, 0], "state": ["onion", 2, 0]}},
        "order_list": ["onion"], "pot_explosion": False,
    })  # fmt: skip
    held = state.players[0].held_object
    assert held.is_ready and held.ingredients == ["onion"] * 3 and held.to_dict()["cooking_tick"] == 20
    pot = state.get_object((2, 0))
    assert pot.is_idle and pot.ingredients == ["onion", "onion"] and state.players[1].held_object is None
    assert [hd.action_from_2019(a) for a in ([0, -1], [0, 1], [1, 0], [-1, 0], [0, 0], "INTERACT")] == actions()
    assert ACTION_NAMES[actions().index((1, 0))] == "east"


def test_unknown_layouts_and_splits_are_refused_in_one_line() -> None:
    with pytest.raises(RptError, match=r"unknown Overcooked layout 'cramped_rom'; did you mean 'cramped_room'\?"):
        kitchen("cramped_rom")
    with pytest.raises(RptError, match=r"no human data for layout 'large_room'; layouts with data: cramped_room, "):
        hd.games("large_room", "train")
    with pytest.raises(RptError, match=r"unknown human-data split 'dev'; choices: train, test"):
        hd.trials("dev")


def test_the_game_is_read_without_the_packages_init_and_a_missing_package_is_named(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The package's __init__ (which imports gym to register an env) never runs; without the package, one line
    says how to install it."""
    import sys

    from envs.overcooked import game

    game.package()
    assert "register" not in vars(sys.modules["overcooked_ai_py"])
    monkeypatch.setattr(game.importlib.util, "find_spec", lambda name: None)
    with pytest.raises(RptError, match=r"^Overcooked needs the overcooked-ai package; install it with: pip install "
                       r"--no-deps overcooked-ai==1\.1\.0$"):  # fmt: skip
        game.package.__wrapped__()
