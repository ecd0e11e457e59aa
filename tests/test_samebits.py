"""The same-bits check (python -m rpt_cli.samebits) and the report's rule for runs of several revisions: runs
trained by code that differs are combined only where a committed record shows equal bits."""

from __future__ import annotations

import json
import shutil
import zipfile
from pathlib import Path

import pytest
import torch

from rpt_cli.errors import RptError
from rpt_cli.learners.base import write_policy_zip
from rpt_cli.samebits import compare_runs, equal_code_groups
from rpt_cli.store import run_code_fingerprint


def _rewrite_pth(path: Path, member: str = "policy.pth") -> None:
    """Nudge one weight of a learner zip's policy by one ulp."""
    import io

    with zipfile.ZipFile(path) as z:
        members = {n: z.read(n) for n in z.namelist()}
    params = torch.load(io.BytesIO(members[member]), weights_only=False)
    key = next(iter(params))
    params[key].view(-1)[0] = torch.nextafter(params[key].view(-1)[0], torch.tensor(1e9))
    buf = io.BytesIO()
    torch.save(params, buf)
    members[member] = buf.getvalue()
    with zipfile.ZipFile(path, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)


def test_compare_runs_finds_a_changed_bit_and_not_a_changed_layout(local_sweep: Path, tmp_path: Path) -> None:
    run = local_sweep / "ippo_seed0"
    same = tmp_path / "same"
    shutil.copytree(run, same)
    assert compare_runs(run, same) == {"files_compared": compare_runs(run, same)["files_compared"],
                                       "bit_differences": [], "layout_differences": [], "interval_differences": [],
                                       "equal": True}  # fmt: skip
    # The same bits kept another way (a learner without its optimiser state) is a layout difference only.
    zp = sorted((same / "learners").glob("*.zip"))[0]
    write_policy_zip(zp, optimizer=False)
    (same / "command.txt").write_text("rpt train (another machine)\n")
    result = compare_runs(run, same)
    assert result["equal"] and any("policy.optimizer.pth only in one" in d for d in result["layout_differences"])
    # One ulp of one weight, one byte of episodes.csv: bit differences, each named.
    other = tmp_path / "other"
    shutil.copytree(run, other)
    _rewrite_pth(sorted((other / "learners").glob("*.zip"))[1])
    text = (other / "episodes.csv").read_text()
    (other / "episodes.csv").write_text(text[:-2] + ("1" if text[-2] != "1" else "2") + "\n")
    result = compare_runs(run, other)
    assert not result["equal"]
    assert "episodes.csv differs" in result["bit_differences"]
    assert any(d.endswith(": policy.pth differs") for d in result["bit_differences"])


def test_the_periodic_evaluations_intervals_are_listed_apart_from_what_was_played(
    local_sweep: Path, tmp_path: Path
) -> None:
    """eval_during_training.csv made by a revision whose intervals differ (the same episodes, another interval
    method) differs in ci_low/ci_high alone: an interval difference, the bits equal. Any other column differing
    (a mean) is a bit difference."""
    import pandas as pd

    run = local_sweep / "ippo_seed0"
    for name, column, equal in (("ci", "ci_high", True), ("mean", "mean", False)):
        other = tmp_path / name
        shutil.copytree(run, other)
        path = other / "eval_during_training.csv"
        df = pd.read_csv(path)
        df[column] = df[column] + 0.5
        df.to_csv(path, index=False)
        result = compare_runs(run, other)
        assert result["equal"] is equal, result
        if equal:
            assert result["interval_differences"] == [
                "eval_during_training.csv: ci_low, ci_high differ, every other column is the same"
            ]
        else:
            assert "eval_during_training.csv differs" in result["bit_differences"]


def test_equal_code_groups_join_chains_of_records() -> None:
    records = [{"run_code_a": "A", "run_code_b": "B", "equal": True},
               {"run_code_a": "B", "run_code_b": "C", "equal": True},
               {"run_code_a": "C", "run_code_b": "D", "equal": False}]  # fmt: skip
    groups = equal_code_groups(["A", "C", "D", "A"], records)
    assert sorted(map(sorted, groups)) == [["A", "C"], ["D"]]  # A=B=C: joined through B; C=D shows different bits
    assert equal_code_groups(["A", "D"], []) == [{"A"}, {"D"}]
    assert equal_code_groups(["A", "A"], []) == [{"A"}]


def test_run_code_fingerprint_reads_the_run_code_of_a_revision() -> None:
    """The tree of provenance.RUN_PATHS at a revision: the same for one revision asked twice, none for an unknown
    one. HEAD is in every clone, shallow ones too."""
    fp = run_code_fingerprint("HEAD")
    assert fp is not None and len(fp) == 64 and run_code_fingerprint("HEAD") == fp
    assert run_code_fingerprint("0" * 40) is None


# Two revisions whose run code differs. Their fingerprints are given (what run_code_fingerprint reads from git for
# real revisions), so the test holds in any clone, however much history it has.
OLD, NEW = "1" * 40, "2" * 40
FINGERPRINTS = {OLD: "run-code-old", NEW: "run-code-new"}


def test_the_report_refuses_runs_of_differing_code_without_a_record(
    local_sweep: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import rpt_cli.samebits
    import rpt_cli.store
    from rpt_cli.report import build_report

    monkeypatch.setattr(rpt_cli.store, "run_code_fingerprint", FINGERPRINTS.get)
    runs = []
    for name, rev in (("ippo_seed0", OLD), ("ddqn_seed100", NEW)):
        shutil.copytree(local_sweep / name, tmp_path / "runs" / name)
        versions = tmp_path / "runs" / name / "versions.json"
        doc = json.loads(versions.read_text())
        versions.write_text(json.dumps({**doc, "git_revision": rev, "git_dirty": False}))
        runs.append(tmp_path / "runs" / name)
    records = tmp_path / "records"
    records.mkdir()
    monkeypatch.setattr(rpt_cli.samebits, "RECORDS", records)
    with pytest.raises(RptError) as err:
        build_report(runs, tmp_path / "report", baselines=False)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith("the runs were trained by code that differs (")
    assert msg.endswith(f"no committed same-bits record shows equal bits; run python -m rpt_cli.samebits "
                        f"{OLD[:12]} {NEW[:12]} and commit its record, or retrain")  # fmt: skip
    assert not (tmp_path / "report").exists()
    # With a record that shows equal bits, the runs are combined and the report says which code made each.
    (records / "x.json").write_text(json.dumps({"run_code_a": FINGERPRINTS[OLD], "run_code_b": FINGERPRINTS[NEW],
                                                "equal": True}))  # fmt: skip
    build_report(runs, tmp_path / "report", baselines=False)
    md = (tmp_path / "report" / "report.md").read_text()
    assert "## Code revisions" in md and "committed same-bits records" in md
    assert f"| ippo_seed0 | {OLD[:12]} | — |" in md and f"| ddqn_seed100 | {NEW[:12]} | — |" in md
    # A record that shows different bits joins nothing.
    (records / "x.json").write_text(json.dumps({"run_code_a": FINGERPRINTS[OLD], "run_code_b": FINGERPRINTS[NEW],
                                                "equal": False}))  # fmt: skip
    with pytest.raises(RptError, match="no committed same-bits record shows equal bits"):
        build_report(runs, tmp_path / "again", baselines=False)
