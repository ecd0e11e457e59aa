"""experiments/study_cost.py: job kinds, core time and busy fraction of a sweep record, against hand sums."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import load_script

study_cost = load_script(Path(__file__).parents[1] / "experiments/study_cost.py", "study_cost")

RECORD = {
    "scale": 0.1,
    "workers": 2,
    "wall_seconds": 100.0,
    "wall_seconds_total": 400.0,  # two invocations: 300 s, then 100 s after a resume
    "jobs": [
        {"id": "train:rpt_seed0", "status": "done", "seconds": 50.0, "seconds_total": 300.0},
        {"id": "train:rpt_seed1", "status": "done", "seconds": 100.0, "seconds_total": 200.0},
        {"id": "train:shared-ppo_seed0", "status": "done", "seconds": 60.0, "seconds_total": 60.0},
        {"id": "zsc-curve:rpt_seed0", "status": "done", "seconds": 40.0},
        {"id": "crossplay", "status": "pending", "seconds": 0.0, "seconds_total": 0.0},
    ],
}


def test_kinds_core_time_and_busy_fraction() -> None:
    s = study_cost.summarize(RECORD, cores=2)
    assert s["kinds"] == {
        "train rpt": {"jobs": 2, "mean_s": 250.0, "total_s": 500.0},
        "train shared-ppo": {"jobs": 1, "mean_s": 60.0, "total_s": 60.0},
        "zsc-curve": {"jobs": 1, "mean_s": 40.0, "total_s": 40.0},
    }
    assert s["job_seconds"] == 600.0 and s["wall_seconds"] == 400.0
    assert s["busy"] == pytest.approx(600 / 800)
    assert (s["jobs_done"], s["jobs"]) == (4, 5)


def test_cli_prints_the_table_and_refuses_a_missing_record(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "sweep.json"
    path.write_text(json.dumps(RECORD))
    assert study_cost.main([str(path)]) == 0
    out = capsys.readouterr().out
    assert "| train rpt | 2 | 250 | 0.14 |" in out and "busy 75.0% of 2 cores" in out
    assert study_cost.main([str(tmp_path / "none.json")]) == 2
    assert "cannot read" in capsys.readouterr().err


def test_a_store_counts_the_jobs_its_invocations_ran_and_those_taken_apart(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A store whose study took jobs from another (rpt sweep --reuse-store): their seconds were spent there, so
    the job time and the busy fraction are those of the jobs its own invocations ran."""
    manifest = {
        "jobs": {
            "train:ddqn_seed100": {"status": "done", "seconds": 2000.0},  # taken
            "train:shared-ppo-one-network_seed0": {"status": "done", "seconds": 300.0},
            "eval:shared-ppo-one-network_seed0": {"status": "done", "seconds": 6.0},
        },
        "invocations": [{"wall_seconds": 200.0, "workers": 2,
                         "jobs_run": ["train:shared-ppo-one-network_seed0", "eval:shared-ppo-one-network_seed0"]}],
    }  # fmt: skip
    s = study_cost.summarize(manifest, cores=2)
    assert s["job_seconds"] == 306.0 and s["busy"] == pytest.approx(306 / 400)
    assert (s["taken_jobs"], s["taken_seconds"]) == (1, 2000.0) and s["jobs"] == 2
    path = tmp_path / "store.json"
    path.write_text(json.dumps(manifest))
    assert study_cost.main([str(path)]) == 0
    assert "taken from another study's store, not run here: 1 jobs, 0.56 core-h there" in capsys.readouterr().out
