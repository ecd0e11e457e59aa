"""Every command's ``--help`` says what its source says, and the commands page (``rpt_cli/docgen.py``) says it too.

Typer renders help through rich, whose markup takes ``[word]`` for a style tag and drops it: ``[sweep]`` once
printed as "Protocol file with a  table". So each parameter's help text, exactly as the source holds it, must
appear in the rendered help. The one transformation allowed is rich's escape: a source that writes ``\\[`` means
a literal ``[`` (the house convention, ``rpt_cli/options.py``), so ``\\[`` is read as ``[``; nothing else in the
source text is stripped, so a bracketed word that rich swallows fails the test.
"""

from __future__ import annotations

import html
import re
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
import typer
from conftest import load_script
from typer.testing import CliRunner

from rpt_cli.cli import app
from rpt_cli.docgen import markdown_text, render_commands

DOCS = Path(__file__).resolve().parent.parent / "docs"
WIDTH = 200
#: Rich draws help panels with these; a wrapped line puts them between the words of a long help text.
BOX = "│╭╮╰╯─"


# Typer 0.29 carries its own copy of click (typer._click): its commands are no click.Command, so the walk asks for
# ``commands`` instead of testing for click.Group.
def _walk(command: Any, path: tuple[str, ...] = ()) -> Iterator[tuple[tuple[str, ...], Any]]:
    yield path, command
    for name, sub in getattr(command, "commands", {}).items():
        yield from _walk(sub, (*path, name))


ROOT = typer.main.get_command(app)
COMMANDS = list(_walk(ROOT))


def _normal(text: str) -> str:
    """Whitespace collapsed and rich's box characters dropped (long help wraps inside a panel)."""
    return " ".join(text.translate({ord(c): " " for c in BOX}).split())


def _source(text: str) -> str:
    """The source's text as a reader should see it: whitespace collapsed, ``\\[`` (rich's escape) read as ``[``."""
    return " ".join(text.replace("\\[", "[").split())


def _render(path: tuple[str, ...]) -> str:
    result = CliRunner().invoke(app, [*path, "--help"], env={"COLUMNS": str(WIDTH)}, terminal_width=WIDTH)
    assert result.exit_code == 0, result.output
    return _normal(result.output)


def test_the_walk_finds_every_command() -> None:
    names = {" ".join(path) for path, _ in COMMANDS}
    assert {"", "train", "eval", "zsc", "crossplay", "report", "sweep", "render", "show", "export"} <= names


@pytest.mark.parametrize(("path", "command"), COMMANDS, ids=[" ".join(p) or "rpt" for p, _ in COMMANDS])
def test_help_shows_every_parameter_as_its_source_says(path: tuple[str, ...], command: Any) -> None:
    shown = _render(path)
    missing = []
    if command.help and _source(command.help) not in shown:
        missing.append(f"the docstring {_source(command.help)!r}")
    for param in command.params:
        if param.param_type_name == "option":
            missing += [f"option {name}" for name in (*param.opts, *param.secondary_opts) if name not in shown]
        text = getattr(param, "help", None)  # Typer's arguments carry a help too
        if text and _source(text) not in shown:
            missing.append(f"{param.name}'s help {_source(text)!r}")
    if "\\[" in shown:  # rich consumes its escapes; one that shows is a help that bypassed rich
        missing.append("a literal '\\[' (an escape shown as text)")
    assert not missing, f"rpt {' '.join(path)} --help does not show: " + "; ".join(missing)


def test_page_names_every_command_and_option_with_its_help() -> None:
    page = render_commands()
    # The page's Markdown escapes (\| \_ \* &lt; ...) read back as the characters they stand for.
    plain = " ".join(html.unescape(re.sub(r"\\(.)", r"\1", page)).split())
    for path, command in COMMANDS:
        if path:
            assert f"## rpt {' '.join(path)}\n" in page, path
        if command.help:
            assert _source(command.help) in plain, path
        for param in command.params:
            if param.param_type_name == "option":
                for name in (*param.opts, *param.secondary_opts):
                    assert f"`{name}`" in page, (path, name)
            text = getattr(param, "help", None)
            if text:
                assert _source(text) in plain, (path, param.name)


def test_page_tables_keep_four_cells_per_row() -> None:
    assert markdown_text("a | b <c> [d] x_y") == "a \\| b &lt;c&gt; \\[d\\] x\\_y"
    rows = [line for line in render_commands().splitlines() if line.startswith("|")]
    assert rows
    for row in rows:
        assert len(re.findall(r"(?<!\\)\|", row)) == 5, row


def _hooks() -> Any:
    return load_script(DOCS / "hooks.py", "docs_hooks")


def test_the_mkdocs_hook_fills_the_commands_page_only() -> None:
    hooks = _hooks()
    source = (DOCS / "commands.md").read_text(encoding="utf-8")
    assert hooks.PLACEHOLDER in source.splitlines()
    assert not re.search(r"^\s*```\s*(bash|sh|shell|console|python)\b", source, re.MULTILINE)

    def page(src_path: str) -> SimpleNamespace:
        return SimpleNamespace(file=SimpleNamespace(src_path=src_path))

    built = hooks.on_page_markdown(source, page("commands.md"), None, None)
    assert hooks.PLACEHOLDER not in built and render_commands().rstrip("\n") in built
    assert built.startswith(source[: source.index(hooks.PLACEHOLDER)])
    assert hooks.on_page_markdown(source, page("training.md"), None, None) == source
    with pytest.raises(ValueError, match="placeholder"):
        hooks.on_page_markdown("# Commands\n", page("commands.md"), None, None)
