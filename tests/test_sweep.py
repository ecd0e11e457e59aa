"""`rpt sweep`: job expansion and dependency order, skipping complete jobs, resuming an interrupted training,
retrying and reporting failures, and the Ray backend giving the same result files as the local one."""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path

import pytest
from conftest import assert_same_results, tiny_config

from rpt_cli.errors import RptError
from rpt_cli.sweep import LocalBackend, execute, expand, parse_seeds, run_sweep


def test_parse_seeds() -> None:
    assert parse_seeds("0-4") == (0, 1, 2, 3, 4)
    assert parse_seeds("0,2,7") == (0, 2, 7) and parse_seeds("3") == (3,)
    for bad in ("a", "4-1", "1,1", "-1"):
        with pytest.raises(RptError):
            parse_seeds(bad)


def test_expansion_and_dependency_order(tmp_path: Path) -> None:
    cfg = tiny_config(tmp_path, ("ippo", "rpt"))
    sweep = expand(cfg, seeds=(0, 1), scale=0.5, workers=2)
    ids = [j.id for j in sweep.jobs]
    runs = ["ddqn_seed100", "rpt_seed0", "rpt_seed1", "ippo_seed0", "ippo_seed1"]
    assert ids[:5] == [f"train:{r}" for r in runs]  # the longest to train first: the partner, then RPT
    for r in runs:
        assert f"eval:{r}" in ids
    for r in runs[1:]:
        assert f"zsc:{r}" in ids and f"zsc-curve:{r}" in ids
    assert "zsc:ddqn_seed100" not in ids and ids[-1] == "crossplay"
    # The cross-play matrix in one part per worker, side by side, then the whole from them.
    assert ids[-3:-1] == ["crossplay-part:1-of-2", "crossplay-part:2-of-2"]
    assert len(ids) == 5 + 5 + 2 * 4 + 2 + 1
    jobs = {j.id: j for j in sweep.jobs}
    whole, part = jobs["crossplay"], jobs["crossplay-part:2-of-2"]
    assert part.argv == [*whole.argv, "--part", "2/2"] and set(part.deps) == {f"train:{r}" for r in runs}
    assert set(whole.deps) == set(part.deps) | {"crossplay-part:1-of-2", "crossplay-part:2-of-2"}
    assert part.outputs[0].name == "part-2-of-2.json"
    # A part is moot once the whole matrix exists (a sweep resumed after it was made), not before.
    assert not part.complete()
    whole.outputs[0].parent.mkdir(parents=True)
    whole.outputs[0].write_text("{}")
    assert part.complete() and whole.complete()
    # One worker: the matrix in one job.
    assert [j.id for j in expand(cfg, seeds=(0, 1), scale=0.5, workers=1).jobs if "crossplay" in j.id] == ["crossplay"]
    position = {j: i for i, j in enumerate(ids)}
    for job in sweep.jobs:
        for dep in job.deps:
            assert position[dep] < position[job.id], (dep, job.id)
    zsc = next(j for j in sweep.jobs if j.id == "zsc:rpt_seed1")
    assert set(zsc.deps) == {"train:rpt_seed1", "train:ddqn_seed100"}
    train = next(j for j in sweep.jobs if j.id == "train:rpt_seed1")
    # --scale halves the budget and the intervals; two workers run single-process trainings.
    argv = train.argv
    assert argv[argv.index("--timesteps") + 1] == "300" and argv[argv.index("--checkpoint-every") + 1] == "150"
    assert argv[argv.index("--learner-processes") + 1] == "0"


