"""mkdocs hook: fills the commands page (``docs/commands.md``) with the reference that ``rpt_cli/docgen.py`` makes
from the Typer app, so the page says what ``rpt <command> --help`` says. Registered in mkdocs.yml
(``hooks: [docs/hooks.py]``)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

#: The page that holds the command reference, and the line in it that the reference replaces.
PAGE = "commands.md"
PLACEHOLDER = "<!-- rpt-commands -->"


def on_page_markdown(markdown: str, page: Any, config: Any, files: Any) -> str:
    """The commands page with its placeholder replaced by the generated reference; other pages unchanged."""
    if Path(page.file.src_path).as_posix() != PAGE:
        return markdown
    if PLACEHOLDER not in markdown:
        raise ValueError(f"docs/{PAGE} lost its placeholder line {PLACEHOLDER}: the command reference has no place")
    try:
        from rpt_cli.docgen import render_commands
    except ModuleNotFoundError:  # mkdocs run from a checkout where rpt is not installed
        sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
        from rpt_cli.docgen import render_commands
    return markdown.replace(PLACEHOLDER, render_commands().rstrip("\n"), 1)
