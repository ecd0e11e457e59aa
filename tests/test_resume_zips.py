"""A resumed run writes the learner zips an uninterrupted run writes, member for member: SB3's ``data`` too (its
``_n_updates`` counter came back as 0), and ``rpt_state.pkl`` byte for byte (a restored numpy state pickled
differently). tests/test_resume.py holds the kill-and-resume test of the run's other files and the parameters."""

from __future__ import annotations

import json
import re
import shutil
import zipfile
from pathlib import Path
from typing import Any

import pytest
from conftest import SMALL, rpt_in_process
from test_learner_io import FakeEnv, _learner

from rpt_cli.learners import Learner

CONVENTION = f"{Path(__file__).parent / 'convention_env.py'}:make"
#: SB3's data member holds reprs of objects with their memory addresses (``<function ... at 0x7f...>``).
ADDRESS = re.compile(rb"0x[0-9a-f]+")


def members(archive: Path) -> dict[str, bytes]:
    """A zip's members, the addresses in ``data`` masked."""
    with zipfile.ZipFile(archive) as z:
        out = {name: z.read(name) for name in z.namelist()}
    out["data"] = ADDRESS.sub(b"0x?", out["data"])
    return out


def sb3_updates(archive: Path) -> int:
    with zipfile.ZipFile(archive) as z:
        return int(json.loads(z.read("data"))["_n_updates"])


def test_resumed_learner_zips_equal_uninterrupted_ones(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = tmp_path / "small.toml"
    config.write_text(SMALL)
    args = ["--env", CONVENTION, "--method", "rpt", "--timesteps", "600", "--num-envs", "3",
            "--checkpoint-every", "300", "--eval-every", "0", "--learner-processes", "0", "--no-progress",
            "--config", str(config), "--resumable-checkpoints", "all"]  # fmt: skip
    ref = tmp_path / "ref"
    code, _, err = rpt_in_process(capsys, "train", *args, "--out", str(ref))
    assert code == 0, err
    checkpoints = sorted(p.name for p in (ref / "checkpoints").glob("step_*"))
    keep = checkpoints[len(checkpoints) // 2]
    # The test can fail: some learner of the kept checkpoint has updated, so its SB3 counter is not 0.
    assert any(sb3_updates(z) > 0 for z in (ref / "checkpoints" / keep).glob("*.zip"))

    out = tmp_path / "cut"
    shutil.copytree(ref, out)
    for ckpt in (out / "checkpoints").glob("step_*"):
        if ckpt.name > keep:
            shutil.rmtree(ckpt)
    shutil.rmtree(out / "learners")
    for name in ("DONE", "summary.json"):
        (out / name).unlink()
    code, _, err = rpt_in_process(capsys, "train", "--resume", "--out", str(out), "--no-progress")
    assert code == 0, err

    zips = sorted(p.relative_to(ref) for p in ref.rglob("*.zip"))
    assert zips == sorted(p.relative_to(out) for p in out.rglob("*.zip"))
    assert any(p.parts[0] == "learners" for p in zips) and any(p.parts[-2] > keep for p in zips)
    for rel in zips:
        want, got = members(ref / rel), members(out / rel)
        assert got.keys() == want.keys(), rel
        for name in want:
            assert got[name] == want[name], (rel, name)


@pytest.mark.parametrize("algo", ["ppo", "a2c", "dqn", "ddqn"])
def test_a_loaded_learner_saves_what_it_loaded(algo: str, tmp_path: Path) -> None:
    """Save, load, save: the same members (so a resumed learner's zips equal an uninterrupted one's)."""
    learner = _learner(algo)
    env = FakeEnv(1, k=3)
    for _ in range(10):
        env.step(learner)
    assert learner.model._n_updates > 0
    first = learner.save(tmp_path / "first")
    loaded = Learner.load(first)
    assert loaded.model._n_updates == learner.model._n_updates
    assert members(loaded.save(tmp_path / "second")) == members(first)


def test_a_zip_without_the_sb3_counter_still_loads(tmp_path: Path) -> None:
    """A data member without ``_n_updates`` (another SB3's) loads, the counter at SB3's start value."""
    learner = _learner("ppo")
    env = FakeEnv(2, k=3)
    for _ in range(10):
        env.step(learner)
    path = learner.save(tmp_path / "member")
    with zipfile.ZipFile(path) as z:
        items: list[tuple[Any, bytes]] = [(info, z.read(info)) for info in z.infolist()]
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for info, raw in items:
            if info.filename == "data":
                data = json.loads(raw)
                del data["_n_updates"]
                raw = json.dumps(data).encode()
            z.writestr(info, raw)
    loaded = Learner.load(path)
    assert loaded.model._n_updates == 0
    assert loaded.n_updates == learner.n_updates  # rpt's own counter is in rpt_state.pkl
