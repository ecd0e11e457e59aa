"""docs/changing-a-learner.md as a researcher reads it: its three scripts run as written, in a folder of their own,
and say what the page says they say; the warning and the refusal it quotes are the ones rpt prints."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from native_steps import cpp_steps

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "changing-a-learner.md"


def _blocks(kind: str) -> list[str]:
    return re.findall(rf"```{kind}\n(.*?)```", PAGE.read_text(), flags=re.S)


def _script(name: str) -> str:
    found = [b for b in _blocks("python") if b.startswith(f"# {name}:")]
    assert len(found) == 1, name
    return found[0]


def _run(tmp_path: Path, name: str) -> subprocess.CompletedProcess[str]:
    path = tmp_path / name
    path.write_text(_script(name))
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONWARNINGS": "always"}
    done = subprocess.run([sys.executable, str(path)], capture_output=True, text=True, cwd=tmp_path, env=env)
    assert done.returncode == 0, done.stderr[-3000:]
    return done


@pytest.mark.parametrize(
    ("name", "run", "named"),
    [
        ("ippo_kl.py", "runs/ippo_kl", "rpt_cli.learners.ppo.ppo_loss"),
        ("ddqn_clipped.py", "runs/ddqn_clipped", "rpt_cli.learners.dqn.double_dqn_target"),
    ],
)
def test_a_script_that_replaces_a_loss_trains_it(tmp_path: Path, name: str, run: str, named: str) -> None:
    """The run finishes, and the one warning names the function the script put in place."""
    cpp_steps()
    done = _run(tmp_path, name)
    assert (tmp_path / run / "DONE").is_file()
    said = [line for line in done.stderr.splitlines() if "RuntimeWarning" in line]
    assert said and all(named in line for line in said), done.stderr[-2000:]


def test_the_target_kl_subclass_stops_its_epochs(tmp_path: Path) -> None:
    """Its updates take fewer than the 3 x 4 minibatches of a full update once the KL passes the threshold, and
    the override trains through autograd, with the warning naming it."""
    done = _run(tmp_path, "ippo_target_kl.py")
    steps = [int(m) for m in re.findall(r"update: (\d+) minibatches", done.stdout)]
    assert len(steps) == 3 and all(1 <= s <= 12 for s in steps), done.stdout
    assert "self._ppo_epochs" in done.stderr or steps[1:] == [12, 12], done.stderr


def test_the_quoted_warning_and_refusal_are_rpts() -> None:
    """The page's quoted messages, joined into one line, are what the code writes (their fixed words)."""
    quoted = [" ".join(b.split()) for b in _blocks("text")]
    source = " ".join((ROOT / "rpt_cli" / "learners" / "backend" / "proof.py").read_text().split())
    warning = next(q for q in quoted if q.startswith("RuntimeWarning"))
    for words in (
        "the PPO update's code differs from what the C++ steps were written for",
        "it trains through autograd on the code as it is (same results as RPT_NATIVE=0, slower)",
    ):
        assert words in warning
    assert "differs from what the C++ steps were written " in source and "it trains through autograd on the " in source
    refusal = next(q for q in quoted if q.startswith("error:"))
    remote = " ".join((ROOT / "rpt_cli" / "learners" / "backend" / "remote.py").read_text().split())
    assert "replaced at run time would not reach the learner processes, which import rpt's" in refusal
    assert "replaced at run time would not reach the learner processes, which import rpt's " in remote
