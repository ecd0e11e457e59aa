"""The examples of README.md and docs/*.md, found and run (tests/test_docs_examples.py).

Conventions for the pages:

- A fenced block whose info string is ``bash``, ``sh``, ``shell`` or ``console`` is a shell example; ``python`` is a
  Python example; any other block (``text``, ``toml``, ``mermaid``, none) is not an example.
- ``<!-- example: skip -->`` as the last non-empty line before the opening fence: not run (install steps,
  ``make reproduce``, cluster commands), but each of its lines that starts with ``rpt `` (after a ``$ `` prompt) is
  parsed by the click app without running it, so a renamed option or command still fails the suite.
- ``<!-- example: slow -->``: run only by ``pytest -m slow``; the fast suite parses its ``rpt`` lines.
- Unmarked example blocks run in page order, all blocks of one page in one fresh working directory (the steps of a
  quickstart chain), which starts with copies of ``experiments/*.toml`` and ``tests/convention_env.py``. Shell
  blocks run with ``bash -euo pipefail -c`` and the venv's ``bin`` first on PATH; Python blocks in a fresh
  interpreter. In a ``console`` block with ``$ `` prompts only the prompted lines (and their continuations) run;
  the rest is output.

A marker with another word, or one not followed by an example block, is an error, so a typo cannot turn a check
off.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import typer

REPO = Path(__file__).resolve().parent.parent
SHELL = frozenset({"bash", "sh", "shell", "console"})
PYTHON = frozenset({"python"})
MARKERS = frozenset({"skip", "slow"})
#: Seconds one block may run before it fails; a ``slow`` block (a miniature study) may run longer.
BLOCK_TIMEOUT_S = 300
SLOW_BLOCK_TIMEOUT_S = 1800
#: Characters of a failing block's output that its failure shows.
OUTPUT_TAIL = 3000

_FENCE = re.compile(r"^(?P<indent>[ \t]*)(?P<fence>`{3,}|~{3,})\s*(?P<info>[^`]*?)\s*$")
_MARKER = re.compile(r"^<!--\s*example:\s*(?P<word>\S*)\s*-->$")
_LOOKS_LIKE_MARKER = re.compile(r"^<!--\s*examples?\b", re.IGNORECASE)
# Tokens that end one shell command within a line (written with spaces around them), and redirections.
_OPERATORS = frozenset({"&&", "||", "|", ";", "&"})
_REDIRECT = re.compile(r"\d*(>>?|<)")
_REDIRECT_ATTACHED = re.compile(r"\d*(>>?|<)\S+")


class MarkerError(ValueError):
    """A page's example marker that the conventions do not know, or that marks no example block."""


@dataclass(frozen=True)
class Block:
    """One example block of a page."""

    page: str
    """The page, as the tests name it (``README.md``, ``docs/training.md``)."""
    line: int
    """1-based line of the opening fence."""
    info: str
    """The fence's info word (``bash``, ``python``, ...)."""
    marker: str | None
    """``skip``, ``slow`` or None (run in the fast suite)."""
    text: str
    """The block's content, dedented by the fence's indentation."""

    @property
    def is_shell(self) -> bool:
        return self.info in SHELL

    @property
    def first_line(self) -> str:
        return next((line.strip() for line in self.text.splitlines() if line.strip()), "")

    @property
    def where(self) -> str:
        return f"{self.page}:{self.line} ({self.info} block starting {self.first_line!r})"

    def script(self) -> str:
        """What runs: the Python source, or the shell commands without their prompts."""
        if self.info == "console" and any(line.strip().startswith("$ ") for line in self.text.splitlines()):
            return "\n".join(command_lines(self.text, console=True)) + "\n"
        if self.is_shell:
            return re.sub(r"(?m)^([ \t]*)\$ ", r"\1", self.text)  # a heredoc keeps its lines as written
        return self.text


