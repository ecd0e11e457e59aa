"""Which revision of rpt made a file: the git revision of the checkout and whether the code that decides what
runs and evaluations produce had uncommitted changes then.

Every results folder records it in ``provenance.json`` (:func:`write_provenance`): the revision its runs were
trained and evaluated at, and the revision its report was made at. :func:`check_results` (``make
check-results``, run by CI) compares them with ``HEAD`` for every ``experiments/results/<name>`` folder the
README cites, so a committed number can't outlive the code that made it.  A citation that names the revision its
runs were made at, ``experiments/results/<name> (runs at <sha>)``, is a dated one: the check then holds the
folder to that revision instead of ``HEAD``, so a README can keep an older study on record while saying which
code made it. Every path a results folder records (``report.json``, ``partners.csv``, ``sweep.json``) is relative
to that folder (:func:`relative_path`; :func:`recorded_path` reads one back)::

    python -m rpt_cli.provenance write FOLDER RUN... [--evaluations DIR ...]
    python -m rpt_cli.provenance check [--readme README.md ...] [--root DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from rpt_cli.errors import RptError
from rpt_cli.runfolder import RunFolder

#: The repository root (this package's parent).
ROOT = Path(__file__).resolve().parent.parent
#: Paths whose uncommitted changes make a revision an incomplete description of the code that ran: the code and
#: the protocols, not what studies write (a report, the study store, same-bits records), which a study in progress
#: changes between its own jobs.
CODE_PATHS = (
    "rpt_cli",
    "envs",
    "experiments",
    ":(exclude)experiments/results",
    ":(exclude)experiments/store",
    ":(exclude)experiments/same_bits",
)

#: Modules that only turn finished runs into tables, statistics and figures. A change to them stales a report
#: (rerun ``rpt report``) but not the runs under it, which took hours; so they are watched on their own.
REPORT_MODULES = ("rpt_cli/report.py", "rpt_cli/stats.py", "rpt_cli/plots.py")
#: This module only records and checks revisions; changing it changes no number, so it is in neither group.
SELF = "rpt_cli/provenance.py"
#: Modules that make no number at all, so in neither group either: ``render.py`` draws episode frames for ``rpt
#: render``, and nothing that trains, evaluates or reports imports it (``tests/test_check_results.py`` holds that).
NO_NUMBERS = (SELF, "rpt_cli/render.py")
#: What training and evaluation produce depends on (git pathspecs): the environment, rpt_cli except the
#: report-only modules and this one, and the study's config. A change here since a folder's runs means the runs
#: must be made again (``make reproduce``).
RUN_PATHS = (
    "envs/",
    "rpt_cli/",
    *(f":(exclude){p}" for p in (*REPORT_MODULES, *NO_NUMBERS)),
    "experiments/paper.toml",
)
#: What a report depends on beyond its runs (git pathspecs). A change here since a folder's report means the
#: report must be made again (``rpt report``) from the same runs.
REPORT_PATHS = REPORT_MODULES
#: The code a report runs (RUN_PATHS and REPORT_PATHS in one; two lists can't be joined, as git drops a path that
#: any ``:(exclude)`` matches). ``report_dirty`` looks at these, never at the results folder the report writes.
REPORT_CODE_PATHS = ("envs/", "rpt_cli/", *(f":(exclude){p}" for p in NO_NUMBERS), "experiments/paper.toml")

PROVENANCE = "provenance.json"
#: ``experiments/results/<name>`` as cited in a README (backticks, links or plain text).
CITED = re.compile(r"experiments/results/([A-Za-z0-9_.-]+)")
#: A dated citation: the folder, then ``(runs at <sha>)`` (after an optional ``/``, backtick or link target), or
#: ``(runs at <sha>, report at <sha>)`` for a folder whose report, too, is kept as an older revision made it. A
#: study whose runs several revisions made names them all: ``(runs at <sha>, <sha> and <sha>, report at <sha>)``.
DATED = re.compile(
    r"experiments/results/([A-Za-z0-9_.-]+?)\.?(?:/[^\s`()\[\]]*)?`?(?:\]\([^)]*\))?\)?\s*"
    r"\(runs at ([0-9a-f]{7,40}(?:(?:,\s*|\s+and\s+)[0-9a-f]{7,40})*)(?:, report at ([0-9a-f]{7,40}))?\)"
)
SHA = re.compile(r"[0-9a-f]{7,40}")
RUNS_FIX = "regenerate the folder (make reproduce)"
REPORT_FIX = "rerun rpt report"


# ------------------------------------------------------------------------------------------------------- paths


def relative_path(path: str | Path, folder: str | Path) -> str:
    """``path`` as a results folder records it: relative to ``folder``, the folder the record is written in, with
    forward slashes (``../../../runs/conventions/ippo_seed0`` from ``experiments/results/conventions``), so a
    committed folder names no machine's absolute paths and still finds its runs in any clone that holds them."""
    return Path(os.path.relpath(os.path.abspath(path), os.path.abspath(folder))).as_posix()


