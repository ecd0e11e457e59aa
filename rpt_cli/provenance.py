"""Which revision of rpt made a file: the git revision of the checkout and whether the code that decides what
runs and evaluations produce had uncommitted changes then."""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import Any

#: The repository root (this package's parent).
ROOT = Path(__file__).resolve().parent.parent
#: Paths whose uncommitted changes make a revision an incomplete description of the code that ran.
CODE_PATHS = ("rpt_cli", "envs", "experiments")


def code_revision() -> dict[str, Any]:
    """``{"git_revision": sha | None, "git_dirty": bool | None}`` (None outside a git checkout)."""
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=ROOT, timeout=5, check=False
        )
        sha = rev.stdout.strip() or None
        if sha is None:
            return {"git_revision": None, "git_dirty": None}
        status = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "--", *CODE_PATHS],
            capture_output=True, text=True, cwd=ROOT, timeout=5, check=False,
        )  # fmt: skip
        return {"git_revision": sha, "git_dirty": bool(status.stdout.strip())}
    except (OSError, subprocess.SubprocessError):
        return {"git_revision": None, "git_dirty": None}