def find_blocks(markdown: str, page: str) -> list[Block]:
    """The example blocks of a page, in order (blocks that are not examples are left out)."""
    lines = markdown.splitlines()
    found: list[Block] = []
    pending: tuple[int, str] | None = None  # a marker waiting for its block: (line, word)
    i = 0
    while i < len(lines):
        stripped = lines[i].strip()
        if not stripped:
            i += 1
            continue
        marker = _MARKER.match(stripped)
        if marker is None and _LOOKS_LIKE_MARKER.match(stripped):
            raise MarkerError(f"{page}:{i + 1}: malformed marker {stripped!r}; write <!-- example: skip --> (or slow)")
        if marker:
            if pending is not None:
                raise MarkerError(f"{page}:{pending[0]}: marker 'example: {pending[1]}' is not followed by a block")
            word = marker["word"]
            if word not in MARKERS:
                raise MarkerError(f"{page}:{i + 1}: unknown marker 'example: {word}'; choices: skip, slow")
            pending = (i + 1, word)
            i += 1
            continue
        fence = _FENCE.match(lines[i])
        if fence is None:
            if pending is not None:
                raise MarkerError(f"{page}:{pending[0]}: marker 'example: {pending[1]}' is not followed by a block")
            i += 1
            continue
        # A block: find its closing fence (same character, at least as long, nothing after it).
        start, indent, mark = i, len(fence["indent"]), fence["fence"]
        info = fence["info"].split()[0].lower() if fence["info"].split() else ""
        body: list[str] = []
        i += 1
        while i < len(lines):
            close = _FENCE.match(lines[i])
            if close and close["fence"][0] == mark[0] and len(close["fence"]) >= len(mark) and not close["info"]:
                break
            body.append(_dedent(lines[i], indent))
            i += 1
        i += 1
        word = pending[1] if pending else None
        if info in SHELL or info in PYTHON:
            found.append(Block(page, start + 1, info, word, "\n".join(body) + "\n"))
        elif pending is not None:
            raise MarkerError(f"{page}:{pending[0]}: marker 'example: {word}' marks a {info or 'plain'} block")
        pending = None
    if pending is not None:
        raise MarkerError(f"{page}:{pending[0]}: marker 'example: {pending[1]}' is not followed by a block")
    return found


def _dedent(line: str, indent: int) -> str:
    cut = len(line) - len(line.lstrip(" \t"))
    return line[min(cut, indent) :]


def command_lines(text: str, console: bool = False) -> list[str]:
    """The logical command lines of a shell block: continuations joined, ``$ `` prompts stripped. In a console
    block with prompts, only the prompted lines are commands."""
    raw = text.splitlines()
    prompted = console and any(line.strip().startswith("$ ") for line in raw)
    commands: list[str] = []
    current: list[str] | None = None
    for line in raw:
        if current is None:
            bare = line.strip()
            if prompted:
                if not bare.startswith("$ "):
                    continue  # output
                bare = bare[2:]
            elif bare.startswith("$ "):
                bare = bare[2:]
            current = []
        else:
            bare = line.strip()
        if bare.endswith("\\"):
            current.append(bare[:-1].rstrip())
            continue
        current.append(bare)
        commands.append(" ".join(part for part in current if part))
        current = None
    if current:
        commands.append(" ".join(part for part in current if part))
    return commands


def rpt_commands(block: Block) -> list[list[str]]:
    """Each ``rpt`` command of a shell block's lines that start with ``rpt ``, as its argument list (without
    ``rpt``): comments stripped, variables assigned in the block (``E=module:factory``) expanded, a ``for`` loop's
    variable by its first value, and a line's further commands after ``&&``, ``|`` or ``;`` that are ``rpt``
    commands too."""
    if not block.is_shell:
        return []
    variables: dict[str, str] = {}
    commands: list[list[str]] = []
    for line in command_lines(block.text, console=block.info == "console"):
        line = strip_comment(line)
        assignment = re.fullmatch(r"([A-Za-z_]\w*)=(\S*)", line)
        if assignment:
            values = shlex.split(assignment[2])
            variables[assignment[1]] = values[0] if values else ""
            continue
        loop = re.fullmatch(r"for ([A-Za-z_]\w*) in (.+?); do", line)
        if loop:  # `for seed in 0 1; do`: the commands are parsed with the loop's first value
            values = shlex.split(loop[2])
            variables[loop[1]] = values[0] if values else ""
            continue
        if not line.startswith("rpt ") and line != "rpt":
            continue
        segments: list[list[str]] = [[]]
        skip_target = False
        for token in shlex.split(line):
            if skip_target:
                skip_target = False
            elif token in _OPERATORS:
                segments.append([])
            elif _REDIRECT.fullmatch(token):
                skip_target = True  # `> log`: the target is no argument
            elif _REDIRECT_ATTACHED.fullmatch(token):
                pass  # `2>&1`, `>log`
            else:
                segments[-1].append(_expand(token, variables))
        commands.extend(segment[1:] for segment in segments if segment and segment[0] == "rpt")
    return commands


def strip_comment(line: str) -> str:
    """The line without its trailing ``# comment`` (a ``#`` that starts a word, outside quotes, as in bash)."""
    quote = ""
    for at, char in enumerate(line):
        if quote:
            if char == quote:
                quote = ""
        elif char in "'\"":
            quote = char
        elif char == "#" and (at == 0 or line[at - 1].isspace()):
            return line[:at].rstrip()
    return line