def recorded_path(text: str, folder: str | Path) -> Path:
    """A path a record in ``folder`` holds (:func:`relative_path`), as a path from here; an absolute one, as records
    made before paths were relative hold, stays as it is."""
    return Path(os.path.normpath(Path(folder, text)))


def _git(root: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["git", *args], capture_output=True, text=True, cwd=root, timeout=30, check=False)


def code_revision(root: Path = ROOT, paths: Sequence[str] = CODE_PATHS) -> dict[str, Any]:
    """``{"git_revision": sha | None, "git_dirty": bool | None}`` (None outside a git checkout); dirty means a
    tracked file under ``paths`` (git pathspecs) differs from ``HEAD``."""
    try:
        top = subprocess.run(
            ["git", "rev-parse", "--show-toplevel"], capture_output=True, text=True, cwd=root, timeout=5, check=False
        )
        # An installed copy (site-packages inside some other checkout, say) has no revision of its own.
        if not top.stdout.strip() or Path(top.stdout.strip()).resolve() != Path(root).resolve():
            return {"git_revision": None, "git_dirty": None}
        rev = subprocess.run(
            ["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=root, timeout=5, check=False
        )
        sha = rev.stdout.strip() or None
        if sha is None:
            return {"git_revision": None, "git_dirty": None}
        status = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "--", *paths],
            capture_output=True, text=True, cwd=root, timeout=5, check=False,
        )  # fmt: skip
        return {"git_revision": sha, "git_dirty": bool(status.stdout.strip())}
    except (OSError, subprocess.SubprocessError):
        return {"git_revision": None, "git_dirty": None}


# ------------------------------------------------------------------------------------------------------- write


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return data if isinstance(data, dict) else None


def _sidecars(folder: Path) -> list[dict[str, Any]]:
    """The revisions in the evaluation sidecars directly in ``folder`` (JSON files with a ``versions`` entry)."""
    out: list[dict[str, Any]] = []
    for path in sorted(folder.glob("*.json")) if folder.is_dir() else []:
        meta = _read_json(path)
        if meta is None or not isinstance(meta.get("versions"), dict):
            continue
        versions = meta["versions"]
        out.append(
            {"file": path.name, "git_revision": versions.get("git_revision"), "git_dirty": versions.get("git_dirty")}
        )
    return out


def _run_entry(run: Path) -> dict[str, Any]:
    versions = _read_json(RunFolder(run).versions)
    if versions is None:
        raise RptError(f"{run} has no readable versions.json; is it a run folder (made by rpt train)?")
    return {
        "name": run.name,
        "git_revision": versions.get("git_revision"),
        "git_dirty": versions.get("git_dirty"),
        "seeding": versions.get("seeding"),
        "evaluations": _sidecars(run / "eval"),
    }


def _records(runs: Sequence[dict[str, Any]], evaluations: Sequence[dict[str, Any]]) -> list[tuple[str, Any, Any]]:
    """(what, git_revision, git_dirty) for every run and every evaluation recorded."""

    def files(prefix: str, entries: Sequence[dict[str, Any]]) -> list[tuple[str, Any, Any]]:
        return [(f"{prefix}/{e['file']}", e.get("git_revision"), e.get("git_dirty")) for e in entries]

    out: list[tuple[str, Any, Any]] = []
    for run in runs:
        out.append((run["name"], run.get("git_revision"), run.get("git_dirty")))
        out += files(f"{run['name']}/eval", run.get("evaluations", []))
    for folder in evaluations:
        out += files(folder["folder"], folder.get("files", []))
    return out


def same_run_code(root: Path, revisions: Sequence[str]) -> str | None:
    """The newest of ``revisions`` if the code that makes runs (``RUN_PATHS``) is the same at every one of them and
    it descends from all the others; else None (also where git or a revision is missing)."""
    if len(revisions) == 1:
        return revisions[0]
    if not revisions or not all(_known(root, rev) for rev in revisions):
        return None
    newest = [rev for rev in revisions if all(_descends(root, rev, other) for other in revisions)]
    if not newest:
        return None
    for other in revisions:
        if _git(root, "diff", "--quiet", other, newest[0], "--", *RUN_PATHS).returncode != 0:
            return None
    return newest[0]


