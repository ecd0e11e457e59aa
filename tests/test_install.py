"""rpt installed from a wheel, outside the checkout: the protocol defaults ship inside the package, so
``rpt train`` works from any directory, and ``rpt --version`` speaks of the installed copy."""

from __future__ import annotations

import os
import subprocess
import sys
import sysconfig
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_wheel_installs_into_a_fresh_venv_and_trains_from_elsewhere(tmp_path: Path) -> None:
    wheels = tmp_path / "wheels"
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(wheels), str(ROOT)],
        capture_output=True, text=True, check=False, timeout=300,
    )  # fmt: skip
    assert build.returncode == 0, build.stderr
    (wheel,) = wheels.glob("rpt-*.whl")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    py = venv / "bin" / "python"
    install = subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "-q", str(wheel)],
        capture_output=True, text=True, check=False, timeout=300,
    )  # fmt: skip
    assert install.returncode == 0, install.stderr
    # The dependencies (torch, SB3...) come from this interpreter's site-packages, appended after the new venv's
    # own: a plain path in a .pth file, so this checkout's editable install is not picked up.
    site = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          capture_output=True, text=True, check=True).stdout.strip()  # fmt: skip
    Path(site, "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    where = subprocess.run([str(py), "-c", "import rpt_cli, envs; print(rpt_cli.__file__, envs.__file__)"],
                           capture_output=True, text=True, cwd=elsewhere, env=env, check=True).stdout  # fmt: skip
    assert str(ROOT) not in where and str(venv) in where
    # The C++ gradient steps' source ships too: the installed copy builds them on first use.
    probe = "from rpt_cli.learners.backend import native; print(native.SOURCE.is_file())"
    shipped = subprocess.run([str(py), "-c", probe],
                             capture_output=True, text=True, cwd=elsewhere, env=env, check=True).stdout  # fmt: skip
    assert shipped.strip() == "True"
    rpt = venv / "bin" / "rpt"
    version = subprocess.run([str(rpt), "--version"], capture_output=True, text=True, cwd=elsewhere, env=env,
                             check=False)  # fmt: skip
    assert version.returncode == 0 and version.stdout.strip().startswith("rpt 0.") and "git" not in version.stdout
    train = subprocess.run(
        [str(rpt), "train", "--timesteps", "120", "--num-envs", "2", "--eval-every", "0", "--out", "run",
         "--no-progress"],
        capture_output=True, text=True, cwd=elsewhere, env=env, check=False, timeout=600,
    )  # fmt: skip
    assert train.returncode == 0, train.stderr
    assert (elsewhere / "run" / "DONE").is_file()
    assert "timesteps = 120" in (elsewhere / "run" / "config.toml").read_text()
