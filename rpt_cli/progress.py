"""Progress bars of the commands that run long (``rpt eval``, ``zsc``, ``crossplay``, ``report``, ``sweep``), drawn
on stderr.

A command opens a display with :func:`shown` around its core call; the code beneath opens one line per piece of
work with :func:`task` (episodes of a rollout, checkpoints of a curve, host x guest pairs, a report's phases, a
sweep's jobs) and moves it on; a command that prints lines meanwhile (``rpt sweep``) prints them through
:func:`lifted`. Where no display is open a task does nothing, so the core functions stay silent when they are driven
from Python, by a sweep's job or by the tests.

The display is drawn only when ``--progress`` is on and stderr is a terminal: a pipe, a CI log or a sweep's job
log gets not a byte more, and an error stays one line on stderr. It is transient: it is erased when the command's
work ends (or fails), before the command prints its tables or its one-line error. It starts with its first task,
so a command refused while it checks its input draws nothing.

``RPT_FORCE_PROGRESS=1`` in the environment draws it whatever stderr is (a terminal that does not say it is one;
the tests, which read the frames back from the captured stderr). rich is imported only once a task opens: this
module is imported on start-up paths (``rpt --help``) that stay light.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from typing import Any

#: The environment variable that draws the display when stderr is not a terminal (value ``1``).
FORCE_ENV = "RPT_FORCE_PROGRESS"


def _is_terminal(stream: Any) -> bool:
    isatty = getattr(stream, "isatty", None)
    try:
        return bool(isatty and isatty())
    except ValueError:  # a closed stream
        return False


def wanted(progress: bool = True) -> bool:
    """Whether a display is drawn: ``progress`` (the ``--progress/--no-progress`` switch) and stderr a terminal
    that can move its cursor (not ``TERM=dumb``, as an editor's shell buffer says), or :data:`FORCE_ENV` set to
    ``1``."""
    if not progress:
        return False
    if os.environ.get(FORCE_ENV) == "1":
        return True
    return _is_terminal(sys.stderr) and os.environ.get("TERM", "").lower() not in ("dumb", "unknown")


class _Display:
    """The rich progress display of one command, started with its first task."""

    def __init__(self) -> None:
        self.bar: Any = None

    def add(self, description: str, total: int, unit: str) -> Any:
        if self.bar is None:
            from rich.console import Console
            from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

            self.bar = Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                TextColumn("{task.completed:,}/{task.total:,} {task.fields[unit]}"),
                TimeElapsedColumn(),
                TextColumn("ETA"),
                TimeRemainingColumn(),
                # force_terminal: wanted() decided already (a terminal, or FORCE_ENV).
                console=Console(file=sys.stderr, force_terminal=True),
                transient=True,
                # Twice a second, as rpt train's bar: a frame takes rich about 4 ms to draw, which the rollout
                # waits for (one GIL); at rich's default 10 a second that would be 4 % of an evaluation's time.
                refresh_per_second=2,
                # Stdout may be a file the user redirected; only stderr writes (warnings) go above the bar.
                redirect_stdout=False,
            )
            self.bar.start()
        return self.bar.add_task(description, total=total, unit=unit)

    def lift(self, write: Callable[[], None]) -> None:
        """Erase the display, ``write`` (a line of stdout), draw the display again below it."""
        self.bar.stop()
        # Drawn again, rich would first go back up over as many lines as the display had, onto the line just
        # written when it had more than one: it forgets the erased display's height (a private field of rich's).
        render = getattr(self.bar.live, "_live_render", None)
        if hasattr(render, "_shape"):
            render._shape = None  # type: ignore[union-attr]
        try:
            write()
            sys.stdout.flush()
        finally:
            self.bar.start()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()
            self.bar = None


_display: ContextVar[_Display | None] = ContextVar("rpt_progress_display", default=None)


@contextmanager
def shown(progress: bool = True) -> Iterator[None]:
    """Open the display for the tasks inside (when :func:`wanted`); it is erased on leaving, error or not. Inside
    an open display, nothing more is opened."""
    if not wanted(progress) or _display.get() is not None:
        yield
        return
    display = _Display()
    token = _display.set(display)
    try:
        yield
    finally:
        _display.reset(token)
        display.close()


class Task:
    """One line of the display: ``description``, a bar, ``completed/total unit``, elapsed time and ETA. Without
    a display (``live`` False) every method does nothing."""

    def __init__(self, display: _Display | None, task_id: Any = None) -> None:
        self._display = display
        self._id = task_id

    @property
    def live(self) -> bool:
        """Whether the task is drawn (a display is open)."""
        return self._display is not None

    def done(self, completed: int) -> None:
        """``completed`` of the total are done."""
        if self._display is not None:
            self._display.bar.update(self._id, completed=completed)

    def advance(self, steps: int = 1) -> None:
        """``steps`` more are done."""
        if self._display is not None:
            self._display.bar.advance(self._id, steps)

    def describe(self, description: str) -> None:
        """Say what the task is doing now."""
        if self._display is not None:
            self._display.bar.update(self._id, description=description)


def lifted(echo: Callable[[str], None]) -> Callable[[str], None]:
    """``echo`` (it writes a line to stdout) for a command that prints while its display is drawn (``rpt
    sweep``): where stdout is a terminal too, the display is erased while the line is written and drawn again
    below it, so the line is not broken into the bar. Elsewhere (no display, or stdout a file or a pipe) the line
    is ``echo``'s alone, byte for byte."""

    def write(text: str) -> None:
        display = _display.get()
        if display is None or display.bar is None or not _is_terminal(sys.stdout):
            echo(text)
        else:
            display.lift(lambda: echo(text))

    return write


@contextmanager
def task(description: str, total: int, unit: str) -> Iterator[Task]:
    """A line of ``total`` ``unit`` (episodes, pairs...) on the open display, removed on leaving; inert where no
    display is open (:class:`Task`)."""
    display = _display.get()
    if display is None:
        yield Task(None)
        return
    task_id = display.add(description, total, unit)
    try:
        yield Task(display, task_id)
    finally:
        if display.bar is not None:
            display.bar.refresh()  # its last state is drawn once, however soon it ends
            display.bar.remove_task(task_id)
