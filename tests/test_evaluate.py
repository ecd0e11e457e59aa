"""Evaluation oracles: episode seeds shared by every method, the ZSC swap (exactly one slot per episode, the one
recorded), the cross-play matrix (its diagonal is self-play), repeatability, and the loading errors."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from oracles.hemac_episodes import run_team_episodes

from envs.hemac.config import make_config
from envs.hemac.core import end_reason_name
from envs.hemac.scripted import scripted_slot
from rpt_cli.config import load_train_config
from rpt_cli.crossplay import run_crossplay
from rpt_cli.errors import RptError
from rpt_cli.evaluate import (
    crossplay_pair,
    load_team,
    resolve_partner,
    scripted_team,
    selfplay,
    swap_candidates,
    zsc,
    zsc_swaps,
)
from rpt_cli.team import Team
from rpt_cli.train import run
from rpt_cli.vecenv import EnvSpec, slot_role

SCENARIO = make_config("simple_fleet_2q2o")
ENV = EnvSpec(scenario=SCENARIO)


class _Greedy:
    """A learner's most likely actions as an actor of the oracle runner."""

    def __init__(self, policy: object) -> None:
        self.policy = policy

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.asarray(self.policy.predict(obs, deterministic=True))  # type: ignore[attr-defined]


def _oracle_actors(team: Team, seed: int) -> list[object]:
    """One actor per slot for the oracle runner, seeded as evaluation seeds them (scripted policies from the
    scripted baselines' seeds)."""
    out: list[object] = []
    for k, slot in enumerate(team.slots):
        m = team.target(k)
        if m.trained:
            out.append(_Greedy(m.policy))
        else:
            name = m.policy.policy.name  # type: ignore[attr-defined]
            out.append(scripted_slot(SCENARIO, name, slot_role(slot), int(slot.rsplit("_", 1)[1]), seed))
    return out


def _oracle(host: Team, guest: Team | None, choice: np.ndarray, seeds: list[int], seed: int) -> object:
    own = _oracle_actors(host, seed)
    slot_actors = [[a] for a in own] if guest is None else [[a, b] for a, b in zip(own, _oracle_actors(guest, 0),
                                                                                  strict=True)]  # fmt: skip
    return run_team_episodes(SCENARIO, slot_actors, None if guest is None else choice, seeds, num_envs=64)


def _same_episodes(df: object, ref: object) -> None:
    assert np.array_equal(df["team_return"].to_numpy(), np.round(ref.team_return, 6))  # type: ignore[index, attr-defined]
    assert np.array_equal(df["length"].to_numpy(), ref.length)  # type: ignore[index, attr-defined]
    assert np.array_equal(df["captures"].to_numpy(), ref.captures)  # type: ignore[index, attr-defined]
    assert list(df["end_reason"]) == [end_reason_name(int(r)) for r in ref.end_reason]  # type: ignore[index, attr-defined]
    for k, slot in enumerate(SCENARIO.agents):
        assert np.array_equal(df[f"return_{slot}"].to_numpy(), np.round(ref.slot_returns[:, k], 6))  # type: ignore[index, attr-defined]


def test_the_one_loop_equals_the_old_episode_runner(runs: dict[str, Path]) -> None:
    """Self-play, ZSC and cross-play played through the rollout loop equal, episode for episode, the HeMAC episode
    runner evaluation used before (``tests/oracles``), with deterministic policies on fixed seeds. 70 episodes on
    64 copies: copies finish, restart on the next seed and go idle in between."""
    ippo, shared, ddqn, ippo1 = (load_team(runs[k]) for k in ("ippo", "shared", "ddqn", "ippo1"))
    seeds = list(range(100, 170))
    for team in (ippo, shared, ddqn, scripted_team("greedy", ENV)):
        df = selfplay(team, 70, seed=100, deterministic=True)
        _same_episodes(df, _oracle(team, None, np.zeros((70, 4), np.int64), seeds, 100))
    for team in (ippo, shared, scripted_team("greedy", ENV)):
        df = zsc(team, ddqn, 70, seed=100, deterministic=True)
        choice = np.zeros((70, 4), np.int64)
        choice[np.arange(70), [SCENARIO.agents.index(s) for s in df["swapped_slot"]]] = 1
        _same_episodes(df, _oracle(team, ddqn, choice, seeds, 100))
    df = crossplay_pair(ippo, ippo1, 20, seed=7, deterministic=True)
    choice = np.zeros((80, 4), np.int64)
    for k in range(4):
        choice[20 * k : 20 * (k + 1), k] = 1
    _same_episodes(df, _oracle(ippo, ippo1, choice, list(range(7, 27)) * 4, 7))


