"""The project exception: its message names the bad value and the fix; the CLI prints it as one line."""


class RptError(Exception):
    """A user-facing error (bad input, missing file, refused operation)."""


class TrainingInterrupted(RptError):
    """Training stopped by Ctrl-C or SIGTERM after saving a checkpoint; the CLI exits with code 130."""

    exit_code = 130