def same_bits_recorded(root: Path, revisions: Sequence[str]) -> bool:
    """Whether committed same-bits records (``python -m rpt_cli.samebits``, experiments/same_bits/) join the run
    code of every one of ``revisions``: runs of those revisions train equal bits, though their code differs."""
    from rpt_cli.samebits import RECORDS, equal_code_groups, load_records
    from rpt_cli.store import run_code_fingerprint

    fingerprints = [run_code_fingerprint(rev, Path(root)) for rev in revisions]
    if any(fp is None for fp in fingerprints):
        return False
    return len(equal_code_groups([str(fp) for fp in fingerprints], load_records(Path(root, RECORDS)))) == 1


def _descends(root: Path, rev: str, ancestor: str) -> bool:
    return _git(root, "merge-base", "--is-ancestor", ancestor, rev).returncode == 0


def write_provenance(
    folder: Path, run_folders: Sequence[Path], *, evaluations: Sequence[Path] = (), root: Path = ROOT
) -> Path:
    """Write ``folder/provenance.json``: the revision the runs (and their evaluations, and the evaluation folders
    in ``evaluations``, e.g. a crossplay folder) were made at, and the revision of the report being made now.

    ``runs_revision`` is the one revision they all agree on. Runs made at several revisions (a study resumed after
    a commit) agree when the code that makes runs (``RUN_PATHS``) is the same at all of them: ``runs_revision`` is
    then the newest, which descends from the others. Where that code differs, a revision is unknown or any run
    was made from uncommitted code, it is None and ``consistent`` false (every revision is still listed)."""
    if not run_folders:
        raise RptError("give at least one run folder")
    runs = [_run_entry(Path(r)) for r in run_folders]
    evals = [{"folder": Path(f).name, "files": _sidecars(Path(f))} for f in evaluations]
    records = _records(runs, evals)
    revisions = {rev for _, rev, _ in records}
    clean = all(isinstance(rev, str) and rev for rev in revisions) and all(d is False for _, _, d in records)
    runs_revision = same_run_code(root, sorted(revisions)) if clean else None
    report = code_revision(root, REPORT_CODE_PATHS)
    meta: dict[str, Any] = {
        "kind": "rpt-provenance",
        "runs_revision": runs_revision,
        "runs_revisions": sorted(rev for rev in revisions if isinstance(rev, str) and rev),
        "consistent": runs_revision is not None,
        "runs": runs,
        "evaluations": evals,
        "report_revision": report["git_revision"],
        "report_dirty": report["git_dirty"],
        "run_paths": list(RUN_PATHS),
        "report_paths": list(REPORT_PATHS),
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
    }
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / PROVENANCE
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{PROVENANCE}.")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(json.dumps(meta, indent=2) + "\n")
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise RptError(f"cannot write {path}: {exc.strerror}") from None
    return path


# ------------------------------------------------------------------------------------------------------- check


def cited_folders(root: Path, readmes: Sequence[str | Path] = ("README.md",)) -> tuple[list[str], list[str]]:
    """(every ``experiments/results/<name>`` the README(s) cite, in order of first citation; problems)."""
    names, problems, _ = _citations(root, readmes)
    return names, problems


def _citations(root: Path, readmes: Sequence[str | Path]) -> tuple[list[str], list[str], dict[str, set[str]]]:
    """(cited folders, problems, the revisions each folder is cited at when every citation of it is dated)."""
    names, problems, dated, _ = _citations_with_reports(root, readmes)
    return names, problems, dated


