"""`rpt sweep`: job expansion and dependency order, skipping complete jobs, resuming an interrupted training,
retrying and reporting failures, and the Ray backend giving the same result files as the local one."""

from __future__ import annotations

import json
import os
import time
from collections.abc import Sequence
from pathlib import Path

import pytest
from conftest import assert_same_results, tiny_config

from rpt_cli.errors import RptError
from rpt_cli.sweep import LocalBackend, execute, expand, local_runner, parse_seeds, run_sweep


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
    runs = ["ddqn_seed100", "rpt_seed0", "ippo_seed0", "rpt_seed1", "ippo_seed1"]
    # The partner first, then seed by seed, the longest to train first (RPT); each run's evaluations right after
    # its training, before the next run's, so a study stopped part-way holds evaluated runs of every method.
    assert [i for i in ids if i.startswith("train:")] == [f"train:{r}" for r in runs]
    assert ids[:2] == ["train:ddqn_seed100", "eval:ddqn_seed100"]
    assert ids.index("zsc:rpt_seed0:scripted-greedy") < ids.index("train:ippo_seed0")
    for r in runs:
        assert f"eval:{r}" in ids
    for r in runs[1:]:
        assert f"zsc:{r}:ddqn_seed100" in ids and f"zsc-curve:{r}:ddqn_seed100" in ids
        assert f"zsc:{r}:scripted-greedy" in ids and f"zsc-curve:{r}:scripted-greedy" not in ids
    assert not any(i.startswith("zsc:ddqn_seed100") for i in ids) and ids[-1] == "crossplay"
    # The cross-play matrix in one part per worker, side by side, then the whole from them.
    assert ids[-3:-1] == ["crossplay-part:1-of-2", "crossplay-part:2-of-2"]
    assert len(ids) == 5 + 5 + 3 * 4 + 2 + 1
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
    zsc = next(j for j in sweep.jobs if j.id == "zsc:rpt_seed1:ddqn_seed100")
    assert set(zsc.deps) == {"train:rpt_seed1", "train:ddqn_seed100"}
    assert next(j for j in sweep.jobs if j.id == "zsc:rpt_seed1:scripted-greedy").deps == ["train:rpt_seed1"]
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


def test_a_deadline_starts_trainings_too_long_for_it_but_no_such_evaluation(tmp_path: Path) -> None:
    """A training longer than the time left still starts (it checkpoints at the deadline and resumes in the next
    invocation); an evaluation that would not end in time does not (its work would be lost)."""
    sweep = expand(tiny_config(tmp_path), workers=2)
    runner, _, outputs = fake_runner({})
    for job in sweep.jobs:
        assert job.log is not None
        outputs[job.log.stem] = job.outputs
    execute(sweep, LocalBackend(2, tmp_path, runner), echo=lambda line: None, deadline=time.perf_counter() + 3600,
            estimate=lambda job: 1e6)  # fmt: skip
    trainings = [j for j in sweep.jobs if j.id.startswith("train:")]
    assert trainings and all(j.status == "done" for j in trainings)
    assert all(j.status == "pending" for j in sweep.jobs if not j.id.startswith("train:"))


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
    blocked_jobs = ("eval:ddqn_seed100", "zsc:ippo_seed0:ddqn_seed100", "zsc-curve:ippo_seed0:ddqn_seed100",
                    "crossplay-part:1-of-2", "crossplay")  # fmt: skip
    for blocked in blocked_jobs:
        assert status[blocked].status == "blocked", blocked
        assert blocked.replace(":", "_") not in calls
    assert status["train:ippo_seed0"].status == "done"
    assert status["zsc:ippo_seed0:scripted-greedy"].status == "done"  # a scripted partner needs no training
    assert any(line.startswith("[retry]") and "eval:ippo_seed0" in line for line in lines)
    assert any(line.startswith("[failed") and "train:ddqn_seed100" in line for line in lines)