def _train(root: Path, method: str, seed: int = 0, timesteps: int = 600, **kw: object) -> Path:
    out = root / f"{method.replace(':', '-')}_seed{seed}"
    cfg = load_train_config(None, {"method": method, "timesteps": timesteps, "num_envs": 4, "seed": seed,
                                   "out": out, **kw})  # fmt: skip
    run(cfg, progress=False)
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("runs")
    return {
        "ippo": _train(root, "ippo"),
        "ippo1": _train(root, "ippo", seed=1),
        "ddqn": _train(root, "ddqn", timesteps=1500, checkpoint_every=1000),
        "shared": _train(root, "shared-ppo"),
    }


def test_selfplay_is_repeatable_and_seeded(runs: dict[str, Path]) -> None:
    team = load_team(runs["ippo"])
    a = selfplay(team, 6, seed=10)
    b = selfplay(load_team(runs["ippo"]), 6, seed=10)
    c = selfplay(team, 6, seed=11)
    assert a.equals(b)
    assert list(a["episode_seed"]) == list(range(10, 16))
    # Episode j is seeded seed + j: with the most likely actions, shifting the seed shifts the episodes.
    d1 = selfplay(team, 6, seed=10, deterministic=True)
    d2 = selfplay(team, 6, seed=11, deterministic=True)
    assert np.array_equal(d1["team_return"].to_numpy()[1:], d2["team_return"].to_numpy()[:-1])
    assert len(c) == 6


def test_results_do_not_depend_on_batching(runs: dict[str, Path]) -> None:
    team = load_team(runs["ippo"])
    one = selfplay(team, 5, seed=3, deterministic=True, num_envs=1)
    many = selfplay(team, 5, seed=3, deterministic=True, num_envs=64)
    assert one.equals(many)


def test_scripted_team_matches_the_oracle_runner() -> None:
    """Deterministic scripted teams equal the old runner episode for episode; a random team is repeatable, and its
    per-slot returns add up to the team return. (A random team draws differently from the old runner: the loop
    asks a policy for the rows of running episodes only, the old runner for every copy's row.)"""
    for name in ("brake-circle", "greedy"):
        team = scripted_team(name, ENV)
        _same_episodes(
            selfplay(team, 7, seed=20), _oracle(team, None, np.zeros((7, 4), np.int64), list(range(20, 27)), 20)
        )
    got = selfplay(scripted_team("random", ENV), 30, seed=20, num_envs=8)
    assert got.equals(selfplay(scripted_team("random", ENV), 30, seed=20, num_envs=8))
    slot_sum = got[[f"return_{s}" for s in SCENARIO.agents]].sum(axis=1)
    assert np.allclose(slot_sum, got["team_return"], atol=1e-4)


def test_every_method_meets_the_same_episodes(runs: dict[str, Path]) -> None:
    frames = [selfplay(load_team(runs[k]), 8, seed=5) for k in ("ippo", "ddqn", "shared")]
    frames.append(selfplay(scripted_team("greedy", ENV), 8, seed=5))
    for df in frames:
        assert list(df["episode_seed"]) == list(range(5, 13))
    partner = load_team(runs["ddqn"])
    swaps = [list(zsc(load_team(runs[k]), partner, 8, seed=5)["swapped_slot"]) for k in ("ippo", "shared")]
    assert swaps[0] == swaps[1]


