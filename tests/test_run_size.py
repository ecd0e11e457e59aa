"""Run folders a user can keep: a finished run's learner zips hold no replay buffer or pending transitions, the
checkpoints before the latest keep the policies alone, and nothing that training or evaluation reads is lost
(the same episodes, the same policy bits, the same evaluation) against a run that keeps everything."""

from __future__ import annotations

import pickle
import shutil
import zipfile
from pathlib import Path

import pytest
import torch

from rpt_cli.config import load_train_config
from rpt_cli.errors import RptError
from rpt_cli.learners import Learner
from rpt_cli.learners.base import STATE_ENTRY, is_policy_only, write_policy_zip
from rpt_cli.train import run

SMALL = """
[ddqn]
random_steps = 40
learning_starts = 150
buffer_size = 2000
"""


def _size(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The same DDQN run twice: as rpt keeps it by default, and with every checkpoint resumable."""
    root = tmp_path_factory.mktemp("size")
    config = root / "small.toml"
    config.write_text(SMALL)
    out = {}
    for keep in ("latest", "all"):
        out[keep] = root / keep
        overrides = {"method": "ddqn", "timesteps": 1200, "num_envs": 4, "checkpoint_every": 400, "eval_every": 0,
                     "learner_processes": 0, "resumable_checkpoints": keep, "out": out[keep]}  # fmt: skip
        run(load_train_config(config, overrides), progress=False)
    return out["latest"], out["all"]


def _members(path: Path) -> list[str]:
    with zipfile.ZipFile(path) as z:
        return z.namelist()


def _state(path: Path) -> dict[str, object]:
    with zipfile.ZipFile(path) as z:
        state: dict[str, object] = pickle.loads(z.read(STATE_ENTRY))
    return state


def test_a_finished_run_keeps_policies_not_training_data(runs: tuple[Path, Path]) -> None:
    lean, full = runs
    assert (lean / "episodes.csv").read_bytes() == (full / "episodes.csv").read_bytes()
    assert "resumable_checkpoints" not in (lean / "config.toml").read_text()  # the default writes no key
    assert 'resumable_checkpoints = "all"' in (full / "config.toml").read_text()
    finals = sorted((lean / "learners").glob("*.zip"))
    assert len(finals) == 4
    for path in finals:
        # SB3's members as its save() writes them (optimiser included), no replay buffer.
        assert {"data", "policy.pth", "policy.optimizer.pth"} <= set(_members(path)) and is_policy_only(path)
        assert _state(path)["replay"] is None and not is_policy_only(full / "learners" / path.name)
        assert _state(full / "learners" / path.name)["replay"] is not None
    checkpoints = sorted((lean / "checkpoints").glob("step_*"))
    assert len(checkpoints) == 3
    for ckpt in checkpoints:
        for path in sorted(ckpt.glob("*.zip")):
            assert is_policy_only(path) and "policy.optimizer.pth" not in _members(path)
            # The policy is the bits the full checkpoint holds: evaluating a checkpoint loses nothing.
            a = Learner.load(path).model.policy.state_dict()
            b = Learner.load(full / "checkpoints" / ckpt.name / path.name).model.policy.state_dict()
            assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert _size(lean) < 0.7 * _size(full), (_size(lean), _size(full))  # 0.61 here: a DQN zip is mostly its nets


def test_a_policy_only_checkpoint_is_refused_as_a_point_to_resume_from(runs: tuple[Path, Path], tmp_path: Path) -> None:
    from rpt_cli.runfolder import load_run_config

    cut = tmp_path / "cut"
    shutil.copytree(runs[0], cut)
    for ckpt in sorted((cut / "checkpoints").glob("step_*"))[1:]:
        shutil.rmtree(ckpt)
    shutil.rmtree(cut / "learners")
    (cut / "DONE").unlink()
    (cut / "summary.json").unlink()
    with pytest.raises(RptError) as err:
        run(load_run_config(cut), progress=False)
    msg = str(err.value)
    assert "\n" not in msg and "step_0000000400 holds policies only (ddqn_" in msg
    assert msg.endswith("its latest checkpoint alone, and that one is gone; start the run over with --force")


def test_write_policy_zip_is_deterministic_and_idempotent(runs: tuple[Path, Path], tmp_path: Path) -> None:
    source = runs[1] / "checkpoints" / "step_0000000800" / "ddqn_drone_0.zip"
    a, b = tmp_path / "a.zip", tmp_path / "b.zip"
    write_policy_zip(source, a, optimizer=False)
    write_policy_zip(source, b, optimizer=False)
    assert a.read_bytes() == b.read_bytes() and a.stat().st_size < source.stat().st_size
    c = tmp_path / "c.zip"
    write_policy_zip(a, c, optimizer=False)
    assert c.read_bytes() == a.read_bytes()
    learner = Learner.load(a)
    assert not learner.resumable and Learner.load(source).resumable
    # Saved again, a policy-only learner stays one.
    learner.save(tmp_path / "again.zip")
    assert is_policy_only(tmp_path / "again.zip") and _state(tmp_path / "again.zip")["replay"] is None