def _citations_with_reports(
    root: Path, readmes: Sequence[str | Path]
) -> tuple[list[str], list[str], dict[str, set[str]], dict[str, set[str]]]:
    """As :func:`_citations`, with the report revisions of the folders whose every citation dates the report."""
    names: dict[str, None] = {}
    problems: list[str] = []
    dated: dict[str, set[str]] = {}
    reports: dict[str, set[str]] = {}
    undated_report: set[str] = set()
    current: set[str] = set()
    for readme in readmes:
        path = Path(root, readme)
        try:
            text = path.read_text()
        except OSError:
            problems.append(f"{readme}: cannot read it; pass an existing README with --readme")
            continue
        # A citation inside a dated one's span (a link's target) is part of it.
        spans = [(m.start(), m.end(), m.group(2), m.group(3)) for m in DATED.finditer(text)]
        for match in CITED.finditer(text):
            rel_here = f"experiments/results/{match.group(1).rstrip('.')}"
            hits = [(rev, rep) for start, end, rev, rep in spans if start <= match.start() < end]
            if hits:
                dated.setdefault(rel_here, set()).update(sha for rev, _ in hits for sha in SHA.findall(rev))
                for _, rep in hits:
                    if rep:
                        reports.setdefault(rel_here, set()).add(rep)
                    else:
                        undated_report.add(rel_here)
            else:
                current.add(rel_here)
            name = match.group(1).rstrip(".")
            rel = f"experiments/results/{name}"
            if not name or rel in names or Path(root, rel).is_file():  # a file beside the folders is no folder
                continue
            if not Path(root, rel).is_dir():
                problems.append(f"{readme} cites {rel}, which does not exist; {RUNS_FIX} or drop the citation")
            names[rel] = None
    dated = {rel: revs for rel, revs in dated.items() if rel not in current}
    reports = {rel: revs for rel, revs in reports.items() if rel in dated and rel not in undated_report}
    return list(names), problems, dated, reports


def _known(root: Path, rev: str) -> bool:
    return _git(root, "cat-file", "-e", f"{rev}^{{commit}}").returncode == 0


def _changed(root: Path, rev: str, paths: Sequence[str]) -> list[str]:
    diff = _git(root, "diff", "--name-only", rev, "HEAD", "--", *paths)
    if diff.returncode != 0:
        raise RptError(f"git diff {rev} HEAD failed: {diff.stderr.strip()}")
    return diff.stdout.split()


def _stale(root: Path, rel: str, what: str, rev: Any, paths: Sequence[str], fix: str) -> list[str]:
    if not isinstance(rev, str) or not rev:
        return [f"{rel}: provenance.json records no {what} revision; {fix}"]
    if not _known(root, rev):
        return [
            f"{rel}: its {what} revision {rev[:12]} is not in this clone (shallow or not fetched? git fetch "
            f"--unshallow); if it was never pushed, {fix}"
        ]
    changed = _changed(root, rev, paths)
    if changed:
        return [f"{rel}: {what} made at {rev[:12]}, since then changed: {', '.join(changed)}; {fix}"]
    return []


def check_folder(root: Path, rel: str, dated: Sequence[str] = (), report_dated: Sequence[str] = ()) -> list[str]:
    """The problems of one results folder (``rel`` relative to ``root``); empty when it matches ``HEAD``, or,
    with ``dated`` (the revisions a README says its runs were made at), when its runs were made at that revision;
    with ``report_dated`` too, when its report was made at the revision the README gives for it."""
    path = Path(root, rel, PROVENANCE)
    if not path.is_file():
        return [f"{rel}: no {PROVENANCE} (which revision made it is unknown); {RUNS_FIX}"]
    meta = _read_json(path)
    if meta is None:
        return [f"{rel}: {PROVENANCE} is not valid JSON; {RUNS_FIX}"]
    runs = meta.get("runs") or []
    if not runs:
        return [f"{rel}: {PROVENANCE} lists no runs; {RUNS_FIX}"]
    problems: list[str] = []
    records = _records(runs, meta.get("evaluations") or [])
    revisions = sorted({rev for _, rev, _ in records if isinstance(rev, str) and rev})
    missing = [what for what, rev, _ in records if not (isinstance(rev, str) and rev)]
    dirty = [what for what, _, d in records if d is not False]
    if missing:
        problems.append(f"{rel}: no git revision recorded for {', '.join(missing)}; {RUNS_FIX}")
    if dirty:
        problems.append(
            f"{rel}: made from uncommitted code (git_dirty) or dirtiness unknown: {', '.join(dirty)}; "
            f"{RUNS_FIX} from a clean checkout"
        )
    unknown = [rev for rev in revisions if not _known(root, rev)]
    shared = same_run_code(root, revisions) if len(revisions) > 1 and not unknown else None
    joined = len(revisions) > 1 and shared is None and not unknown and same_bits_recorded(root, revisions)
    if len(revisions) > 1 and shared is None and not unknown and not joined:
        by_rev = {rev: [what for what, r, _ in records if r == rev] for rev in revisions}
        listed = "; ".join(f"{rev[:12]}: {', '.join(whats)}" for rev, whats in by_rev.items())
        problems.append(f"{rel}: runs made at different revisions of the run code ({listed}); {RUNS_FIX}")
    if meta.get("consistent") is not True and not (missing or dirty or len(revisions) > 1):
        problems.append(f"{rel}: {PROVENANCE} marks its runs inconsistent; {RUNS_FIX}")
    made = [meta["runs_revision"]] if meta.get("runs_revision") else [shared] if shared else revisions
    if dated:
        for rev in made:
            if not isinstance(rev, str) or not any(rev.startswith(d) for d in dated):
                problems.append(
                    f"{rel}: cited as 'runs at {', '.join(sorted(dated))}', but its runs were made at "
                    f"{str(rev)[:12]}; cite the revision that made them"
                )
    else:
        for rev in made:
            problems += _stale(root, rel, "runs", rev, RUN_PATHS, RUNS_FIX)
    if meta.get("report_dirty") is not False:
        problems.append(f"{rel}: report made from uncommitted code (report_dirty); {REPORT_FIX} from a clean checkout")
    if report_dated:
        rep = meta.get("report_revision")
        if not isinstance(rep, str) or not any(rep.startswith(d) for d in report_dated):
            problems.append(
                f"{rel}: cited as 'report at {', '.join(sorted(report_dated))}', but its report was made at "
                f"{str(rep)[:12]}; cite the revision that made it"
            )
    else:
        problems += _stale(root, rel, "report", meta.get("report_revision"), REPORT_PATHS, REPORT_FIX)
    return problems