def _expand(token: str, variables: dict[str, str]) -> str:
    def value(match: re.Match[str]) -> str:
        name = match[1] or match[2]
        return variables.get(name, match[0])

    return re.sub(r"\$\{(\w+)\}|\$(\w+)", value, token)


def check_rpt_command(args: list[str]) -> None:
    """Parse ``rpt ARGS`` with the app's click command (typer's bundled click), running nothing; raises its
    UsageError (NoSuchOption, BadParameter, "No such command"...), a ``typer.TyperException``, where the command
    line no longer fits the CLI."""
    from rpt_cli.cli import app

    group = typer.main.get_command(app)
    try:
        with group.make_context("rpt", list(args), resilient_parsing=False) as ctx:
            # A group stops parsing at its first argument, the command's name; ctx.args are the command's.
            at = len(args) - len(ctx.args) - 1
            name, command, rest = group.resolve_command(ctx, list(args[at:]))
            assert command is not None and name is not None
            with command.make_context(name, rest, parent=ctx, resilient_parsing=False):
                pass
    except typer.Exit as exit_:  # --help, --version: parsed, printed, done
        if exit_.exit_code != 0:
            raise


def parse_failures(blocks: list[Block]) -> list[str]:
    """Each ``rpt`` line of the given blocks that the CLI refuses, with where it is and click's message."""
    failures = []
    for block in blocks:
        try:
            commands = rpt_commands(block)
        except ValueError as exc:  # shlex: an unclosed quote
            failures.append(f"{block.where}: a line shlex cannot split: {exc}")
            continue
        for args in commands:
            try:
                check_rpt_command(args)
            except typer.TyperException as exc:
                failures.append(f"{block.where}: `rpt {shlex.join(args)}`: {exc.format_message()}")
    return failures


def prepare_workdir(workdir: Path) -> None:
    """The fresh working directory of a page: the protocols at experiments/, the test env at tests/."""
    (workdir / "experiments").mkdir(parents=True, exist_ok=True)
    for toml in sorted((REPO / "experiments").glob("*.toml")):
        shutil.copy2(toml, workdir / "experiments" / toml.name)
    (workdir / "tests").mkdir(exist_ok=True)
    shutil.copy2(REPO / "tests" / "convention_env.py", workdir / "tests" / "convention_env.py")


def run_block(block: Block, workdir: Path, timeout: float = BLOCK_TIMEOUT_S) -> str | None:
    """Run one block in ``workdir``; None when it succeeds, else a failure message naming it, with the tail of
    its output."""
    env = dict(os.environ)
    # The venv's bin, not its target: sys.executable's folder holds the venv's `rpt`.
    env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")])
    if block.is_shell:
        argv = ["bash", "-euo", "pipefail", "-c", block.script()]
    else:
        script = workdir.parent / f"{workdir.name}_block{block.line}.py"
        script.write_text(block.script())
        argv = [sys.executable, str(script)]
    process = subprocess.Popen(
        argv,
        cwd=workdir,
        env=env,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,  # its own process group, so a timeout ends whatever the block started
    )
    try:
        output, _ = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        output, _ = process.communicate()
        return f"{block.where} timed out after {timeout:g} s; output:\n{output[-OUTPUT_TAIL:]}"
    if process.returncode != 0:
        return f"{block.where} exited {process.returncode}; output:\n{output[-OUTPUT_TAIL:]}"
    return None


def run_page(blocks: list[Block], workdir: Path, slow: bool = False) -> str | None:
    """Run a page's blocks in order in one fresh working directory: the unmarked ones, and with ``slow`` the slow
    ones too. Stops at the first failure (the blocks after it build on it) and returns its message. Prints each
    block's time (``pytest -s`` shows them), so a page's writer sees which example costs the suite most."""
    prepare_workdir(workdir)
    for block in blocks:
        if block.marker is None or (slow and block.marker == "slow"):
            started = time.perf_counter()
            failure = run_block(block, workdir, SLOW_BLOCK_TIMEOUT_S if block.marker == "slow" else BLOCK_TIMEOUT_S)
            print(f"{block.where}: {time.perf_counter() - started:.1f} s")
            if failure is not None:
                return failure
    return None


def pages() -> list[Path]:
    """README.md and the manual's pages."""
    return [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]


def page_name(page: Path) -> str:
    return page.relative_to(REPO).as_posix()


def page_blocks(page: Path) -> list[Block]:
    return find_blocks(page.read_text(encoding="utf-8"), page_name(page))
