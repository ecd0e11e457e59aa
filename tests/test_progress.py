"""The progress display of the long commands (``rpt_cli/progress.py``): when it is drawn (``--progress``, a
terminal, ``RPT_FORCE_PROGRESS=1``), that it is drawn on stderr alone and erased at the end, that it changes no
output file and no byte of stdout, that the code beneath a command is silent without it, and that ``rpt sweep``
counts its jobs with it."""

from __future__ import annotations

import io
import re
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

import pytest
from conftest import rpt_in_process, tiny_config

from rpt_cli import progress
from rpt_cli.progress import FORCE_ENV, lifted, shown, task, wanted

rpt = rpt_in_process  # (exit code, stdout, stderr)

#: The cursor and erase sequences rich draws with, and the colours.
_CSI = re.compile(r"\x1b\[(\??)([\d;]*)([A-Za-z])")


def screen(stream: str) -> list[str]:
    """The lines a terminal shows after ``stream``: printable text, carriage return, line feed, cursor up
    (``ESC[nA``) and erase line (``ESC[2K``); other sequences (colours, the cursor shown or hidden) move nothing."""
    lines, row, col, i = [""], 0, 0, 0
    while i < len(stream):
        m = _CSI.match(stream, i)
        if m is not None:
            if m.group(3) == "A":
                row = max(0, row - int(m.group(2) or 1))
            elif m.group(3) == "K":
                lines[row] = ""
            i = m.end()
            continue
        c = stream[i]
        if c == "\r":
            col = 0
        elif c == "\n":
            row, col = row + 1, 0
            if row == len(lines):
                lines.append("")
        else:
            line = lines[row].ljust(col)
            lines[row] = line[:col] + c + line[col + 1 :]
            col += 1
        i += 1
    return lines


def plain(stream: str) -> str:
    """``stream`` without its escape sequences."""
    return _CSI.sub("", stream)


class Terminal(io.StringIO):
    """A captured stream that says it is a terminal."""

    def isatty(self) -> bool:
        return True


@pytest.fixture
def forced(monkeypatch: pytest.MonkeyPatch) -> None:
    """RPT_FORCE_PROGRESS=1, on a terminal type rich draws on whatever the tests run under."""
    monkeypatch.setenv(FORCE_ENV, "1")
    monkeypatch.setenv("TERM", "xterm-256color")
    for name in ("TTY_INTERACTIVE", "TTY_COMPATIBLE"):
        monkeypatch.delenv(name, raising=False)


