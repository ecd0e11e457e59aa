"""Where a study's files go and how they name each other: the protocol's report belongs to the protocol's ``out``
(a sweep with another ``--out`` reports into ``<out>/report``), a sweep refuses in one line to write its report over
a folder it did not make, and every path a report folder records (report.json, partners.csv, sweep.json) is
relative to that folder, never absolute."""

from __future__ import annotations

import json
import shutil
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
from conftest import rpt_in_process

from rpt_cli.errors import RptError
from rpt_cli.provenance import ROOT, recorded_path
from rpt_cli.sweep import expand, run_sweep

#: The committed study's protocol, copied as it is: its [sweep] out and report name the committed study.
CONVENTIONS = ROOT / "experiments" / "conventions.toml"
COMMITTED = Path("experiments/results/conventions")


def strings(value: Any) -> Iterator[str]:
    """Every string in a JSON value."""
    if isinstance(value, str):
        yield value
    elif isinstance(value, dict):
        for v in value.values():
            yield from strings(v)
    elif isinstance(value, list):
        for v in value:
            yield from strings(v)


def files_of(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture
def study(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A checkout-like folder (the current folder) holding a copy of experiments/conventions.toml and a committed
    report of it in experiments/results/conventions, as the repository does; returns the protocol's path (relative,
    as make gives it)."""
    monkeypatch.chdir(tmp_path)
    cfg = Path("experiments/conventions.toml")
    cfg.parent.mkdir()
    shutil.copyfile(CONVENTIONS, cfg)
    COMMITTED.mkdir(parents=True)
    (COMMITTED / "README.md").write_text("the committed study\n")
    (COMMITTED / "results.csv").write_text("label,mean\nippo,2.0\n")
    (COMMITTED / "sweep.json").write_text(json.dumps({"out": "../../../runs/conventions"}) + "\n")
    return cfg


def fake_runner(cfg: Path, calls: list[list[str]], **expand_args: Any):  # type: ignore[no-untyped-def]
    """A runner that completes each job of the sweep by creating its outputs (no training); ``rpt report`` makes
    its --out folder. Every argv it is given goes into ``calls``."""
    outputs = {job.log: job.outputs for job in expand(cfg, **expand_args).jobs}

    def run(argv: Sequence[str], log: Path, cwd: Path) -> int:
        calls.append(list(argv))
        if argv[0] == "report":
            report = Path(argv[argv.index("--out") + 1])
            report.mkdir(parents=True, exist_ok=True)
            (report / "report.json").write_text("{}\n")
        for out in outputs.get(log, []):
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_text("")
        return 0

    return run


def test_a_sweep_with_another_out_reports_beside_its_runs_and_leaves_the_committed_report(study: Path) -> None:
    """experiments/conventions.toml run as a small test sweep with --out elsewhere: the protocol's report folder
    (the committed study) is not touched; the report goes to <out>/report."""
    before = files_of(COMMITTED)
    small = Path("small")
    calls: list[list[str]] = []
    runner = fake_runner(study, calls, seeds=(0,), workers=1, out=small)
    sweep = run_sweep(study, seeds=(0,), workers=1, out=small, runner=runner, echo=lambda _: None)
    assert sweep.report_dir == small / "report"
    report_argv = next(argv for argv in calls if argv[0] == "report")
    assert report_argv[report_argv.index("--out") + 1] == str(small / "report")
    assert files_of(COMMITTED) == before
    # Its record, and the record's copy in the report folder, each name the sweep's folders relative to itself.
    for folder in (small, small / "report"):
        record = json.loads((folder / "sweep.json").read_text())
        assert not [s for s in strings(record) if s.startswith("/")], folder
        assert recorded_path(record["out"], folder) == small
        assert recorded_path(record["config"], folder) == study
        assert [recorded_path(p, folder) for p in record["partners"]] == sweep.partner_runs
        assert {recorded_path(j["log"], folder).parent for j in record["jobs"]} == {small / "logs"}
    assert json.loads((small / "sweep.json").read_text())["out"] == "."
    # --report names the folder; the protocol's own out keeps the protocol's report (make study-conventions).
    assert expand(study, out=small, report=Path("elsewhere")).report_dir == Path("elsewhere")
    assert expand(study, out=Path("runs/conventions")).report_dir == COMMITTED
    assert expand(study).report_dir == COMMITTED


def test_a_report_folder_of_another_study_is_refused_in_one_line(
    study: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A sweep never writes its report into an existing folder it did not make: refused before anything runs,
    unless the folder's sweep.json records this sweep's out (the same study again) or --report names it."""
    (COMMITTED / "sweep.json").write_text(json.dumps({"out": "../../../runs/other"}) + "\n")
    before = files_of(COMMITTED)
    want = (f"error: report folder {COMMITTED} holds the report of another study (runs/other); pass --report "
            f"{COMMITTED} to replace it, or choose another --out\n")  # fmt: skip
    code, out, err = rpt_in_process(capsys, "sweep", str(study), "--seeds", "0", "--dry-run")
    assert (code, out, err) == (2, "", want)
    # Not a dry run: nothing runs, no run folder is made.
    calls: list[list[str]] = []
    with pytest.raises(RptError) as exc:
        run_sweep(study, seeds=(0,), workers=1, runner=fake_runner(study, calls, seeds=(0,)), echo=lambda _: None)
    assert f"error: {exc.value}\n" == want and calls == [] and not Path("runs").exists()
    # A folder of files no sweep made (a report made by hand, say): refused too.
    (COMMITTED / "sweep.json").unlink()
    code, _, err = rpt_in_process(capsys, "sweep", str(study), "--seeds", "0", "--dry-run")
    assert code == 2 and err.count("\n") == 1 and "holds files of no rpt sweep (no sweep.json)" in err, err
    assert files_of(COMMITTED) == {k: v for k, v in before.items() if k != "sweep.json"}
    # Named with --report, it is written; recording this sweep's out, it is this study's report, run again.
    code, _, err = rpt_in_process(capsys, "sweep", str(study), "--seeds", "0", "--dry-run", "--report", str(COMMITTED))
    assert code == 0, err
    (COMMITTED / "sweep.json").write_text(json.dumps({"out": "../../../runs/conventions"}) + "\n")
    code, _, err = rpt_in_process(capsys, "sweep", str(study), "--seeds", "0", "--dry-run")
    assert code == 0, err


def test_report_json_and_partners_csv_name_runs_relative_to_the_report(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """rpt report writes no absolute path: report.json's runs, evaluations and crossplay and partners.csv's
    partner_run are relative to the report folder, and resolve against it to the folders given."""
    run, partner = tmp_path / "runs" / "ippo_seed0", tmp_path / "partners" / "ippo_seed7"
    code, _, err = rpt_in_process(capsys, "train", "--method", "ippo", "--timesteps", "600", "--num-envs", "2",
                                  "--learner-processes", "0", "--no-progress", "--out", str(run))  # fmt: skip
    assert code == 0, err
    shutil.copytree(run, partner)
    for args in (["eval", str(run)], ["eval", str(partner)], ["zsc", str(run), "--partner-run", str(partner)],
                 ["crossplay", str(run), str(partner), "--out", str(tmp_path / "xp")]):  # fmt: skip
        code, _, err = rpt_in_process(capsys, *args, "--episodes", "2", "--no-progress")
        assert code == 0, (args, err)
    report = tmp_path / "results" / "study"
    code, _, err = rpt_in_process(capsys, "report", str(run), "--out", str(report), "--crossplay",
                                  str(tmp_path / "xp"), "--no-baselines", "--window", "2", "--no-progress")  # fmt: skip
    assert code == 0, err
    meta = json.loads((report / "report.json").read_text())
    assert meta["runs"] == ["../../runs/ippo_seed0"] and meta["crossplay"] == "../../xp"
    assert [recorded_path(p, report) for p in meta["runs"]] == [run]
    assert recorded_path(meta["crossplay"], report) == tmp_path / "xp"
    assert {recorded_path(p, report).parent for p in meta["evaluations"]} == {run / "eval"}
    # Only the command, as typed, may hold an absolute path.
    assert not [s for k, v in meta.items() if k != "command" for s in strings(v) if s.startswith("/")]
    partners = pd.read_csv(report / "partners.csv", keep_default_na=False)
    assert list(partners["partner_run"]) == ["../../partners/ippo_seed7"]
    assert recorded_path(partners["partner_run"][0], report) == partner
