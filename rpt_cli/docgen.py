"""The manual's commands page, made from the Typer app: one section per ``rpt`` command with its docstring, its
usage line and a table of its arguments and options (type, default, help), so the page cannot drift from
``rpt <command> --help``. ``docs/hooks.py`` puts it into ``docs/commands.md`` when mkdocs builds the site;
``python -m rpt_cli.docgen`` prints it.

Help texts are rich markup (``\\[`` is a literal ``[``, see ``rpt_cli/cli.py``); the page shows them as ``--help``
does, with rich's own parser, then escaped for Markdown.
"""

from __future__ import annotations

import inspect
import re
from typing import Any

import typer
from rich.text import Text

#: Characters that Markdown (Python-Markdown, as mkdocs runs it, with its tables extension) could read as syntax.
_MARKDOWN_SPECIAL = re.compile(r"([\\`*_\[\]|])")


def markdown_text(text: str) -> str:
    """``text`` as literal Markdown inline text: whitespace collapsed, syntax characters backslash-escaped (``|``
    too, so the text can sit in a table cell) and ``&``, ``<``, ``>`` as HTML entities."""
    text = " ".join(text.split())
    text = text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    return _MARKDOWN_SPECIAL.sub(r"\\\1", text)


def shown(markup: str) -> str:
    """A help text or docstring as ``--help`` shows it: rich markup read (``\\[`` is ``[``), whitespace kept."""
    return Text.from_markup(markup).plain


def _code(text: str) -> str:
    """``text`` as a Markdown code span that may sit in a table cell."""
    return f"`{text}`".replace("|", "\\|")


def _names(param: Any) -> str:
    if param.param_type_name == "argument":
        return _code(param.display_name_raw)  # as the usage line and --help name it
    return ", ".join(_code(name) for name in (*param.opts, *param.secondary_opts))


def _type(param: Any, ctx: typer.Context) -> str:
    """The value an option takes, as ``--help`` names it (``<int range>``...), the range spelled out."""
    if getattr(param, "is_flag", False):
        return "flag"
    descriptor = param.type_descriptor
    if descriptor.is_choice and descriptor.choices:
        return "one of " + ", ".join(_code(str(c)) for c in descriptor.choices)
    label = param.display_type(ctx).strip("<>")
    if param.multiple or param.nargs != 1:  # list[Path] and the like: one value per use
        label = re.sub(r"^list\[(.*)\]$", r"\1", label).lower()
    low, high = param.min, param.max
    if low is not None or high is not None:
        label = label.removesuffix(" range")
        bounds = [f"≥ {low}" if low is not None else "", f"≤ {high}" if high is not None else ""]
        label = f"{label} ({', '.join(b for b in bounds if b)})"
    text = _code(label)
    if param.multiple:
        text += ", repeatable"
    elif param.nargs != 1:
        text += ", one or more"
    return text


def _default(param: Any) -> str:
    """The default as ``--help`` shows it: a flag by the name that is in effect; blank where there is none or the
    help text states it (``show_default=False``)."""
    if param.required:
        return "required"
    if param.show_default is False or param.default is None:
        return ""
    if getattr(param, "is_flag", False):
        on, off = param.opts[0], (param.secondary_opts or [""])[0]
        return _code(on if param.default else off) if (param.default or off) else ""
    if isinstance(param.default, (list, tuple)):
        return ", ".join(_code(str(v)) for v in param.default)
    return _code(str(param.default))


def _options_table(command: Any, ctx: typer.Context) -> list[str]:
    params = [p for p in command.params if not p.hidden]
    if not params:
        return []
    rows = ["| argument / option | type | default | description |", "|---|---|---|---|"]
    for p in params:
        help_text = markdown_text(shown(p.help or ""))
        rows.append(f"| {_names(p)} | {_type(p, ctx)} | {_default(p)} | {help_text} |")
    return rows


def _docstring(command: Any) -> list[str]:
    """The docstring's paragraphs, each as one line of plain Markdown text, a blank line between them."""
    lines: list[str] = []
    for paragraph in re.split(r"\n\s*\n", inspect.cleandoc(shown(command.help or ""))):
        if text := markdown_text(paragraph):
            lines += [text, ""]
    return lines[:-1]


def _section(title: str, command: Any, ctx: typer.Context) -> list[str]:
    usage = command.get_usage(ctx).removeprefix("Usage: ")
    return [f"## {title}", "", *_docstring(command), "", "```text", usage, "```", "", *_options_table(command, ctx)]


def _commands(group: Any, group_ctx: typer.Context) -> list[tuple[str, Any, typer.Context]]:
    """``(name, command, context)`` for every visible command, as ``rpt --help`` lists them, each group's
    subcommands after it; the context chain gives a usage line its full command path."""
    found: list[tuple[str, Any, typer.Context]] = []
    for name, command in getattr(group, "commands", {}).items():
        if not command.hidden:
            ctx = typer.Context(command, info_name=name, parent=group_ctx)
            found.append((ctx.command_path.removeprefix("rpt "), command, ctx))
            found += _commands(command, ctx)
    return found


def render_commands() -> str:
    """The commands page's Markdown: the global options, then one section per command."""
    from rpt_cli.cli import app

    root = typer.main.get_command(app)
    root_ctx = typer.Context(root, info_name="rpt")
    lines = _section("rpt", root, root_ctx)
    for name, command, ctx in _commands(root, root_ctx):
        lines += ["", *_section(f"rpt {name}", command, ctx)]
    return "\n".join(lines) + "\n"


def main() -> None:
    """Print the commands page (``python -m rpt_cli.docgen > page.md``)."""
    print(render_commands(), end="")


if __name__ == "__main__":
    main()
