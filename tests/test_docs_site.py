"""The manual builds: mkdocs.yml's strict build passes on docs/, a broken link fails it, and the README (no page
of the site, so mkdocs checks none of its links) links only to files that exist."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path
from urllib.parse import unquote

import pytest

REPO = Path(__file__).resolve().parent.parent

# `[text](target)` and `![alt](target "title")`; reference definitions `[id]: target`.
_LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+[\"'][^)]*[\"'])?\s*\)")
_REFERENCE = re.compile(r"^\s*\[[^\]]+\]:\s*<?(\S+?)>?(?:\s|$)", re.MULTILINE)
_FENCED = re.compile(r"^[ \t]*(`{3,}|~{3,}).*?^[ \t]*\1[ \t]*$", re.MULTILINE | re.DOTALL)
_CODE_SPAN = re.compile(r"(`+).+?\1", re.DOTALL)


def _mkdocs_build(config: Path, site: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(config), "-d", str(site)],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},  # Material's notice about MkDocs 2, printed on each build
    )


def test_the_site_builds_strictly(tmp_path: Path) -> None:
    result = _mkdocs_build(REPO / "mkdocs.yml", tmp_path / "site")
    assert result.returncode == 0, result.stdout + result.stderr
    assert (tmp_path / "site" / "index.html").is_file()


def test_a_broken_link_fails_the_strict_build(tmp_path: Path) -> None:
    shutil.copytree(REPO / "docs", tmp_path / "docs", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy2(REPO / "mkdocs.yml", tmp_path / "mkdocs.yml")
    page = sorted((tmp_path / "docs").glob("*.md"))[0]
    with page.open("a", encoding="utf-8") as out:
        out.write("\n[x](no-such-page.md)\n")
    result = _mkdocs_build(tmp_path / "mkdocs.yml", tmp_path / "site")
    output = result.stdout + result.stderr
    assert result.returncode != 0, output
    assert f"Doc file '{page.name}' contains a link 'no-such-page.md'" in output, output


def relative_links(markdown: str) -> list[str]:
    """The targets of a page's links that are paths in the repository (no URL, no bare anchor), anchors cut;
    links inside code are not links."""
    text = _CODE_SPAN.sub("", _FENCED.sub("", markdown))
    targets = [*_LINK.findall(text), *_REFERENCE.findall(text)]
    paths = [target.split("#")[0] for target in targets if not re.match(r"^([a-z][a-z0-9+.-]*:|#)", target, re.I)]
    return [unquote(path) for path in paths if path]


def test_relative_links_are_read() -> None:
    page = (
        'See [the manual](docs/index.md#top), ![a plot](experiments/results/x.png "x"), [site](https://x.org),\n'
        "[here](#section), `[no](code.md)` and\n\n```text\n[no](fenced.md)\n```\n\n[ref]: docs/ref.md\n"
    )
    assert relative_links(page) == ["docs/index.md", "experiments/results/x.png", "docs/ref.md"]


def test_readme_links_point_at_files() -> None:
    readme = REPO / "README.md"
    links = relative_links(readme.read_text(encoding="utf-8"))
    missing = sorted({link for link in links if not (REPO / link).exists()})
    assert links, "README.md links to no file of the repository: is the link pattern still right?"
    if missing:
        pytest.fail(f"README.md links to files that do not exist: {', '.join(missing)}", pytrace=False)