def test_local_sweep_end_to_end_and_skip(local_sweep: Path) -> None:
    record = json.loads((local_sweep / "sweep.json").read_text())
    assert {j["status"] for j in record["jobs"]} == {"done"} and record["report"] == "done"
    for f in ("results.csv", "comparisons.csv", "report.md", "bars_stochastic.png", "training_curves.png"):
        assert (local_sweep / "report" / f).is_file(), f
    assert (local_sweep / "crossplay" / "crossplay_matrix.csv").is_file()
    assert (local_sweep / "ippo_seed0" / "eval" / "over_training_zsc_ddqn_seed100_all_stochastic.csv").is_file()
    meta = json.loads((local_sweep / "ippo_seed0" / "eval" / "zsc_scripted-greedy_all_stochastic.json").read_text())
    assert meta["partner"] == meta["partner_name"] == "scripted:greedy" and meta["partner_run"] is None
    # At scale 1 both readings of the schedules are one; the record says which was asked.
    assert record["schedules"] == "scaled" and record["schedule_scale"] == 1.0
    assert record["learner_schedules"]["ddqn"] == {
        "random_steps": 40,
        "learning_starts": 150,
        "epsilon_timesteps": 600_000,
    }
    # The report has the cross-play matrix, and a copy of the sweep's record.
    assert (local_sweep / "report" / "crossplay.png").is_file()
    assert "## Cross-play" in (local_sweep / "report" / "report.md").read_text()
    # The copy names the same folders, relative to the report folder.
    copy = json.loads((local_sweep / "report" / "sweep.json").read_text())
    paths = ("config", "out", "partners", "jobs")
    assert {k: v for k, v in copy.items() if k not in paths} == {k: v for k, v in record.items() if k not in paths}
    assert record["out"] == "." and copy["out"] == ".." and copy["partners"] == ["../ddqn_seed100"]
    assert [j["log"] for j in copy["jobs"]] == [f"../{j['log']}" for j in record["jobs"]]
    assert (local_sweep / "report" / copy["config"]).resolve() == (local_sweep / record["config"]).resolve()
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
    # As if killed after its first checkpoint: no DONE, learners or summary, later checkpoints gone. The run is
    # trained again with every checkpoint resumable first (a finished run's keep policies alone); what it trains
    # is the same.
    run = out / "ippo_seed0"
    job = next(j for j in expand(cfg, workers=2).jobs if j.id == "train:ippo_seed0")
    code = local_runner([*job.argv, "--force", "--resumable-checkpoints", "all"], tmp_path / "retrain.log", Path.cwd())
    assert code == 0, (tmp_path / "retrain.log").read_text()
    for name in ("DONE", "summary.json"):
        (run / name).unlink()
    shutil.rmtree(run / "learners")
    shutil.rmtree(run / "eval", ignore_errors=True)  # --force cleared it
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
    checkpoint and exit; sweep.json records them as interrupted; the store holds each training's checkpoint of
    that moment (stored once its process has ended) and the invocation; no job process outlives the sweep."""
    import signal
    import subprocess
    import sys
    import time

    from rpt_cli.runfolder import RunFolder

    cfg = tiny_config(tmp_path, name="term")
    out = tmp_path / "term"
    store = tmp_path / "store"
    argv = [sys.executable, "-m", "rpt_cli.cli", "sweep", str(cfg), "--scale", "30", "--workers", "2",
            "--store", str(store)]  # fmt: skip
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
    assert RunFolder(out / "ddqn_seed100").checkpoint_names() and RunFolder(out / "ippo_seed0").checkpoint_names()
    assert not (out / "ddqn_seed100" / "DONE").exists()
    manifest = json.loads((store / "store.json").read_text())
    for run in ("ddqn_seed100", "ippo_seed0"):
        latest = RunFolder(out / run).checkpoint_names()[-1]
        stored = manifest["jobs"][f"train:{run}"]
        assert stored["status"] == "partial" and f"{run}/checkpoints/{latest}/loop_state.pkl" in stored["files"]
    assert manifest["study"]["complete"] is False and "train:ippo_seed0" in manifest["invocations"][-1]["jobs_run"]
    assert _processes_mentioning(str(out)) == []


# ------------------------------------------------------------------------ schedules that scale with the budget


def _protocol(tmp_path: Path, name: str = "p", **sweep: str) -> Path:
    """The tiny protocol with some [sweep] lines replaced (values as TOML text)."""
    import re

    text = tiny_config(tmp_path, ("ippo", "rpt"), name=name).read_text()
    for key, value in sweep.items():
        line = f"{key} = {value}"
        text, n = re.subn(rf"(?m)^{key} = .*$", line, text)
        if not n:
            text = text.replace("[sweep]\n", f"[sweep]\n{line}\n")
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def _train_config(argv: list[str], monkeypatch: pytest.MonkeyPatch) -> object:
    """The TrainConfig a training job's argv gives `rpt train` (the training itself patched out)."""
    from types import SimpleNamespace

    from typer.testing import CliRunner

    import rpt_cli.train
    from rpt_cli.cli import app

    seen: list[object] = []

    def fake_run(cfg: object, progress: bool = True, **_: object) -> SimpleNamespace:
        seen.append(cfg)
        return SimpleNamespace(env_steps=0, episodes=0, seconds=0.0, out=None)

    monkeypatch.setattr(rpt_cli.train, "run", fake_run)
    result = CliRunner().invoke(app, argv)
    assert result.exit_code == 0, result.output
    return seen[0]