def test_protocol_errors(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('[sweep]\nmethods = ["ipo"]\n')
    with pytest.raises(RptError, match="did you mean 'ippo'"):
        expand(bad)
    bad.write_text("[sweep]\nseed = [0]\n")
    with pytest.raises(RptError, match="did you mean 'seeds'"):
        expand(bad)
    bad.write_text("[train]\n")
    with pytest.raises(RptError, match="no \\[sweep\\] table"):
        expand(bad)
    with pytest.raises(RptError, match="--scale"):
        expand(tiny_config(tmp_path), scale=0)


def fake_runner(fail: dict[str, int]):  # type: ignore[no-untyped-def]
    """Completes a job by creating its outputs, except for the first fail[job] attempts of a job."""
    calls: dict[str, int] = {}

    def run(argv: Sequence[str], log: Path, cwd: Path) -> int:
        job = log.stem
        calls[job] = calls.get(job, 0) + 1
        if calls[job] <= fail.get(job, 0):
            return 1
        for out in outputs[job]:
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_text("")
        return 0

    outputs: dict[str, list[Path]] = {}
    return run, calls, outputs


def test_failed_jobs_are_retried_then_reported(tmp_path: Path) -> None:
    sweep = expand(tiny_config(tmp_path), workers=2)
    runner, calls, outputs = fake_runner({"eval_ippo_seed0": 1, "train_ddqn_seed100": 5})
    for job in sweep.jobs:
        assert job.log is not None
        outputs[job.log.stem] = job.outputs
    lines: list[str] = []
    execute(sweep, LocalBackend(2, tmp_path, runner), retries=1, echo=lines.append)
    status = {j.id: j for j in sweep.jobs}
    # A job failing once is retried and completes.
    assert status["eval:ippo_seed0"].status == "done" and status["eval:ippo_seed0"].attempts == 2
    # A job failing every time is tried 1 + retries times, reported, and what needs it is not started.
    assert status["train:ddqn_seed100"].status == "failed" and calls["train_ddqn_seed100"] == 2
    blocked_jobs = ("eval:ddqn_seed100", "zsc:ippo_seed0", "zsc-curve:ippo_seed0", "crossplay-part:1-of-2", "crossplay")
    for blocked in blocked_jobs:
        assert status[blocked].status == "blocked", blocked
        assert blocked.replace(":", "_") not in calls
    assert status["train:ippo_seed0"].status == "done"
    assert any(line.startswith("[retry]") and "eval:ippo_seed0" in line for line in lines)
    assert any(line.startswith("[failed") and "train:ddqn_seed100" in line for line in lines)


def test_local_sweep_end_to_end_and_skip(local_sweep: Path) -> None:
    record = json.loads((local_sweep / "sweep.json").read_text())
    assert {j["status"] for j in record["jobs"]} == {"done"} and record["report"] == "done"
    for f in ("results.csv", "comparisons.csv", "report.md", "bars_stochastic.png", "training_curves.png"):
        assert (local_sweep / "report" / f).is_file(), f
    assert (local_sweep / "crossplay" / "crossplay_matrix.csv").is_file()
    assert (local_sweep / "ippo_seed0" / "eval" / "over_training_zsc_ddqn_all_stochastic.csv").is_file()
    # The report has the cross-play matrix, and a copy of the sweep's record.
    assert (local_sweep / "report" / "crossplay.png").is_file()
    assert "## Cross-play" in (local_sweep / "report" / "report.md").read_text()
    assert json.loads((local_sweep / "report" / "sweep.json").read_text()) == record
    assert len(record["invocations"]) == 1 and record["wall_seconds_total"] == record["wall_seconds"]
    # Started again: every job is complete and skipped; nothing is retrained.
    done_mtime = (local_sweep / "ippo_seed0" / "DONE").stat().st_mtime_ns
    sweep = run_sweep(local_sweep.parent / "local.toml", workers=2, echo=lambda _: None)
    assert {j.status for j in sweep.jobs} == {"skipped (complete)"}
    assert (local_sweep / "ippo_seed0" / "DONE").stat().st_mtime_ns == done_mtime
    # The record keeps both invocations, and each job its seconds over both.
    again = json.loads((local_sweep / "sweep.json").read_text())
    assert [len(i["jobs_run"]) for i in again["invocations"]] == [len(record["jobs"]), 0]
    assert again["invocations"][1]["jobs_skipped"] == len(record["jobs"])
    assert again["wall_seconds_total"] == pytest.approx(record["wall_seconds"] + again["wall_seconds"], abs=0.11)
    for first, second in zip(record["jobs"], again["jobs"], strict=True):
        assert second["seconds"] == 0.0 and second["seconds_total"] == first["seconds_total"] > 0


def test_record_history_from_an_older_record(tmp_path: Path) -> None:
    """A sweep.json without invocations (an older record) becomes the first entry of the history."""
    from rpt_cli.sweep import sweep_record

    sweep = expand(tiny_config(tmp_path))
    old = {"command": "rpt sweep x", "wall_seconds": 100.0, "report": "done",
           "jobs": [{"id": "train:ippo_seed0", "seconds": 40.0}]}  # fmt: skip
    job = next(j for j in sweep.jobs if j.id == "train:ippo_seed0")
    job.attempts, job.seconds, job.status = 1, 5.0, "done"
    rec = sweep_record(sweep, old, command="rpt sweep y", backend="local", wall=10.0, started="t",
                       report_status="done")  # fmt: skip
    assert [i["wall_seconds"] for i in rec["invocations"]] == [100.0, 10.0] and rec["wall_seconds_total"] == 110.0
    assert rec["invocations"][1]["jobs_run"] == ["train:ippo_seed0"]
    by_id = {j["id"]: j for j in rec["jobs"]}
    assert by_id["train:ippo_seed0"]["seconds_total"] == 45.0 and by_id["train:ddqn_seed100"]["seconds_total"] == 0.0


def test_interrupted_sweep_keeps_its_record(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Ctrl-C during a sweep: a one-line error, and sweep.json says which jobs were cut off."""
    import rpt_cli.sweep as sweep_mod

    def interrupted(sweep: sweep_mod.Sweep, *args: object, **kwargs: object) -> None:
        sweep.jobs[0].status, sweep.jobs[0].attempts = "running", 1
        raise KeyboardInterrupt

    monkeypatch.setattr(sweep_mod, "execute", interrupted)
    cfg = tiny_config(tmp_path, name="cut")
    with pytest.raises(RptError, match="sweep interrupted; run the same command again to resume it"):
        run_sweep(cfg, workers=1, echo=lambda _: None)
    record = json.loads((tmp_path / "cut" / "sweep.json").read_text())
    assert record["jobs"][0]["status"] == "interrupted" and record["report"] == "not run (interrupted)"


def test_retry_argv(tmp_path: Path) -> None:
    """A training job whose folder has a checkpoint resumes; one with a config but no checkpoint restarts."""
    from rpt_cli.sweep import _argv_for_attempt

    sweep = expand(tiny_config(tmp_path))
    job = next(j for j in sweep.jobs if j.id == "train:ippo_seed0")
    assert _argv_for_attempt(job) == job.argv
    assert job.run is not None
    job.run.mkdir(parents=True)
    (job.run / "config.toml").write_text("")
    assert _argv_for_attempt(job) == [*job.argv, "--force"]
    (job.run / "checkpoints" / "step_0000000300").mkdir(parents=True)
    (job.run / "checkpoints" / "step_0000000300" / "loop_state.pkl").write_bytes(b"")
    assert _argv_for_attempt(job) == ["train", "--resume", "--out", str(job.run), "--no-progress"]


@pytest.mark.slow
def test_interrupted_training_is_resumed(local_sweep: Path, tmp_path: Path) -> None:
    import shutil

    cfg = tiny_config(tmp_path, name="again")
    out = tmp_path / "again"
    shutil.copytree(local_sweep, out)
    # As if killed after its first checkpoint: no DONE, learners or summary, later checkpoints gone.
    run = out / "ippo_seed0"
    for name in ("DONE", "summary.json"):
        (run / name).unlink()
    shutil.rmtree(run / "learners")
    shutil.rmtree(run / "eval")
    for ckpt in sorted((run / "checkpoints").glob("step_*"))[1:]:
        shutil.rmtree(ckpt)
    sweep = run_sweep(cfg, workers=2, echo=lambda _: None)
    status = {j.id: j.status for j in sweep.jobs}
    assert status["train:ippo_seed0"] == "done" and status["train:ddqn_seed100"] == "skipped (complete)"
    log = (out / "logs" / "train_ippo_seed0.log").read_text()
    assert f"$ rpt train --resume --out {run}" in log
    assert (run / "episodes.csv").read_bytes() == (local_sweep / "ippo_seed0" / "episodes.csv").read_bytes()


def test_existing_run_with_other_settings_is_refused(local_sweep: Path) -> None:
    with pytest.raises(
        RptError, match=r"holds a ddqn run \(seed 100, 600 steps/policy\), not the sweep's ddqn seed 100 at 1,200"
    ):
        run_sweep(local_sweep.parent / "local.toml", scale=2.0, echo=lambda _: None)


@pytest.mark.slow  # about 75 s of Ray start-up on 2 cores (make test-slow, beside the two-node cluster test)
def test_ray_backend_gives_the_local_results(local_sweep: Path, tmp_path: Path) -> None:
    cfg = tiny_config(tmp_path, name="ray")
    run_sweep(cfg, workers=2, backend="ray", echo=lambda _: None)
    assert_same_results(tmp_path / "ray", local_sweep)


def test_unreachable_ray_address_fails_in_one_line_and_writes_nothing(tmp_path: Path) -> None:
    """Nothing listens at the port: one line within seconds (ray.init would retry for minutes), no --out folder."""
    import socket

    pytest.importorskip("ray")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed again when the block ends: nothing listens there
    cfg = tiny_config(tmp_path, name="unreachable")
    for address, match in [(f"127.0.0.1:{port}", r"cannot reach Ray at 127\.0\.0\.1:\d+: .*ray start --head"),
                           ("10.0.0.5", r"is not host:port")]:  # fmt: skip
        with pytest.raises(RptError, match=match):
            run_sweep(cfg, backend="ray", address=address, echo=lambda _: None)
    assert not (tmp_path / "unreachable").exists()


def test_ray_task_error_lands_in_the_jobs_log(tmp_path: Path) -> None:
    """A task that fails before its job runs leaves its reason in the job's log, which the sweep names."""
    from rpt_cli.sweep import Job, RayBackend

    pytest.importorskip("ray")
    backend = RayBackend(1, tmp_path)
    try:
        job = Job("train:x", ["train"], [], [tmp_path / "never"])
        job.log = tmp_path / "logs" / "train_x.log"
        handle = backend.submit(job, ["train", "--help"])
        backend.sys_path = []

        # A task that fails before any job process starts: its working folder does not exist on the node.
        def enter(folder: str) -> int:  # defined here, so Ray ships it by value
            os.chdir(folder)
            return 0

        bad = backend.ray.remote(num_cpus=1, max_retries=0)(enter).remote(str(tmp_path / "no-checkout"))
        backend.logs[bad] = job.log
        results = []
        while len(results) < 2:
            results += backend.wait([h for h in (handle, bad) if h not in dict(results)], timeout=60)
        assert dict(results)[bad] == 1
        text = job.log.read_text()
        assert "ray task failed: " in text and "No such file or directory" in text and "no-checkout" in text
        assert backend.cpus() == 1
    finally:
        backend.close()


def _processes_mentioning(text: str) -> list[int]:
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                if text.encode() in Path(f"/proc/{entry}/cmdline").read_bytes():
                    found.append(int(entry))
            except OSError:
                continue
    return found


@pytest.mark.skipif(not Path("/proc/self/cmdline").exists(), reason="watches the job processes through /proc")
def test_sigterm_to_the_sweep_stops_its_jobs_at_a_checkpoint_and_keeps_the_record(tmp_path: Path) -> None:
    """``kill <sweep pid>`` (a scheduler's pre-emption): the sweep passes SIGTERM to its trainings, which save a
    checkpoint and exit; sweep.json records them as interrupted; no job process outlives the sweep."""
    import signal
    import subprocess
    import sys
    import time

    from rpt_cli.evaluate import checkpoint_names

    cfg = tiny_config(tmp_path, name="term")
    out = tmp_path / "term"
    argv = [sys.executable, "-m", "rpt_cli.cli", "sweep", str(cfg), "--scale", "30", "--workers", "2"]
    proc = subprocess.Popen(argv, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)  # fmt: skip
    try:
        deadline = time.monotonic() + 240
        episodes = [out / "ddqn_seed100" / "episodes.csv", out / "ippo_seed0" / "episodes.csv"]
        while not all(p.is_file() and len(p.read_text().splitlines()) > 3 for p in episodes):
            assert proc.poll() is None and time.monotonic() < deadline, "the trainings did not get going"
            time.sleep(0.2)
        os.kill(proc.pid, signal.SIGTERM)  # the sweep alone, not its process group
        _, err = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode != 0
    assert "sweep terminated; run the same command again to resume it" in err
    record = json.loads((out / "sweep.json").read_text())
    status = {j["id"]: j["status"] for j in record["jobs"]}
    assert status["train:ddqn_seed100"] == "interrupted" and status["train:ippo_seed0"] == "interrupted"
    seconds = {j["id"]: j["seconds_total"] for j in record["jobs"]}
    assert seconds["train:ddqn_seed100"] > 0 and seconds["train:ippo_seed0"] > 0  # their time so far is kept
    assert record["report"] == "not run (terminated)"
    assert checkpoint_names(out / "ddqn_seed100") and checkpoint_names(out / "ippo_seed0")
    assert not (out / "ddqn_seed100" / "DONE").exists()
    assert _processes_mentioning(str(out)) == []
