"""`rpt render`: writes a GIF and a summary; bad input gives one line on stderr, exit 2, and touches nothing."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from PIL import Image


def rpt(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rpt_cli.cli", *args], capture_output=True, text=True, timeout=120, check=False
    )


def test_render_writes_gif(tmp_path: Path) -> None:
    out = tmp_path / "ep.gif"
    r = rpt("render", "--policy", "greedy", "--out", str(out), "--max-frames", "30", "--every", "3")
    assert r.returncode == 0, r.stderr
    assert "team_return=" in r.stdout and "cycles=30" in r.stdout
    with Image.open(out) as im:
        assert im.n_frames == 11 and im.size == (500, 500)


def test_render_refuses_to_overwrite(tmp_path: Path) -> None:
    out = tmp_path / "ep.gif"
    out.write_bytes(b"keep me")
    r = rpt("render", "--out", str(out), "--max-frames", "2")
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "already exists" in r.stderr and "--force" in r.stderr
    assert out.read_bytes() == b"keep me"


def test_render_errors_are_one_line(tmp_path: Path) -> None:
    cases = [
        (["--scenario", "simple_fleet_2q3o"], "did you mean"),
        (["--policy", "gredy"], "unknown policy"),
        (["--out", str(tmp_path / "nope" / "x.gif")], "does not exist"),
        (["--out", str(tmp_path / "x.png")], "must end in .gif"),
    ]
    for args, needle in cases:
        r = rpt("render", *args, "--max-frames", "2")
        assert r.returncode == 2, (args, r.stderr)
        assert needle in r.stderr and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert not list(tmp_path.iterdir())


def test_help_lists_render() -> None:
    r = rpt("--help")
    assert r.returncode == 0 and "render" in r.stdout
