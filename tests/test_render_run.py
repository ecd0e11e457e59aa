"""``rpt render RUN`` plays a trained run's policies (self-play or a ZSC pairing) through the evaluation loop: the
episode summary equals the first episode ``rpt eval``/``rpt zsc`` play on that seed. ``rpt show RUN`` summarises
a run folder from its files."""

from __future__ import annotations

import csv
import re
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import rpt_in_process
from PIL import Image

from rpt_cli.config import load_train_config
from rpt_cli.evaluate import load_team, selfplay, zsc
from rpt_cli.train import run

CONVENTION = f"{Path(__file__).parent / 'convention_env.py'}:make"


@pytest.fixture
def rpt(capsys: pytest.CaptureFixture[str]) -> Callable[..., SimpleNamespace]:
    """``rpt ARGS`` in this process: an object with returncode, stdout and stderr."""

    def call(*args: str) -> SimpleNamespace:
        code, out, err = rpt_in_process(capsys, *args)
        return SimpleNamespace(returncode=code, stdout=out, stderr=err)

    return call


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("render")
    for method, seed in (("ippo", 0), ("ddqn", 100)):
        cfg = load_train_config(None, {"method": method, "seed": seed, "timesteps": 1200, "num_envs": 4,
                                       "eval_every": 0, "out": root / f"{method}_seed{seed}"})  # fmt: skip
        run(cfg, progress=False)
    return root


def _summary(line: str) -> tuple[float, int]:
    m = re.search(r"team_return=(-?[\d.]+).* length=(\d+)", line)
    assert m, line
    return float(m.group(1)), int(m.group(2))


@pytest.mark.parametrize("det", [True, False])
def test_render_equals_the_evaluated_episode(
    runs: Path, tmp_path: Path, det: bool, rpt: Callable[..., SimpleNamespace]
) -> None:
    ippo, ddqn = runs / "ippo_seed0", runs / "ddqn_seed100"
    mode = "--deterministic" if det else "--stochastic"
    for seed in (3,):
        r = rpt("render", str(ippo), "--seed", str(seed), mode, "--out", str(tmp_path / f"sp{seed}.gif"),
                "--max-frames", "2000")  # fmt: skip
        assert r.returncode == 0, r.stderr
        sp = selfplay(load_team(ippo), 1, seed=seed, deterministic=det)
        assert _summary(r.stdout) == (round(float(sp["team_return"][0]), 1), int(sp["length"][0]))
        r = rpt("render", str(ippo), "--partner-run", str(ddqn), "--seed", str(seed), mode, "--out",
                str(tmp_path / f"zsc{seed}.gif"), "--max-frames", "2000")  # fmt: skip
        assert r.returncode == 0, r.stderr
        z = zsc(load_team(ippo), load_team(ddqn), 1, seed=seed, deterministic=det)
        assert f"in {z['swapped_slot'][0]}" in r.stdout
        assert _summary(r.stdout) == (round(float(z["team_return"][0]), 1), int(z["length"][0]))
        with Image.open(tmp_path / f"zsc{seed}.gif") as im:
            assert im.n_frames > 1 and im.size[1] > im.size[0]  # the legend strip below the map


def test_render_errors(runs: Path, tmp_path: Path, rpt: Callable[..., SimpleNamespace]) -> None:
    ippo = runs / "ippo_seed0"
    r = rpt("render", str(ippo), "--swap", "drone_0", "--out", str(tmp_path / "a.gif"))
    assert r.returncode == 2 and "--swap names the slot a partner plays" in r.stderr
    r = rpt("render", str(ippo), "--partner-run", str(runs / "ddqn_seed100"), "--swap", "drone_9", "--out",
            str(tmp_path / "b.gif"))  # fmt: skip
    assert r.returncode == 2 and "unknown --swap slot 'drone_9'; did you mean 'drone_" in r.stderr
    conv = tmp_path / "conv"
    r = rpt("train", "--env", CONVENTION, "--timesteps", "100", "--num-envs", "2", "--eval-every", "0", "--out",
            str(conv), "--no-progress")  # fmt: skip
    assert r.returncode == 0, r.stderr
    r = rpt("render", str(conv), "--out", str(tmp_path / "c.gif"))
    assert r.returncode == 2 and "gives no rgb_array frames" in r.stderr and "Traceback" not in r.stderr


def test_show(runs: Path, rpt: Callable[..., SimpleNamespace]) -> None:
    r = rpt("show", str(runs / "ippo_seed0"))
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert "ippo on scenario simple_fleet_2q2o, seed 0, finished" in out
    assert "1,200 of 1,200 env steps (100 %)" in out
    for slot in ("observer_0", "observer_1", "drone_0", "drone_1"):
        assert f"ppo_{slot}" in out
    assert "next        rpt eval" in out
    # Each learner's last update, from the end of updates.csv.
    with open(runs / "ippo_seed0" / "updates.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    last = [r for r in rows if r["learner"] == "ppo_drone_1"][-1]
    assert f"last update (env step {int(last['env_steps']):,}): entropy {float(last['entropy']):.4g}" in out
    r = rpt("show", str(runs / "nope"))
    assert r.returncode == 2 and "no run folder" in r.stderr


def test_last_update_rows_read_backwards_equal_a_full_read(runs: Path) -> None:
    from rpt_cli.show import _last_update_rows

    path = runs / "ippo_seed0" / "updates.csv"
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    want = {r["learner"]: r for r in rows}
    assert len(want) == 4
    for chunk in (64, 1000, 1 << 16):  # tiny chunks: many reads, lines cut at every boundary
        assert _last_update_rows(path, set(want), chunk=chunk) == want
    assert _last_update_rows(path, {"no_such_learner"}, chunk=64).keys() == want.keys()


def test_frames_come_from_a_defined_render_only() -> None:
    """No frames where the env keeps PettingZoo's unimplemented render (also under a wrapper); an error raised
    inside an env's own render() is the env's error, not a missing-frames one."""
    from types import SimpleNamespace as NS

    from pettingzoo.utils.env import ParallelEnv

    from rpt_cli.render import _frame_of

    class Plain(ParallelEnv):  # type: ignore[misc]
        pass

    class Broken(ParallelEnv):  # type: ignore[misc]
        def render(self) -> None:
            raise NotImplementedError("a mode this env does not draw")

    class Drawn(ParallelEnv):  # type: ignore[misc]
        def render(self) -> np.ndarray:
            return np.zeros((2, 3, 3), np.uint8)

    class Wrapper:
        def __init__(self, env: object) -> None:
            self.unwrapped = env

        def render(self) -> object:
            return self.unwrapped.render()  # type: ignore[attr-defined]

    def loop(env: object) -> NS:
        return NS(env=NS(envs=[env]))

    assert _frame_of(loop(Plain())) is None and _frame_of(loop(Wrapper(Plain()))) is None
    assert _frame_of(loop(Wrapper(Drawn()))).shape == (2, 3, 3)
    with pytest.raises(NotImplementedError, match="a mode this env does not draw"):
        _frame_of(loop(Broken()))