def test_scale_scales_the_dqn_schedules(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Paper protocol at 0.1: the DDQN partner's and RPT's DQN schedules are the same fractions of the budget
    (16k and 600k of 3M -> 1.6k and 60k of 300k; random_steps 1,024 -> 102), in the jobs and in the config train
    resolves from them."""
    from rpt_cli.config import PAPER_TOML

    sweep = expand(PAPER_TOML, seeds=(0,), scale=0.1, out=tmp_path / "out")
    assert sweep.schedules == "scaled" and sweep.schedule_scale == 0.1
    want = {"random_steps": 102, "learning_starts": 1_600, "epsilon_timesteps": 60_000}
    assert sweep.learner_schedules == {"dqn": want, "ddqn": want}
    for job in (j for j in sweep.jobs if j.run is not None):
        assert job.argv[-2:] == ["--schedule-scale", "0.1"], job.id
    partner = next(j for j in sweep.jobs if j.id == "train:ddqn_seed100")
    cfg = _train_config(partner.argv, monkeypatch)
    assert cfg.schedule_scale == 0.1 and cfg.timesteps == 300_000  # type: ignore[attr-defined]
    for algo in ("dqn", "ddqn"):
        hp = cfg.hparams[algo]  # type: ignore[attr-defined]
        assert (hp.random_steps, hp.learning_starts, hp.epsilon_timesteps) == (102, 1_600, 60_000), algo
        assert hp.buffer_size == 10_000 and hp.epsilon_initial == 0.7  # not schedules: unchanged
    # The run's config.toml records the factor and the schedules it trained with; a resume reads them as they are.
    from rpt_cli.config import config_to_toml
    from rpt_cli.runfolder import load_run_config

    run = tmp_path / "run"
    run.mkdir()
    (run / "config.toml").write_text(config_to_toml(cfg))  # type: ignore[arg-type]
    text = (run / "config.toml").read_text()
    assert "schedule_scale = 0.1" in text and "epsilon_timesteps = 60000" in text
    again = load_run_config(run)
    assert again.schedule_scale == 0.1 and again.hparams["ddqn"].learning_starts == 1_600
    # A file that records a factor holds scaled values: not scaled again; a further factor multiplies the record.
    from rpt_cli.config import load_train_config

    scaled = tmp_path / "scaled.toml"
    scaled.write_text("[train]\nschedule_scale = 0.1\n\n[dqn]\nepsilon_timesteps = 60000\n")
    reused = load_train_config(scaled, {"out": tmp_path / "x"})
    assert reused.schedule_scale == 0.1 and reused.hparams["dqn"].epsilon_timesteps == 60_000
    twice = load_train_config(scaled, {"out": tmp_path / "x", "schedule_scale": 0.5})
    assert twice.schedule_scale == 0.05 and twice.hparams["dqn"].epsilon_timesteps == 30_000


def test_truncate_schedules_gives_the_training_jobs_of_before(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """--truncate-schedules: every training job is the argv the sweep gave before schedules scaled (no
    --schedule-scale), so it trains the same bytes; at scale 1 the two readings give the same jobs."""
    from rpt_cli.config import PAPER_TOML

    out = tmp_path / "out"
    sweep = expand(PAPER_TOML, seeds=(0,), scale=0.1, out=out, truncate_schedules=True)
    assert sweep.schedules == "truncated" and sweep.schedule_scale == 1.0
    want = {"random_steps": 1_024, "learning_starts": 16_000, "epsilon_timesteps": 600_000}
    assert sweep.learner_schedules == {"dqn": want, "ddqn": want}
    partner = next(j for j in sweep.jobs if j.id == "train:ddqn_seed100")
    assert partner.argv == [
        "train", "--config", str(PAPER_TOML), "--method", "ddqn", "--seed", "100", "--timesteps", "300000",
        "--checkpoint-every", "25000", "--eval-every", "25000", "--learner-processes", "-1",
        "--out", str(out / "ddqn_seed100"), "--no-progress",
    ]  # fmt: skip
    cfg = _train_config(partner.argv, monkeypatch)
    assert cfg.schedule_scale == 1.0 and cfg.hparams["ddqn"].epsilon_timesteps == 600_000  # type: ignore[attr-defined]
    at_one = [j.argv for j in expand(PAPER_TOML, seeds=(0,), out=out).jobs if j.run is not None]
    assert at_one == [j.argv for j in expand(PAPER_TOML, seeds=(0,), out=out, truncate_schedules=True).jobs
                      if j.run is not None]  # fmt: skip
    assert not any("--schedule-scale" in a for a in at_one)


def _fake_run_folder(run: Path, method: str, seed: int, steps: int, schedule_scale: float | None) -> None:
    run.mkdir(parents=True)
    extra = "" if schedule_scale is None else f"schedule_scale = {schedule_scale!r}\n"
    (run / "config.toml").write_text(f'[train]\nmethod = "{method}"\nseed = {seed}\ntimesteps = {steps}\n{extra}')


def test_a_folder_with_runs_of_the_other_schedule_reading_is_refused(tmp_path: Path) -> None:
    from rpt_cli.sweep import check_existing_runs

    cfg = tiny_config(tmp_path)
    scaled = expand(cfg, scale=0.5)
    _fake_run_folder(scaled.out / "ddqn_seed100", "ddqn", 100, 300, 0.5)
    check_existing_runs(scaled)  # the same reading: reused
    truncated = expand(cfg, scale=0.5, truncate_schedules=True)
    refused = r"ddqn_seed100 was trained with the DQN-family schedules scaled x0\.5 .*but this sweep asks for the "
    with pytest.raises(RptError, match=refused + r"protocol's .*drop --truncate-schedules"):
        check_existing_runs(truncated)
    # A run from before schedules scaled records no factor: it was trained with them as given.
    (scaled.out / "ddqn_seed100" / "config.toml").unlink()
    (scaled.out / "ddqn_seed100").rmdir()
    _fake_run_folder(scaled.out / "ddqn_seed100", "ddqn", 100, 300, None)
    check_existing_runs(truncated)
    with pytest.raises(RptError, match="pass --truncate-schedules to continue that study, or use another --out"):
        check_existing_runs(scaled)
    # The sweep's record says which reading made the runs.
    from rpt_cli.sweep import sweep_record

    rec = sweep_record(truncated, None, command="c", backend="local", wall=1.0, started="t", report_status="done")
    assert rec["schedules"] == "truncated" and rec["schedule_scale"] == 1.0
    assert rec["learner_schedules"]["ddqn"]["learning_starts"] == 150
    rec = sweep_record(scaled, None, command="c", backend="local", wall=1.0, started="t", report_status="done")
    assert rec["schedules"] == "scaled" and rec["learner_schedules"]["ddqn"]["learning_starts"] == 75
    # Paths relative to the folder the record is written in (the sweep's out folder by default).
    assert rec["partners"] == ["ddqn_seed100"] and rec["scripted_partners"] == ["scripted:greedy"]


def test_show_prints_the_schedules_and_the_reading(tmp_path: Path) -> None:
    from rpt_cli.show import render_summary, summarize_run

    run = tmp_path / "ddqn_seed100"
    _fake_run_folder(run, "ddqn", 100, 30_000, 0.01)
    with open(run / "config.toml", "a") as f:
        f.write("\n[ddqn]\nrandom_steps = 10\nlearning_starts = 160\nepsilon_timesteps = 6000\n")
    team = {"method": "ddqn", "slots": ["drone_0"], "pools": [[0]], "targets": ["ddqn_drone_0"],
            "members": [{"name": "ddqn_drone_0", "algo": "ddqn", "slots": [0]}]}  # fmt: skip
    (run / "team.json").write_text(json.dumps(team))
    text = render_summary(summarize_run(run))
    assert "schedules   scaled x0.01 with the budget" in text
    assert "random_steps 10, learning_starts 160, epsilon_timesteps 6,000 (ε: 5.0 time constants in 30,000" in text
    (run / "config.toml").write_text((run / "config.toml").read_text().replace("schedule_scale = 0.01\n", ""))
    assert "not scaled with the budget (rpt sweep --truncate-schedules)" in render_summary(summarize_run(run))


# ------------------------------------------------------------------------------------------ partner population


def test_a_population_of_partners(tmp_path: Path) -> None:
    """K trained partners: K partner trainings, and every method run a ZSC job and a curve with each (after the
    run and that partner), a ZSC job with each scripted partner (after the run alone); the cross-play matrix
    holds every partner."""
    cfg = _protocol(tmp_path, partner_seeds="[100, 101, 102]", scripted_partners='["brake-circle", "greedy"]')
    sweep = expand(cfg, seeds=(0, 1), workers=1)
    jobs = {j.id: j for j in sweep.jobs}
    partners = ["ddqn_seed100", "ddqn_seed101", "ddqn_seed102"]
    methods = ["rpt_seed0", "ippo_seed0", "rpt_seed1", "ippo_seed1"]
    assert [j.id for j in sweep.jobs if j.run is not None] == [f"train:{r}" for r in partners + methods]
    for run in methods:
        for p in partners:
            for kind in ("zsc", "zsc-curve"):
                job = jobs[f"{kind}:{run}:{p}"]
                assert set(job.deps) == {f"train:{run}", f"train:{p}"}
                assert job.argv[job.argv.index("--partner-run") + 1] == str(sweep.out / p)
            assert jobs[f"zsc:{run}:{p}"].outputs[0] == sweep.out / run / "eval" / f"zsc_{p}_all_stochastic.csv"
        for name in ("brake-circle", "greedy"):
            job = jobs[f"zsc:{run}:scripted-{name}"]
            assert job.deps == [f"train:{run}"] and "--partner-run" not in job.argv
            assert job.argv[job.argv.index("--partner") + 1] == f"scripted:{name}"
            assert job.outputs[0].name == f"zsc_scripted-{name}_all_stochastic.csv"
    assert not any(i.startswith(("zsc:ddqn", "zsc-curve:ddqn")) for i in jobs)
    n_zsc = sum(i.startswith("zsc:") for i in jobs)
    assert n_zsc == 4 * (3 + 2) and sum(i.startswith("zsc-curve:") for i in jobs) == 4 * 3
    xp = jobs["crossplay"]
    assert all(str(sweep.out / p) in xp.argv for p in partners)
    assert set(xp.deps) == {f"train:{r}" for r in partners + methods}


def test_odd_population_sizes(tmp_path: Path) -> None:
    # One partner, one seed.
    one = expand(_protocol(tmp_path, "one", partner_seeds="[7]", scripted_partners="[]"), seeds=(0,))
    ids = [j.id for j in one.jobs]
    assert ids.count("train:ddqn_seed7") == 1 and "zsc:ippo_seed0:ddqn_seed7" in ids
    assert not any("scripted" in i for i in ids)
    # No trained partner: scripted ZSC only, nothing waits for a partner.
    none = expand(_protocol(tmp_path, "none", partner_seeds="[]"), seeds=(0,))
    assert [j.id for j in none.jobs if j.id.startswith("zsc")] == ["zsc:rpt_seed0:scripted-greedy",
                                                                    "zsc:ippo_seed0:scripted-greedy"]  # fmt: skip
    assert not any(j.id.startswith("train:ddqn") for j in none.jobs)


def test_partner_protocol_errors(tmp_path: Path) -> None:
    cfg = _protocol(tmp_path, "clash", partner_seeds="[100, 1]")
    with pytest.raises(RptError, match=r"partner's seed 1 is also a method seed; .*set \[sweep\] partner_seeds"):
        expand(cfg, seeds=(0, 1))
    for value, match in [("[100, 100]", "distinct"), ("[-1]", "non-negative"), ('["a"]', "integers")]:
        with pytest.raises(RptError, match=match):
            expand(_protocol(tmp_path, "bad", partner_seeds=value))
    with pytest.raises(RptError, match="did you mean 'scripted:greedy'"):
        expand(_protocol(tmp_path, "bad", scripted_partners='["gredy"]'))
    # The old single-partner key names its successor.
    old = tiny_config(tmp_path, name="old")
    old.write_text(old.read_text().replace("partner_seeds = [100]", "partner_seed = 100"))
    with pytest.raises(RptError, match=r"\[sweep\]: 'partner_seed' is now 'partner_seeds'; write partner_seeds = \["):
        expand(old)
    # Another game: no scripted partner by default, and HeMAC's are refused.
    env = _protocol(tmp_path, "env", scripted_partners="[]")
    env.write_text(env.read_text().replace("[train]\n", '[train]\nenv = "convention_env:parallel_env"\n'))
    assert expand(env).scripted_partners == ()
    env.write_text(env.read_text().replace("scripted_partners = []\n", ""))
    assert expand(env).scripted_partners == ()
    env.write_text(env.read_text().replace("[sweep]\n", '[sweep]\nscripted_partners = ["greedy"]\n'))
    with pytest.raises(RptError, match="'greedy' plays HeMAC only; on an --env game only 'random' exists"):
        expand(env)


def test_cli_refuses_bad_partner_protocols_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from conftest import rpt_in_process

    old = tiny_config(tmp_path, name="old")
    old.write_text(old.read_text().replace("partner_seeds = [100]", "partner_seed = 100"))
    clash = _protocol(tmp_path, "clash", partner_seeds="[0]")
    for cfg, needle in [(old, "'partner_seed' is now 'partner_seeds'"), (clash, "also a method seed")]:
        code, _, err = rpt_in_process(capsys, "sweep", str(cfg), "--dry-run")
        assert code == 2 and needle in err and err.count("\n") == 1 and "Traceback" not in err


def test_the_full_budget_study_is_the_protocol_at_its_own_size() -> None:
    """experiments/full.toml differs from experiments/paper.toml in its [sweep] table alone: one seed, one partner,
    its own folder; every training its runs make is the protocol's."""
    import tomllib

    root = Path(__file__).resolve().parents[1] / "experiments"
    full, paper = (tomllib.loads((root / name).read_text()) for name in ("full.toml", "paper.toml"))
    assert {k: v for k, v in full.items() if k != "sweep"} == {k: v for k, v in paper.items() if k != "sweep"}
    changed = {k for k in full["sweep"].keys() | paper["sweep"].keys() if full["sweep"].get(k) != paper["sweep"].get(k)}
    assert changed == {"seeds", "partner_seeds", "out"}
    assert full["sweep"]["seeds"] == [0] and full["sweep"]["partner_seeds"] == [100]


def test_the_shared_ppo_study_is_the_protocol_with_its_ablations() -> None:
    """experiments/shared_ppo_variants.toml differs from experiments/paper.toml in its [sweep] table alone: shared
    PPO and its ablations, no cross-play, its own folder; so its shared-PPO runs and partners are the 0.1 study's."""
    import tomllib

    root = Path(__file__).resolve().parents[1] / "experiments"
    spv, paper = (tomllib.loads((root / name).read_text()) for name in ("shared_ppo_variants.toml", "paper.toml"))
    assert {k: v for k, v in spv.items() if k != "sweep"} == {k: v for k, v in paper.items() if k != "sweep"}
    changed = {k for k in spv["sweep"].keys() | paper["sweep"].keys() if spv["sweep"].get(k) != paper["sweep"].get(k)}
    assert changed == {"methods", "crossplay", "out"}
    assert spv["sweep"]["methods"][0] == "shared-ppo" and all(
        m.startswith("shared-ppo:") for m in spv["sweep"]["methods"][1:]
    )
