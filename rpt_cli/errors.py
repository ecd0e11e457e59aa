"""The project exception: its message names the bad value and the fix; the CLI prints it as one line."""

from __future__ import annotations

import difflib
from collections.abc import Iterable


class RptError(Exception):
    """A user-facing error (bad input, missing file, refused operation)."""


class TrainingInterrupted(RptError):
    """Training stopped by Ctrl-C or SIGTERM after saving a checkpoint; the CLI exits with code 130."""

    exit_code = 130


def did_you_mean(word: str, choices: Iterable[str], prefix: str = "", cutoff: float = 0.6) -> str:
    """``"did you mean '<prefix>X'? "`` for the choice X closest to ``word``, or ``""`` when none is close: the one
    place every "unknown ..." error gets its suggestion from (the env packages use it too)."""
    near = difflib.get_close_matches(word, list(choices), n=1, cutoff=cutoff)
    return f"did you mean '{prefix}{near[0]}'? " if near else ""