def test_zsc_swaps_exactly_the_recorded_slot() -> None:
    """Oracle: each ZSC episode equals that one episode played with only the recorded slot taken by the partner
    (deterministic scripted policies, so any extra or missing swap changes the result)."""
    host, guest = scripted_team("brake-circle", ENV), scripted_team("greedy", ENV)
    df = zsc(host, guest, 24, seed=40)
    assert set(df["swapped_slot"]) == set(SCENARIO.agents)  # all four slots occur in 24 episodes
    own, theirs = _oracle_actors(host, 0), _oracle_actors(guest, 0)
    for row in df.itertuples():
        k = SCENARIO.agents.index(row.swapped_slot)
        choice = np.zeros((1, SCENARIO.n_agents), np.int64)
        choice[0, k] = 1
        ref = run_team_episodes(SCENARIO, [[a, b] for a, b in zip(own, theirs, strict=True)], choice,
                                [row.episode_seed])  # fmt: skip
        assert row.team_return == pytest.approx(ref.team_return[0], abs=1e-6)
        assert row.length == ref.length[0]
    # ...and it is not self-play of either team.
    assert not np.allclose(df["team_return"], selfplay(host, 24, seed=40)["team_return"])


def test_swap_draws() -> None:
    team = scripted_team("random", ENV)
    s = zsc_swaps(0, 4000, swap_candidates(team, "all"))
    counts = np.bincount(s, minlength=4)
    assert counts.min() > 900  # uniform over the 4 slots
    assert np.array_equal(s, zsc_swaps(0, 4000, [0, 1, 2, 3]))
    assert not np.array_equal(s, zsc_swaps(1, 4000, [0, 1, 2, 3]))
    drones = zsc_swaps(0, 200, swap_candidates(team, "drones"))
    assert set(drones) == {2, 3}  # agent order: observer_0, observer_1, drone_0, drone_1
    assert set(zsc_swaps(0, 200, swap_candidates(team, "observers"))) == {0, 1}
    with pytest.raises(RptError, match="did you mean 'drones'"):
        swap_candidates(team, "drone")


def test_zsc_slots_option(runs: dict[str, Path]) -> None:
    df = zsc(load_team(runs["ippo"]), load_team(runs["ddqn"]), 20, seed=0, slots="observers")
    assert set(df["swapped_slot"]) <= {"observer_0", "observer_1"}
    assert (df["partner"] == "ddqn").all()


def test_crossplay_pair_and_diagonal(runs: dict[str, Path], tmp_path: Path) -> None:
    host, guest = load_team(runs["ippo"]), load_team(runs["ippo1"])
    df = crossplay_pair(host, guest, 5, seed=2, deterministic=True)
    assert len(df) == 5 * SCENARIO.n_agents
    assert (df.groupby("swapped_slot")["episode_seed"].apply(list) == [list(range(2, 7))] * 4).all()
    out = tmp_path / "xp"
    run_crossplay([runs["ippo"], runs["ippo1"], runs["shared"]], out, episodes=4, seed=2, deterministic=True)
    import pandas as pd

    matrix = pd.read_csv(out / "crossplay_matrix.csv", index_col=0)
    assert matrix.shape == (3, 3)
    assert list(matrix.index) == list(matrix.columns) == ["ippo/s0", "ippo/s1", "shared-ppo/s0"]
    for label, path in zip(matrix.index, [runs["ippo"], runs["ippo1"], runs["shared"]], strict=True):
        sp = selfplay(load_team(path), 4, seed=2, deterministic=True)["team_return"].mean()
        assert matrix.loc[label, label] == pytest.approx(sp)
    # An off-diagonal cell is the mean over slots of the guest-in-slot episodes.
    cells = pd.read_csv(out / "crossplay.csv")
    cell = cells[(cells["host"] == "ippo/s0") & (cells["guest"] == "ippo/s1")]
    assert matrix.loc["ippo/s1", "ippo/s0"] == pytest.approx(cell["mean"].mean())
    episodes = pd.read_csv(out / "crossplay_episodes.csv", keep_default_na=False)
    one = episodes[(episodes["host"] == "ippo/s0") & (episodes["guest"] == "ippo/s1")]
    assert len(one) == 4 * SCENARIO.n_agents
    assert one.groupby("slot")["team_return"].mean().mean() == pytest.approx(cell["mean"].mean())
    split = pd.read_csv(out / "crossplay_split.csv")
    assert set(split["method"]) == {"ippo", "shared-ppo"}
    ippo = split[split["method"] == "ippo"].iloc[0]
    assert ippo["self_play"] == pytest.approx((matrix.iloc[0, 0] + matrix.iloc[1, 1]) / 2)
    assert ippo["cross_play_same_method"] == pytest.approx((matrix.iloc[0, 1] + matrix.iloc[1, 0]) / 2)
    for f in ("crossplay_episodes.csv", "crossplay.md", "crossplay.png", "crossplay.json"):
        assert (out / f).is_file()