def cited_documents(root: Path) -> list[str]:
    """The documents whose citations the check holds by default: the README and every page of the manual."""
    return ["README.md", *sorted(str(p.relative_to(root)) for p in Path(root, "docs").glob("*.md"))]


def check_results(repo_root: Path = ROOT, readmes: Sequence[str | Path] = ("README.md",)) -> list[str]:
    """Problems (one line each; empty = every results folder the README(s) cite matches the code at ``HEAD``)."""
    folders, problems, dated, reports = _citations_with_reports(repo_root, readmes)
    for rel in folders:
        if Path(repo_root, rel).is_dir():
            problems += check_folder(repo_root, rel, sorted(dated.get(rel, ())), sorted(reports.get(rel, ())))
    if not folders and not problems:
        problems.append(f"{', '.join(map(str, readmes))} cites no experiments/results/<name> folder")
    return problems


def _summary(root: Path, rel: str, dated: dict[str, set[str]]) -> str:
    meta = _read_json(Path(root, rel, PROVENANCE)) or {}
    revisions = [meta["runs_revision"]] if meta.get("runs_revision") else meta.get("runs_revisions") or [None]
    runs = " and ".join(str(rev)[:7] for rev in revisions)
    status = f"runs {runs}, dated" if rel in dated else f"runs {runs}"
    return f"{rel} ({status}, report {str(meta.get('report_revision'))[:7]})"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rpt_cli.provenance", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="cmd", required=True)
    w = sub.add_parser("write", help="write FOLDER/provenance.json from the run folders that made it")
    w.add_argument("folder", type=Path)
    w.add_argument("runs", type=Path, nargs="+", metavar="RUN")
    w.add_argument("--evaluations", type=Path, action="append", default=[], metavar="DIR",
                   help="a folder of evaluations outside the runs (e.g. crossplay); repeatable")  # fmt: skip
    w.add_argument("--root", type=Path, default=ROOT, help="the repository (default: this checkout)")
    c = sub.add_parser("check", help="fail when a cited results folder is older than the code that made it")
    c.add_argument("--readme", action="append", default=None,
                   help="a document citing the folders; repeatable (default README.md and docs/*.md)")  # fmt: skip
    c.add_argument("--root", type=Path, default=ROOT, help="the repository (default: this checkout)")
    args = parser.parse_args(argv)
    try:
        if args.cmd == "write":
            print(write_provenance(args.folder, args.runs, evaluations=args.evaluations, root=args.root))
            return 0
        readmes = args.readme or cited_documents(args.root)
        problems = check_results(args.root, readmes)
    except RptError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if problems:
        print("\n".join(problems), file=sys.stderr)
        return 1
    folders, _, dated = _citations(args.root, readmes)
    summary = ", ".join(_summary(args.root, f, dated) for f in folders)
    print(f"{len(folders)} results folders match the code or their dated citations: {summary}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
