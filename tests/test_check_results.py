"""``make check-results`` (issue 11): a results folder the README cites fails the check once the training or
evaluation code, or experiments/paper.toml, changed after its runs were made (or the report code after its
report), and passes while only other files changed. Each test builds a throwaway git repository."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from rpt_cli import provenance
from rpt_cli.provenance import check_results, write_provenance

FOLDER = "experiments/results/study"


def git(repo: Path, *args: str) -> str:
    return subprocess.run(["git", *args], cwd=repo, capture_output=True, text=True, check=True).stdout.strip()


def commit(repo: Path, files: dict[str, str], message: str) -> str:
    for rel, text in files.items():
        path = repo / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    git(repo, "add", "-A")
    git(repo, "commit", "-q", "-m", message)
    return git(repo, "rev-parse", "HEAD")


def make_runs(
    repo: Path, revision: str, *, dirty: bool = False, names: tuple[str, ...] = ("ippo_seed0", "rpt_seed0")
) -> list[Path]:
    """Run folders (outside the repository, as runs/ is) whose versions.json and one eval sidecar say ``revision``."""
    runs = []
    for name in names:
        run = repo.parent / "runs" / name
        (run / "eval").mkdir(parents=True)
        version = {"git_revision": revision, "git_dirty": dirty, "seeding": "rpt-seedtree-1"}
        (run / "versions.json").write_text(json.dumps({"python": "3.11", "seed": 0, **version}))
        sidecar = {"kind": "rpt-eval", "versions": {"numpy": "2", **version}}
        (run / "eval" / "selfplay_stochastic.json").write_text(json.dumps(sidecar))
        runs.append(run)
    return runs


@pytest.fixture
def repo(tmp_path: Path) -> Path:
    """A repository whose README cites experiments/results/study, made (runs and report) at its first commit."""
    repo = tmp_path / "repo"
    repo.mkdir()
    git(repo, "init", "-q")
    git(repo, "config", "user.name", "test")
    git(repo, "config", "user.email", "test@example.com")
    git(repo, "config", "commit.gpgsign", "false")
    files = {
        "rpt_cli/train.py": "STEPS = 1\n",
        "rpt_cli/report.py": "TABLE = 1\n",
        "rpt_cli/provenance.py": "CHECK = 1\n",
        "envs/x.py": "REWARD = 1\n",
        "experiments/paper.toml": "timesteps = 100\n",
        "experiments/results/README.md": "the results folders\n",
        "README.md": f"Results: `{FOLDER}/` (see `{FOLDER}/README.md`), and experiments/results/README.md.\n",
        "tests/test_x.py": "",
        f"{FOLDER}/results.csv": "a,b\n",
    }
    rev = commit(repo, files, "first")
    write_provenance(repo / FOLDER, make_runs(repo, rev), root=repo)
    git(repo, "add", "-A")
    git(repo, "commit", "-q", "-m", "results")
    return repo


def test_committed_folder_passes(repo: Path) -> None:
    assert check_results(repo) == []
    meta = json.loads((repo / FOLDER / "provenance.json").read_text())
    assert meta["consistent"] is True and meta["report_dirty"] is False
    assert meta["runs_revision"] == git(repo, "rev-parse", "HEAD~1")
    assert meta["report_revision"] == meta["runs_revision"]
    assert [r["name"] for r in meta["runs"]] == ["ippo_seed0", "rpt_seed0"]
    assert {r["seeding"] for r in meta["runs"]} == {"rpt-seedtree-1"}


def test_folder_made_one_commit_before_a_change_to_rpt_cli_fails(repo: Path) -> None:
    commit(repo, {"rpt_cli/train.py": "STEPS = 2\n"}, "change training")
    problems = check_results(repo)
    assert len(problems) == 1
    assert FOLDER in problems[0] and "rpt_cli/train.py" in problems[0] and "runs made at" in problems[0]
    assert "make reproduce" in problems[0]


@pytest.mark.parametrize("changed", ["envs/x.py", "experiments/paper.toml"])
def test_change_to_env_or_paper_config_fails(repo: Path, changed: str) -> None:
    commit(repo, {changed: "CHANGED = 1\n"}, "change")
    problems = check_results(repo)
    assert len(problems) == 1 and changed in problems[0] and "runs made at" in problems[0]


def test_change_to_report_code_fails_on_the_report_not_the_runs(repo: Path) -> None:
    commit(repo, {"rpt_cli/report.py": "TABLE = 2\n"}, "change report")
    problems = check_results(repo)
    assert len(problems) == 1
    assert "report made at" in problems[0] and "rpt_cli/report.py" in problems[0] and "rerun rpt report" in problems[0]


def test_changes_outside_the_watched_code_pass(repo: Path) -> None:
    commit(
        repo,
        {
            "README.md": f"Still citing `{FOLDER}/`, now with more words.\n",
            "tests/test_x.py": "def test(): pass\n",
            "rpt_cli/provenance.py": "CHECK = 2\n",
            "experiments/results/README.md": "reworded\n",
        },
        "docs and tests",
    )
    assert check_results(repo) == []


def test_dirty_run_fails(repo: Path) -> None:
    runs = make_runs(repo, git(repo, "rev-parse", "HEAD"), dirty=True, names=("dirty_seed0",))
    write_provenance(repo / FOLDER, runs, root=repo)
    meta = json.loads((repo / FOLDER / "provenance.json").read_text())
    assert meta["consistent"] is False and meta["runs_revision"] is None
    problems = check_results(repo)
    assert len(problems) == 1 and "dirty_seed0" in problems[0] and "uncommitted" in problems[0]


@pytest.mark.parametrize("between", ["README.md", "rpt_cli/render.py"])
def test_runs_at_two_revisions_of_the_same_run_code_pass(repo: Path, between: str) -> None:
    """A study resumed after a commit that changed no run code (docs; the frame-drawing module): one study,
    dated by its newest revision."""
    old = git(repo, "rev-parse", "HEAD~1")
    text = f"Reworded, still citing `{FOLDER}`.\n" if between == "README.md" else "DRAWN = 2\n"
    new = commit(repo, {between: text}, "no run code")
    runs = make_runs(repo, old, names=("a_seed0",)) + make_runs(repo, new, names=("b_seed0",))
    write_provenance(repo / FOLDER, runs, root=repo)
    meta = json.loads((repo / FOLDER / "provenance.json").read_text())
    assert meta["consistent"] is True and meta["runs_revision"] == new
    assert meta["runs_revisions"] == sorted([old, new])
    git(repo, "add", "-A")
    git(repo, "commit", "-q", "-m", "results")
    assert check_results(repo) == []


def test_runs_at_two_revisions_of_different_run_code_fail(repo: Path) -> None:
    old = git(repo, "rev-parse", "HEAD~1")
    new = commit(repo, {"rpt_cli/train.py": "STEPS = 2\n"}, "change training")
    runs = make_runs(repo, old, names=("a_seed0",)) + make_runs(repo, new, names=("b_seed0",))
    write_provenance(repo / FOLDER, runs, root=repo)
    meta = json.loads((repo / FOLDER / "provenance.json").read_text())
    assert meta["consistent"] is False and meta["runs_revision"] is None
    problems = check_results(repo)
    assert any("different revisions of the run code" in p and "a_seed0" in p and "b_seed0" in p for p in problems)
    assert provenance.same_run_code(repo, [old, new]) is None
    assert provenance.same_run_code(repo, [new]) == new


def test_runs_of_different_run_code_joined_by_a_same_bits_record_pass_when_dated(repo: Path) -> None:
    """A study staged over revisions whose run code differs, where a committed same-bits record shows they train
    equal bits: every revision is named in one dated citation ('runs at A and B'); without the record it fails."""
    from rpt_cli.samebits import RECORDS
    from rpt_cli.store import run_code_fingerprint

    old = git(repo, "rev-parse", "HEAD~1")
    new = commit(repo, {"rpt_cli/train.py": "STEPS = 2  # same bits, other text\n"}, "reword training")
    runs = make_runs(repo, old, names=("a_seed0",)) + make_runs(repo, new, names=("b_seed0",))
    write_provenance(repo / FOLDER, runs, root=repo)
    report = json.loads((repo / FOLDER / "provenance.json").read_text())["report_revision"][:7]
    cite = f"Study: `{FOLDER}/` (runs at {old[:7]} and {new[:7]}, report at {report}).\n"
    commit(repo, {"README.md": cite}, "cite the study")
    assert any("different revisions of the run code" in p for p in check_results(repo))
    record = {"run_code_a": run_code_fingerprint(old, repo), "run_code_b": run_code_fingerprint(new, repo),
              "equal": True}  # fmt: skip
    commit(repo, {f"{RECORDS}/{old[:12]}-{new[:12]}.json": json.dumps(record)}, "same-bits record")
    assert check_results(repo) == []
    commit(repo, {"README.md": f"Study: `{FOLDER}/` (runs at {new[:7]}, report at {report}).\n"}, "one revision")
    assert any(f"runs were made at {old[:12]}" in p for p in check_results(repo))


IMPORTS_RENDER = (
    r"^\s*(from rpt_cli\.render import|from rpt_cli import render|import rpt_cli\.render|from \.render import"
    r"|from \. import render)"
)


def test_only_the_cli_imports_the_frame_drawing_module() -> None:
    """``rpt_cli/render.py`` is left out of the run code (``NO_NUMBERS``) because nothing that trains, evaluates
    or reports imports it; this fails the day something does."""
    root = Path(provenance.ROOT)
    importers = sorted(
        str(path.relative_to(root))
        for folder in ("rpt_cli", "envs")
        for path in (root / folder).rglob("*.py")
        if re.search(IMPORTS_RENDER, path.read_text(), re.MULTILINE)
    )
    assert importers == ["rpt_cli/cli.py"]
    assert ":(exclude)rpt_cli/render.py" in provenance.RUN_PATHS


def test_report_made_from_uncommitted_report_code_fails(repo: Path) -> None:
    runs = [repo.parent / "runs" / n for n in ("ippo_seed0", "rpt_seed0")]
    (repo / "rpt_cli/report.py").write_text("TABLE = 3\n")  # uncommitted
    write_provenance(repo / FOLDER, runs, root=repo)
    problems = check_results(repo)
    assert len(problems) == 1 and "report_dirty" in problems[0]


def test_report_written_into_a_tracked_results_folder_is_not_dirty(repo: Path) -> None:
    runs = [repo.parent / "runs" / n for n in ("ippo_seed0", "rpt_seed0")]
    (repo / FOLDER / "results.csv").write_text("a,b\n1,2\n")  # uncommitted: the report's own output
    (repo / "experiments/results/README.md").write_text("being edited\n")
    write_provenance(repo / FOLDER, runs, root=repo)
    assert json.loads((repo / FOLDER / "provenance.json").read_text())["report_dirty"] is False
    assert check_results(repo) == []


def test_missing_provenance_fails(repo: Path) -> None:
    (repo / FOLDER / "provenance.json").unlink()
    problems = check_results(repo)
    assert len(problems) == 1 and FOLDER in problems[0] and "no provenance.json" in problems[0]


def test_cited_but_missing_folder_fails(repo: Path) -> None:
    commit(repo, {"README.md": f"`{FOLDER}/` and `experiments/results/gone/`.\n"}, "cite more")
    problems = check_results(repo)
    assert problems == [
        "README.md cites experiments/results/gone, which does not exist; regenerate the folder (make reproduce) "
        "or drop the citation"
    ]


def test_unknown_revision_fails_with_a_clear_message(repo: Path) -> None:
    path = repo / FOLDER / "provenance.json"
    meta = json.loads(path.read_text())
    meta["report_revision"] = "0" * 40
    path.write_text(json.dumps(meta))
    problems = check_results(repo)
    assert len(problems) == 1 and "not in this clone" in problems[0] and "000000000000" in problems[0]


def test_watched_paths() -> None:
    assert "experiments/paper.toml" in provenance.RUN_PATHS and "envs/" in provenance.RUN_PATHS
    for module in ("rpt_cli/report.py", "rpt_cli/stats.py", "rpt_cli/plots.py", "rpt_cli/provenance.py"):
        assert f":(exclude){module}" in provenance.RUN_PATHS
    assert set(provenance.REPORT_PATHS) == {"rpt_cli/report.py", "rpt_cli/stats.py", "rpt_cli/plots.py"}


def test_cli_exit_codes(repo: Path) -> None:
    cmd = [sys.executable, "-m", "rpt_cli.provenance", "check", "--root", str(repo)]
    ok = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert ok.returncode == 0 and ok.stdout.startswith(
        f"1 results folders match the code or their dated citations: {FOLDER} (runs "
    )
    commit(repo, {"rpt_cli/train.py": "STEPS = 2\n"}, "change training")
    bad = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert bad.returncode == 1 and "rpt_cli/train.py" in bad.stderr and len(bad.stderr.splitlines()) == 1


def _cite(repo: Path, text: str) -> None:
    commit(repo, {"README.md": text, "rpt_cli/train.py": "STEPS = 2\n"}, "change training, cite the study")


@pytest.mark.parametrize(
    "form",
    ["`{f}/` (runs at {r})", "[`{f}/`]({f}/) (runs at {r})", "{f} (runs at {r}), and {f}/README.md (runs at {r})"],
)
def test_dated_citation_holds_the_folder_to_its_revision(repo: Path, form: str) -> None:
    """After a training change, a folder cited with the revision that made it passes; cited bare, it fails."""
    made = git(repo, "rev-parse", "HEAD~1")[:7]
    _cite(repo, "Old study: " + form.format(f=FOLDER, r=made) + ".\n")
    assert check_results(repo) == []
    commit(repo, {"README.md": "Old study: " + form.format(f=FOLDER, r=made) + f"; also `{FOLDER}`.\n"}, "bare")
    problems = check_results(repo)
    assert len(problems) == 1 and "runs made at" in problems[0]


def test_dated_citation_with_another_revision_fails(repo: Path) -> None:
    head = git(repo, "rev-parse", "HEAD")[:9]
    _cite(repo, f"Old study: `{FOLDER}` (runs at {head}).\n")
    problems = check_results(repo)
    assert len(problems) == 1 and f"cited as 'runs at {head}'" in problems[0] and "cite the revision" in problems[0]


def test_dated_report_holds_the_report_to_its_revision(repo: Path) -> None:
    """A folder whose report predates a change to the report code passes when the citation dates the report as
    well ('report at <sha>'), fails with another report revision, and fails undated."""
    meta = json.loads((repo / FOLDER / "provenance.json").read_text())
    runs, report = meta["runs_revision"][:7], meta["report_revision"][:7]
    commit(repo, {"rpt_cli/report.py": "TABLES = 2\n"}, "change the report")
    problems = check_results(repo)
    assert len(problems) == 1 and "report made at" in problems[0]
    _cite(repo, f"Old study: `{FOLDER}/` (runs at {runs}, report at {report}).\n")
    assert check_results(repo) == []
    later = git(repo, "rev-parse", "HEAD")[:7]
    _cite(repo, f"Old study: `{FOLDER}/` (runs at {runs}, report at {later}).\n")
    problems = check_results(repo)
    assert len(problems) == 1 and f"cited as 'report at {later}'" in problems[0]


def test_what_studies_write_does_not_make_the_code_dirty(repo: Path) -> None:
    """A study in progress rewrites its results folder, its store and same-bits records between its own jobs
    (make study-conventions writes the lever game's report before the Lewis game trains): the code that runs is
    still the revision's. A changed protocol or module is not."""
    for rel in (f"{FOLDER}/results.csv", "experiments/store/s/store.json", "experiments/same_bits/a-b.json"):
        commit(repo, {rel: "x\n"}, f"track {rel}")
        (repo / rel).write_text("changed\n")
    assert provenance.code_revision(repo)["git_dirty"] is False
    (repo / "experiments/paper.toml").write_text("timesteps = 7\n")
    assert provenance.code_revision(repo)["git_dirty"] is True