def test_crossplay_split_gives_partners_their_own_column(runs: dict[str, Path], tmp_path: Path) -> None:
    """A held-out partner run in the matrix is not one of the "other methods": the split table gives the partners
    a row and a column of their own, and every gap is cross-play minus self-play."""
    import pandas as pd

    three = [runs["ippo"], runs["ippo1"], runs["ddqn"]]
    out = tmp_path / "xp"
    run_crossplay(three, out, episodes=3, seed=2, deterministic=True, partners=[runs["ddqn"]])
    matrix = pd.read_csv(out / "crossplay_matrix.csv", index_col=0)
    split = pd.read_csv(out / "crossplay_split.csv").set_index("method")
    assert list(split.index) == ["ippo", "partners"] and split.loc["partners", "kind"] == "partners"
    ippo = split.loc["ippo"]
    assert np.isnan(ippo["cross_play_other_methods"])  # the only other run is the partner
    with_partner = [matrix.iloc[i, 2] for i in (0, 1)] + [matrix.iloc[2, i] for i in (0, 1)]
    assert ippo["cross_play_partners"] == pytest.approx(np.mean(with_partner))
    assert ippo["partners_minus_self"] == pytest.approx(ippo["cross_play_partners"] - ippo["self_play"])
    assert ippo["same_method_minus_self"] == pytest.approx(ippo["cross_play_same_method"] - ippo["self_play"])
    assert json.loads((out / "crossplay.json").read_text())["partners"] == [matrix.index[2]]
    with pytest.raises(RptError, match="is not one of the cross-play runs"):
        run_crossplay(three[:2], tmp_path / "xp2", episodes=3, seed=2, partners=[runs["ddqn"]])


