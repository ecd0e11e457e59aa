"""Every shell and Python example of README.md and docs/*.md runs, on the budgets the page gives it.

One test per page runs the page's unmarked blocks in order in one fresh working directory and parses the ``rpt``
lines of its ``skip`` and ``slow`` blocks with the click app; under ``pytest -m slow`` the pages' ``slow`` blocks
run too. The conventions are in tests/doc_examples.py. The other tests show that the checks can fail: a renamed
option fails both the parse check and a block that runs it.
"""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

import pytest
import typer
from doc_examples import (
    Block,
    MarkerError,
    check_rpt_command,
    find_blocks,
    page_blocks,
    page_name,
    pages,
    parse_failures,
    rpt_commands,
    run_page,
)

PAGES = pages()


def _has_slow_blocks(page: Path) -> bool:
    try:
        return any(block.marker == "slow" for block in page_blocks(page))
    except MarkerError:
        return True  # its test reports the marker


def _check_page(page: Path, workdir: Path, slow: bool) -> None:
    blocks = page_blocks(page)
    parsed_only = [block for block in blocks if block.marker == "skip" or (block.marker == "slow" and not slow)]
    failures = parse_failures(parsed_only)
    run_failure = run_page(blocks, workdir, slow=slow)
    if run_failure is not None:
        failures.append(run_failure)
    if failures:
        pytest.fail("\n\n".join(failures), pytrace=False)


@pytest.mark.parametrize("page", PAGES, ids=page_name)
def test_page_examples(page: Path, tmp_path: Path) -> None:
    _check_page(page, tmp_path / "work", slow=False)


@pytest.mark.slow
@pytest.mark.parametrize("page", [page for page in PAGES if _has_slow_blocks(page)], ids=page_name)
def test_page_examples_with_slow_blocks(page: Path, tmp_path: Path) -> None:
    _check_page(page, tmp_path / "work", slow=True)


def test_example_counts() -> None:
    """What the per-page tests cover (shown with -s); the collector finds examples to run and lines to parse."""
    executed = skipped = slow = rpt_lines = 0
    for page in PAGES:
        blocks = page_blocks(page)
        executed += sum(block.marker is None for block in blocks)
        skipped += sum(block.marker == "skip" for block in blocks)
        slow += sum(block.marker == "slow" for block in blocks)
        rpt_lines += sum(len(rpt_commands(block)) for block in blocks if block.marker is not None)
    print(
        f"\ndoc examples on {len(PAGES)} pages: {executed} executed, {skipped} parsed only (skip), "
        f"{slow} slow (parsed in the fast suite), {rpt_lines} rpt command lines parsed"
    )
    assert executed >= 1
    assert rpt_lines >= 1


PAGE = """\
# A page

```bash
$ rpt train --method ippo \\
    --timesteps 10   # a comment
```

<!-- example: skip -->

```console
$ E=tests/convention_env.py:parallel_env
$ rpt train --env $E --out "runs/a b" && rpt show runs/x | head 2>&1
output that is no command
```

Text, then a block that is no example:

```toml
[train]
```

<!-- example: slow -->
```python
print("slow")
```

- In a list:

  ```sh
  rpt eval runs/x
  ```
"""


def test_the_collector_reads_the_conventions() -> None:
    blocks = find_blocks(PAGE, "page.md")
    assert [(b.line, b.info, b.marker) for b in blocks] == [
        (3, "bash", None),
        (10, "console", "skip"),
        (23, "python", "slow"),
        (29, "sh", None),
    ]
    first, console, _, listed = blocks
    assert rpt_commands(first) == [["train", "--method", "ippo", "--timesteps", "10"]]
    assert first.script() == "rpt train --method ippo \\\n    --timesteps 10   # a comment\n"
    assert rpt_commands(console) == [
        ["train", "--env", "tests/convention_env.py:parallel_env", "--out", "runs/a b"],
        ["show", "runs/x"],
    ]
    assert "output" not in console.script()
    assert listed.text == "rpt eval runs/x\n"


@pytest.mark.parametrize(
    ("page", "error"),
    [
        ("<!-- example: skpi -->\n```bash\nrpt show x\n```\n", "unknown marker 'example: skpi'"),
        ("<!-- examples: skip -->\n```bash\nrpt show x\n```\n", "malformed marker"),
        ("<!-- example: skip -->\nSome text.\n```bash\nrpt show x\n```\n", "is not followed by a block"),
        ("<!-- example: skip -->\n```text\nrpt show x\n```\n", "marks a text block"),
        ("```bash\nrpt show x\n```\n<!-- example: slow -->\n", "is not followed by a block"),
    ],
)
def test_a_marker_that_marks_nothing_is_an_error(page: str, error: str) -> None:
    with pytest.raises(MarkerError, match=error):
        find_blocks(page, "page.md")


def test_a_renamed_option_fails_the_parse_check() -> None:
    check_rpt_command(shlex.split("train --method ippo --timesteps 10"))
    with pytest.raises(typer.TyperException, match="No such option: --timestepz"):
        check_rpt_command(shlex.split("train --method ippo --timestepz 10"))
    with pytest.raises(typer.TyperException, match="No such command 'trian'"):
        check_rpt_command(shlex.split("trian --method ippo"))
    page = "<!-- example: skip -->\n```bash\nrpt train --method ippo --timestepz 10  # renamed\n```\n"
    (failure,) = parse_failures(find_blocks(page, "renamed.md"))
    assert failure.startswith("renamed.md:2 (bash block starting 'rpt train --method ippo --timestepz 10")
    assert "No such option: --timestepz" in failure


def test_a_renamed_option_fails_an_executed_block(tmp_path: Path) -> None:
    page = "# Renamed\n\n```bash\nrpt eval --episodez 1 x\n```\n"
    failure = run_page(find_blocks(page, "renamed.md"), tmp_path / "work")
    assert failure is not None
    assert failure.startswith("renamed.md:3 (bash block starting 'rpt eval --episodez 1 x') exited 2")
    assert "No such option: --episodez" in failure


def test_the_blocks_of_a_page_share_one_working_directory(tmp_path: Path) -> None:
    venv_rpt = Path(sys.executable).parent / "rpt"
    page = (
        "```bash\ntest -f experiments/paper.toml && test -f tests/convention_env.py\n"
        f'test "$(command -v rpt)" = {shlex.quote(str(venv_rpt))}\necho made > made.txt\n```\n'
        "<!-- example: slow -->\n```bash\nfalse\n```\n"
        '```python\nassert open("made.txt").read() == "made\\n"\n```\n'
    )
    blocks = find_blocks(page, "page.md")
    assert run_page(blocks, tmp_path / "work") is None
    failure = run_page(blocks, tmp_path / "again", slow=True)
    assert failure is not None and failure.startswith("page.md:7 (bash block starting 'false') exited 1")


def test_a_failing_python_block_shows_its_traceback(tmp_path: Path) -> None:
    failure = run_page([Block("page.md", 1, "python", None, "raise SystemExit('the reason')\n")], tmp_path / "w")
    assert failure is not None and "the reason" in failure
