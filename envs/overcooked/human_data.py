"""The 2019 human-human games that the ``overcooked-ai`` 1.1.0 package ships (Carroll et al. 2019), read into the
package's states and actions.

``clean_train_trials.pickle`` and ``clean_test_trials.pickle`` hold one row per step of a game: the state in the
2019 format (a Python literal), the joint action and the reward. A game is one worker's round on a layout
(about 1,200 steps, 180 s at the game's speed); each step's ``next_state`` is the next row's ``state``. Layouts
go by their 2019 names, two of which the package has renamed (:data:`LAYOUTS_2019`).

The 2019 state format differs from the package's in its soups: ``{'name': 'soup', 'state': ['onion', n, t]}``
is a pot (or a dish) holding ``n`` onions that has cooked for ``t`` steps. A soup of fewer than three cooks not
(``t`` is 0); three onions start cooking at once (see :mod:`envs.overcooked.game`).
"""

from __future__ import annotations

import ast
import importlib.resources
from collections.abc import Iterator
from dataclasses import dataclass
from functools import cache
from typing import Any

from envs.overcooked.game import actions, kitchen, package
from rpt_cli.errors import RptError

#: The 2019 names of the layouts in the human data -> the package's names for them.
LAYOUTS_2019 = {
    "cramped_room": "cramped_room",
    "asymmetric_advantages": "asymmetric_advantages",
    "coordination_ring": "coordination_ring",
    "random0": "forced_coordination",
    "random3": "counter_circuit_o_1order",
}
SPLITS = ("train", "test")
#: Steps a three-onion soup cooks: the 2019 game's, and the package's default.
COOK_TIME = 20


@dataclass
class Game:
    """One human-human game: its layout (the package's name), who played it and its steps."""

    layout: str
    worker: int
    states: list[dict[str, Any]]
    """Every state in the 2019 format, the one after the last action included (``len(joint_actions) + 1``)."""
    joint_actions: list[tuple[Any, Any]]
    """Each step's joint action, as the package's actions."""
    rewards: list[float]


@cache
def trials(split: str) -> Any:
    """The shipped human data of a split (``train`` or ``test``) as the package stores it: a pandas DataFrame, one
    row per step (read once; not to be changed in place)."""
    import pandas as pd

    if split not in SPLITS:
        raise RptError(f"unknown human-data split '{split}'; choices: {', '.join(SPLITS)}")
    package()
    path = importlib.resources.files("overcooked_ai_py") / "data" / "human_data" / f"clean_{split}_trials.pickle"
    return pd.read_pickle(str(path))


def games(layout: str, split: str) -> list[Game]:
    """The human games of ``layout`` (the package's name, or its 2019 one) in ``split``, by worker."""
    names = {**LAYOUTS_2019, **{v: v for v in LAYOUTS_2019.values()}}
    if layout not in names:
        raise RptError(f"no human data for layout '{layout}'; layouts with data: {', '.join(LAYOUTS_2019.values())}")
    name = names[layout]
    old = next(k for k, v in LAYOUTS_2019.items() if v == name)
    df = trials(split)
    rows = df[df["layout_name"] == old]
    out = []
    for worker, steps in rows.groupby("workerid_num", sort=True):
        steps = steps.sort_values("cur_gameloop")
        states = [ast.literal_eval(s) for s in steps["state"]]
        states.append(ast.literal_eval(steps["next_state"].iloc[-1]))
        joint = [joint_action_from_2019(ast.literal_eval(a)) for a in steps["joint_action"]]
        out.append(Game(name, int(worker), states, joint, [float(r) for r in steps["reward"]]))
    return out


def action_from_2019(action: Any) -> Any:
    """A 2019 action (a ``[dx, dy]`` move or ``'INTERACT'``) as the package's."""
    if isinstance(action, str):
        if action.upper() != "INTERACT":
            raise ValueError(f"unknown 2019 action {action!r}")
        return actions()[5]
    move = tuple(int(v) for v in action)
    for a in actions()[:5]:
        if a == move:
            return a
    raise ValueError(f"unknown 2019 move {action!r}")


def joint_action_from_2019(joint: Any) -> tuple[Any, Any]:
    first, second = joint
    return action_from_2019(first), action_from_2019(second)


def _object(mdp_module: Any, d: dict[str, Any]) -> Any:
    pos = tuple(d["position"])
    if d["name"] != "soup":
        return mdp_module.ObjectState(d["name"], pos)
    ingredient, n, ticks = d["state"]
    parts = [mdp_module.ObjectState(ingredient, pos) for _ in range(int(n))]
    # The 2019 game's clock of a ready soup runs on past its cook time; the package's stops there (ready either way).
    cooking = min(int(ticks), COOK_TIME) if int(n) == mdp_module.Recipe.MAX_NUM_INGREDIENTS else -1
    return mdp_module.SoupState(pos, parts, cooking_tick=cooking)


def state_from_2019(d: dict[str, Any], timestep: int = 0) -> Any:
    """A 2019 state dict as the package's ``OvercookedState`` (one order: the onion soup every layout asks)."""
    m = package()
    players = []
    for p in d["players"]:
        held = p.get("held_object")
        players.append(m.PlayerState(tuple(p["position"]), tuple(p["orientation"]), _object(m, held) if held else None))
    objects = {tuple(o["position"]): _object(m, o) for o in d["objects"].values()}
    orders = [{"ingredients": ["onion"] * m.Recipe.MAX_NUM_INGREDIENTS}]
    return m.OvercookedState(players, objects, all_orders=orders, timestep=timestep)


def logged_cooking_starts(game: Game) -> Iterator[int]:
    """The steps of ``game`` at which a pot began cooking, as its logged states show: a pot holding fewer than
    three onions (or nothing) before the step, and three onions after it (a soup set down on a counter is no
    start)."""
    pots = {tuple(p) for p in kitchen(game.layout).get_pot_locations()}
    for t in range(len(game.joint_actions)):
        before, after = game.states[t]["objects"], game.states[t + 1]["objects"]
        for obj in after.values():
            pos = tuple(obj["position"])
            if pos not in pots or obj["name"] != "soup" or int(obj["state"][1]) < 3:
                continue
            prior = before.get(f"{pos[0]},{pos[1]}")
            if prior is None or int(prior["state"][1]) < 3:
                yield t


def replay_starts(game: Game, old_dynamics: bool = True) -> list[int]:
    """The steps at which a pot began cooking when each step is played by the game's rules from its logged
    state (:func:`envs.overcooked.game.step`): one step at a time, so one step's difference does not carry on."""
    from envs.overcooked.game import step

    mdp = kitchen(game.layout)
    starts = []
    for t, joint in enumerate(game.joint_actions):
        _, infos = step(mdp, state_from_2019(game.states[t], t), joint, old_dynamics)
        starts += [t] * len(infos["cooking_starts"])
    return starts