def test_crossplay_in_parts_writes_the_same_files(
    runs: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Parts played one by one, then the whole from them, write the bytes of the matrix played in one go (sampled
    actions); the whole plays nothing the parts hold, and parts made another way are not used."""
    from rpt_cli import crossplay as xp

    three = [runs["ippo"], runs["ippo1"], runs["shared"]]
    whole, parted = tmp_path / "whole", tmp_path / "parted"
    run_crossplay(three, whole, episodes=3, seed=5)
    for i in (1, 2):
        assert f"part {i}/2" in run_crossplay(three, parted, episodes=3, seed=5, part=(i, 2))
    assert not (parted / "crossplay.json").exists()
    meta = json.loads((parted / "parts" / "part-1-of-2.json").read_text())
    assert meta["hosts"] == ["ippo/s0", "shared-ppo/s0"] and meta["part"] == [1, 2] and meta["episodes"] == 3
    with pytest.raises(RptError, match="exist"):  # a finished part is not overwritten unless forced
        run_crossplay(three, parted, episodes=3, seed=5, part=(2, 2))
    # A table without its sidecar (an interrupted part) is played again; a broken table is not used.
    (parted / "parts" / "part-2-of-2.json").rename(parted / "part-2-of-2.json")
    run_crossplay(three, parted, episodes=3, seed=5, part=(2, 2))
    (parted / "part-2-of-2.json").unlink()
    broken = parted / "parts" / "part-0-of-9"  # read first, and skipped
    broken.with_suffix(".csv").write_text("no,host,column\n1,2,3\n")
    broken.with_suffix(".json").write_text(json.dumps({**meta, "hosts": ["ippo/s0"]}))

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("played a host that a part holds")

    with monkeypatch.context() as m:
        m.setattr(xp, "crossplay_pair", refuse)
        m.setattr(xp, "selfplay", refuse)
        run_crossplay(three, parted, episodes=3, seed=5)
    for f in xp.FILES:
        if f != "crossplay.json":
            assert (parted / f).read_bytes() == (whole / f).read_bytes(), f
    a, b = (json.loads((d / "crossplay.json").read_text()) for d in (whole, parted))
    assert a["parts"] == [] and len(b["parts"]) == 2
    assert {k: v for k, v in a.items() if k != "parts"} == {k: v for k, v in b.items() if k != "parts"}
    # Parts of another matrix (other episodes, other runs) are left alone.
    other = xp._settings(three, episodes=4, seed=5, deterministic=False, num_envs=64)
    assert xp._played_parts(parted, other) == ({}, [])
    assert xp._played_parts(parted, xp._settings(three[:2], episodes=3, seed=5, deterministic=False, num_envs=64))[
        1] == []  # fmt: skip
    # Two parts of three: the whole plays the third host itself, and still matches.
    (parted / "parts" / "part-2-of-2.json").unlink()
    run_crossplay(three, parted, episodes=3, seed=5, force=True)
    assert (parted / "crossplay_episodes.csv").read_bytes() == (whole / "crossplay_episodes.csv").read_bytes()


@pytest.mark.parametrize("text", ["0/2", "3/2", "1", "a/b", "1/0", "/2"])
def test_crossplay_part_must_be_i_of_n(text: str) -> None:
    from rpt_cli.crossplay import parse_part

    with pytest.raises(RptError, match="--part must be I/N"):
        parse_part(text)
    assert parse_part("2/3") == (2, 3)


def test_checkpoint_evaluation(runs: dict[str, Path]) -> None:
    team = load_team(runs["ddqn"], checkpoint="latest")
    assert team.checkpoint is not None and team.checkpoint.startswith("step_")
    assert team.target_agent_steps is not None and team.target_agent_steps < 1500
    assert load_team(runs["ddqn"]).target_agent_steps == json.loads((runs["ddqn"] / "summary.json").read_text())[
        "agent_steps"]["ddqn_observer_0"]  # fmt: skip
    with pytest.raises(RptError, match="no checkpoint 'step_9'"):
        load_team(runs["ddqn"], checkpoint="step_9")
    with pytest.raises(RptError, match="no complete checkpoint"):
        load_team(runs["ippo"], checkpoint="latest")


def test_loading_errors(runs: dict[str, Path], tmp_path: Path) -> None:
    with pytest.raises(RptError, match="no run folder"):
        load_team(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(RptError, match="not a run folder"):
        load_team(tmp_path / "empty")
    unfinished = tmp_path / "unfinished"
    shutil.copytree(runs["ippo"], unfinished)
    (unfinished / "DONE").unlink()
    with pytest.raises(RptError, match=r"unfinished run.*--resume"):
        load_team(unfinished)


def test_partner_errors(runs: dict[str, Path], tmp_path: Path) -> None:
    team = load_team(runs["ippo"])
    missing = tmp_path / "ddqn_seed3"
    with pytest.raises(RptError) as err:
        resolve_partner("ddqn", team, missing)
    assert f"rpt train --method ddqn --scenario simple_fleet_2q2o --seed 0 --out {missing}" in str(err.value)
    with pytest.raises(RptError, match="did you mean 'ddqn'"):
        resolve_partner("ddqm", team)
    with pytest.raises(RptError, match="did you mean 'scripted:greedy'"):
        resolve_partner("scripted:gredy", team)
    with pytest.raises(RptError, match="holds a ippo run, not ddqn"):
        resolve_partner("ddqn", team, runs["ippo1"])
    other = _train(tmp_path, "ddqn", timesteps=200, scenario="simple_fleet_1q1o")
    with pytest.raises(RptError, match="trained on scenario simple_fleet_1q1o"):
        resolve_partner("ddqn", team, other)
    # A run folder whose policy files act in other spaces than its scenario gives.
    forged = tmp_path / "forged"
    shutil.copytree(runs["ddqn"], forged)
    shutil.copy(other / "learners" / "ddqn_drone_0.zip", forged / "learners" / "ddqn_drone_0.zip")
    with pytest.raises(RptError, match="the policy for drone_0 observes"):
        resolve_partner("ddqn", team, forged)