@pytest.fixture
def unforced(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(FORCE_ENV, raising=False)


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two tiny IPPO runs (seconds each, no checkpoints, learners in this process)."""
    from rpt_cli.config import load_train_config
    from rpt_cli.train import run

    root = tmp_path_factory.mktemp("progress")
    for seed in (0, 1):
        cfg = load_train_config(None, {"method": "ippo", "seed": seed, "timesteps": 200, "num_envs": 2,
                                       "out": root / f"ippo_seed{seed}", "checkpoint_every": 0,
                                       "learner_processes": 0})  # fmt: skip
        run(cfg, progress=False)
    return root


# ------------------------------------------------------------------------------------------------ when it is drawn


def test_wanted_needs_a_terminal_or_the_force_variable(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(FORCE_ENV, raising=False)
    monkeypatch.setenv("TERM", "xterm")
    monkeypatch.setattr(sys, "stderr", io.StringIO())
    assert not wanted() and not wanted(True)  # a pipe, a file, a CI log
    monkeypatch.setattr(sys, "stderr", Terminal())
    assert wanted() and not wanted(False)
    monkeypatch.setenv("TERM", "dumb")  # a terminal that cannot move its cursor
    assert not wanted()
    monkeypatch.setattr(sys, "stderr", io.StringIO())
    monkeypatch.setenv(FORCE_ENV, "1")
    assert wanted()
    assert not wanted(False)  # --no-progress wins over the variable
    monkeypatch.setenv(FORCE_ENV, "0")
    assert not wanted()


def test_a_task_is_inert_without_a_display(unforced: None, capsys: pytest.CaptureFixture[str]) -> None:
    with task("episodes", 5, "episodes") as bar:
        assert not bar.live
        bar.advance()
        bar.done(3)
        bar.describe("more")
    with shown(), task("episodes", 5, "episodes") as bar:  # stderr is captured: no terminal, no display
        assert not bar.live
        bar.advance(5)
    out = capsys.readouterr()
    assert out.out == out.err == ""


def test_rich_is_imported_only_when_a_display_draws() -> None:
    script = (
        "import sys\n"
        "from rpt_cli.progress import shown, task\n"
        "with shown(), task('x', 2, 'u') as t:\n"
        "    t.advance()\n"
        "print('rich.progress' in sys.modules, 'torch' in sys.modules)\n"
    )
    env = {"PATH": "", "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=60,
                       check=False)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert (r.stdout, r.stderr) == ("False False\n", "")
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60, check=False,
                       env={**env, FORCE_ENV: "1", "TERM": "xterm"})  # fmt: skip
    assert r.stdout == "True False\n" and "1/2 u" in plain(r.stderr)


def test_the_display_is_erased_when_the_work_fails(forced: None, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(RuntimeError), shown():
        with task("outer", 3, "phases") as outer, task("inner", 4, "episodes") as inner:
            outer.advance()
            inner.done(2)
            raise RuntimeError("boom")
    err = capsys.readouterr().err
    assert "1/3 phases" in plain(err) and "2/4 episodes" in plain(err)
    assert all(not line.strip() for line in screen(err)), screen(err)


# ------------------------------------------------------------------------------------------------ the commands


def test_eval_draws_frames_on_stderr_when_forced(
    runs: Path, tmp_path: Path, forced: None, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, err = rpt(capsys, "eval", str(runs / "ippo_seed0"), "--episodes", "5", "--out", str(tmp_path / "a.csv"))
    assert code == 0, err
    assert "self-play ippo" in plain(err) and "5/5 episodes" in plain(err)
    # Erased: the terminal shows nothing of it once the command ends.
    assert all(not line.strip() for line in screen(err)), screen(err)
    assert "\x1b" not in out and "episodes" in out  # the table on stdout, without a frame


def test_output_files_and_stdout_are_the_same_with_the_bar_on_or_off(
    runs: Path, tmp_path: Path, forced: None, capsys: pytest.CaptureFixture[str]
) -> None:
    run, partner = str(runs / "ippo_seed0"), str(runs / "ippo_seed1")
    outputs = {}
    for switch in ("--progress", "--no-progress"):
        where = tmp_path / switch.strip("-")
        commands = [
            ("eval", run, "--episodes", "6", "--out", str(where / "eval.csv")),
            ("zsc", run, "--partner", "scripted:greedy", "--episodes", "6", "--out", str(where / "zsc.csv")),
            ("crossplay", run, partner, "--episodes", "2", "--out", str(where / "xp")),
        ]
        streams = []
        for args in commands:
            code, out, err = rpt(capsys, *args, switch)
            assert code == 0, err
            streams.append(out.replace(str(where), "WHERE"))
            assert (err != "") == (switch == "--progress"), (args[0], err)
        files = sorted(p for p in where.rglob("*.csv"))
        outputs[switch] = (streams, {p.relative_to(where): p.read_bytes() for p in files})
    on, off = outputs["--progress"], outputs["--no-progress"]
    assert on[0] == off[0]
    assert len(on[1]) >= 6 and on[1] == off[1]  # eval, zsc and every crossplay table, byte for byte


def test_nothing_more_on_a_captured_stderr_without_the_variable(
    runs: Path, tmp_path: Path, unforced: None, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, err = rpt(capsys, "eval", str(runs / "ippo_seed0"), "--episodes", "3", "--out", str(tmp_path / "a.csv"))
    assert code == 0 and err == "" and "self-play of ippo" in out
    code, _, err = rpt(capsys, "zsc", str(runs / "ippo_seed0"), "--partner", "scripted:greedy", "--episodes", "3",
                       "--out", str(tmp_path / "z.csv"))  # fmt: skip
    assert code == 0 and err == ""


def test_a_refused_input_stays_one_line(
    runs: Path, tmp_path: Path, forced: None, capsys: pytest.CaptureFixture[str]
) -> None:
    for args in (("eval", str(tmp_path / "no-run")),
                 ("eval", str(runs / "ippo_seed0"), "--checkpoint", "step_7"),
                 ("crossplay", str(runs / "ippo_seed0"), "--out", str(tmp_path / "xp")),
                 ("report", str(runs / "ippo_seed0"), "--out", str(tmp_path / "rep"))):  # fmt: skip
        code, _, err = rpt(capsys, *args)
        assert code == 2 and err.startswith("error: ") and err.count("\n") == 1 and "\x1b" not in err, (args, err)


# ------------------------------------------------------------------------------------------------ rpt sweep


def test_sweep_counts_its_jobs_and_its_lines_stay_whole(
    tmp_path: Path, forced: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    from rpt_cli.sweep import expand, run_sweep

    cfg = tiny_config(tmp_path)
    jobs = expand(cfg, workers=2).jobs
    made: dict[str, list[Path]] = {j.log.stem: j.outputs for j in jobs if j.log is not None}
    made["report"] = [tmp_path / "sweep" / "report" / "report.md"]

    def runner(argv: Sequence[str], log: Path, cwd: Path) -> int:
        """Completes a job by making its outputs."""
        for out in made[log.stem]:
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_text("")
        return 0

    # stdout and stderr one terminal: the display is lifted around each of the sweep's lines, which the terminal
    # then shows whole, one under the other, and nothing of the display once the sweep ends.
    term = Terminal()
    monkeypatch.setattr(sys, "stdout", term)
    monkeypatch.setattr(sys, "stderr", term)
    lines: list[str] = []

    def echo(line: str) -> None:
        lines.append(line)
        print(line)

    with shown():
        run_sweep(cfg, workers=2, runner=runner, echo=echo)
    total = len(jobs) + 1  # the final report counts as the last
    drawn = plain(term.getvalue())
    assert f"0/{total} jobs" in drawn and f"{total}/{total} jobs" in drawn and "sweep: report" in drawn
    assert len(lines) > total and lines[-1].startswith("[done   ] report")
    assert [line.rstrip() for line in screen(term.getvalue())] == [*lines, ""]


def test_lifted_writes_as_echo_does_where_stdout_is_no_terminal(forced: None, monkeypatch: pytest.MonkeyPatch) -> None:
    lines: list[str] = []
    lifted(lines.append)("[start  ] train:ippo_seed0")  # no display
    stdout, stderr = io.StringIO(), Terminal()
    monkeypatch.setattr(sys, "stdout", stdout)
    monkeypatch.setattr(sys, "stderr", stderr)
    with shown(), task("sweep", 2, "jobs") as bar:
        assert progress._display.get() is not None
        lifted(print)("[done   ] train:ippo_seed0")
        bar.advance()
    assert lines == ["[start  ] train:ippo_seed0"]
    assert stdout.getvalue() == "[done   ] train:ippo_seed0\n" and "1/2 jobs" in plain(stderr.getvalue())
