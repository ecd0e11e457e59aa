"""A resume checks the CSV files it continues against its checkpoint (B2). A run killed just after a checkpoint
leaves rows written after it, the last maybe torn by the kill: the resume drops them and the files end byte-equal
to an uninterrupted run's. A file that lacks rows the checkpoint knows of (deleted, cut short, a torn row among
them, another header) cannot be rewritten: the resume is refused in one line naming the file and the way on, and
the folder is left as it was. And a DQN-family learner whose budget never reaches its learning_starts is named on
stderr when training starts."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import rpt_in_process

from rpt_cli.config import load_train_config
from rpt_cli.train import evaluation_steps, run

#: Checkpoints at 400, 800 and 1,200 env steps; periodic evaluations at 0, 400, 800 and at the end; small PPO
#: rollouts so that updates.csv has rows on both sides of the checkpoint at 800.
CONFIG = """
[train]
checkpoint_every = 400
resumable_checkpoints = "all"
num_envs = 4
eval_every = 400
eval_episodes = 2
learner_processes = 0

[ppo]
n_steps = 128
batch_size = 32
net_arch = [32, 32]
"""
CHECKPOINT = "step_0000000800"
FILES = ("episodes.csv", "updates.csv", "eval_during_training.csv")


@pytest.fixture(scope="module")
def ref(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An uninterrupted ippo run of 1,200 env steps."""
    root = tmp_path_factory.mktemp("torn")
    config = root / "tiny.toml"
    config.write_text(CONFIG)
    out = root / "ref"
    run(load_train_config(config, {"method": "ippo", "timesteps": 1200, "out": out}), progress=False)
    return out


def killed_after_checkpoint(ref: Path, out: Path) -> Path:
    """A copy of ``ref`` as a run killed just after checkpoint 800 leaves it: the later checkpoint, the final
    policies and DONE gone, every CSV file longer than the checkpoint knows of."""
    shutil.copytree(ref, out)
    shutil.rmtree(out / "checkpoints" / "step_0000001200")
    shutil.rmtree(out / "learners")
    (out / "DONE").unlink()
    (out / "summary.json").unlink()
    return out


def lines_of(path: Path) -> list[bytes]:
    return path.read_bytes().split(b"\n")


def tear(path: Path, line: int) -> None:
    """Cut ``path`` in the middle of its line ``line`` (1-based), as a kill during a write leaves it."""
    lines = lines_of(path)
    path.write_bytes(b"\n".join(lines[: line - 1]) + b"\n" + lines[line - 1][: len(lines[line - 1]) // 2])


def drop_lines_from(path: Path, line: int) -> None:
    """Keep the lines before ``line`` (1-based), whole."""
    path.write_bytes(b"".join(x + b"\n" for x in lines_of(path)[: line - 1]))


def snapshot(folder: Path) -> dict[str, bytes]:
    """Every file of the folder (the lock file aside: each process that opens the run writes its pid there)."""
    return {
        str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file() and p.name != ".rpt.lock"
    }


def resume(capsys: pytest.CaptureFixture[str], out: Path) -> tuple[int, str, str]:
    return rpt_in_process(capsys, "train", "--resume", "--out", str(out), "--no-progress")


def test_the_checkpoint_knows_rows_on_both_sides(ref: Path) -> None:
    """The premise of the cases below: checkpoint 800 knows of 29 episodes, 24 update rows and the evaluations at
    0, 400 and 800; each file holds rows after them."""
    import pickle

    with open(ref / "checkpoints" / CHECKPOINT / "loop_state.pkl", "rb") as f:
        state = pickle.load(f)
    assert (state["env_steps"], state["episodes"], state["updates"]) == (800, 29, 24)
    assert [len(lines_of(ref / f)) - 2 for f in FILES] == [39, 36, 4]  # rows (less the header and the last b"")


#: case -> (what is done to the killed run's folder, what the resume's lines on stderr say).
REPAIRS: dict[str, tuple[Callable[[Path], None], list[str]]] = {
    "extra rows": (lambda out: None, ["dropped 10 rows written after it", "dropped 12 rows", "dropped 1 row"]),
    "torn episodes.csv": (
        lambda out: tear(out / "episodes.csv", 35),  # the checkpoint's 29 episodes are lines 2 to 30
        ["episodes.csv: kept the 29 episodes the checkpoint knows of, dropped 5 rows written after it "
         "(1 of them torn)"],
    ),
    "torn updates.csv": (
        lambda out: tear(out / "updates.csv", 30),
        ["updates.csv: kept the 24 update rows the checkpoint knows of, dropped 5 rows written after it "
         "(1 of them torn)"],
    ),
    "torn eval_during_training.csv": (
        lambda out: tear(out / "eval_during_training.csv", 5),
        ["eval_during_training.csv: kept the 3 evaluation rows the checkpoint knows of, dropped 1 row written after "
         "it (it is torn)"],
    ),
    # A run stopped by a signal checkpoints before the evaluation due at that step: the resume makes it.
    "no evaluation at the checkpoint's step": (
        lambda out: drop_lines_from(out / "eval_during_training.csv", 4),
        ["episodes.csv: kept", "updates.csv: kept"],
    ),
}  # fmt: skip


@pytest.mark.parametrize("case", list(REPAIRS))
def test_rows_after_the_checkpoint_are_dropped_and_the_run_ends_as_an_uninterrupted_one(
    case: str, ref: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    damage, said = REPAIRS[case]
    out = killed_after_checkpoint(ref, tmp_path / "run")
    damage(out)
    code, _, err = resume(capsys, out)
    assert code == 0, err
    budget, *notes = err.splitlines()
    assert budget.startswith("budget: ") and ", 400 left; " in budget, err
    assert all(line.startswith(f"resume from {CHECKPOINT}: ") for line in notes), err
    for words in said:
        assert any(words in line for line in notes), (words, err)
    for name in FILES:
        assert (out / name).read_bytes() == (ref / name).read_bytes(), name


def cut_at_half(path: Path) -> None:
    """``truncate -s`` to half the file's bytes."""
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def run_together(path: Path, line: int) -> None:
    """What rpt once made of a torn line ``line``: the resumed run's first row appended to it."""
    lines = lines_of(path)
    path.write_bytes(b"\n".join([*lines[: line - 1], lines[line - 1][:20] + lines[line], *lines[line + 1 :]]))


def delete_line(path: Path, line: int) -> None:
    lines = lines_of(path)
    path.write_bytes(b"\n".join(lines[: line - 1] + lines[line:]))


def rename_column(path: Path) -> None:
    path.write_bytes(path.read_bytes().replace(b"episode,copy", b"episode,cpy", 1))


#: case -> (the file, what is done to it, what the refusal says is wrong).
REFUSALS: dict[str, tuple[str, Callable[[Path], None], str]] = {
    "deleted episodes.csv": (
        "episodes.csv", Path.unlink,
        "episodes.csv is missing, and checkpoint step_0000000800 knows of 29 episodes in it",
    ),
    "episodes.csv cut at half its bytes": (
        "episodes.csv", cut_at_half,
        "line 20 of episodes.csv is torn, within the 29 episodes checkpoint step_0000000800 knows of",
    ),
    "episodes.csv cut between two rows": (
        "episodes.csv", lambda p: drop_lines_from(p, 12),
        "episodes.csv holds 10 episodes but checkpoint step_0000000800 knows of 29",
    ),
    "a torn row with rows after it": (
        "episodes.csv", lambda p: run_together(p, 11), "line 11 of episodes.csv is torn (",
    ),
    "a row deleted": (
        "episodes.csv", lambda p: delete_line(p, 6),
        "line 6 of episodes.csv is episode 5, not episode 4, within the 29 episodes",
    ),
    "another header": ("episodes.csv", rename_column, "episodes.csv starts with another header than this run's"),
    "deleted updates.csv": (
        "updates.csv", Path.unlink,
        "updates.csv is missing, and checkpoint step_0000000800 knows of 24 update rows in it",
    ),
    "torn updates.csv": (
        "updates.csv", lambda p: tear(p, 10),
        "line 10 of updates.csv is torn, within the 24 update rows checkpoint step_0000000800 knows of",
    ),
    "deleted eval_during_training.csv": (
        "eval_during_training.csv", Path.unlink,
        "eval_during_training.csv is missing, and checkpoint step_0000000800 knows of 2 evaluation rows in it",
    ),
}  # fmt: skip


@pytest.mark.parametrize("case", list(REFUSALS))
def test_a_file_that_lacks_rows_the_checkpoint_knows_of_is_refused_in_one_line(
    case: str, ref: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    name, damage, problem = REFUSALS[case]
    out = killed_after_checkpoint(ref, tmp_path / "run")
    damage(out / name)
    before = snapshot(out)
    code, _, err = resume(capsys, out)
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith(f"error: cannot resume {out}: {problem}"), err
    assert err.endswith(f"; restore {name} from a copy, or start the run over with --force (its command is in "
                        f"{out / 'command.txt'})\n"), err  # fmt: skip
    assert snapshot(out) == before  # nothing cut, no command line recorded


def test_evaluation_steps_follow_the_loop() -> None:
    # Steps of 4 copies: the first step at or after each multiple of 400 (0, 400, 800), and of 300 (0, 300, 600...).
    assert evaluation_steps(400, 4, 800) == [0, 400, 800]
    assert evaluation_steps(400, 4, 799) == [0, 400]
    assert evaluation_steps(300, 8, 1000) == [0, 304, 600, 904]
    # More copies than eval_every: one evaluation per step, however many multiples it passed.
    assert evaluation_steps(100, 250, 1000) == [0, 250, 500, 750, 1000]


def test_the_periodic_evaluations_the_checkpoint_counts(ref: Path) -> None:
    rows = [line.split(b",")[0] for line in lines_of(ref / "eval_during_training.csv")[1:-1]]
    assert rows == [b"0", b"400", b"800", b"1200"]  # evaluation_steps(400, 4, 1200), the last one the final one


def ddqn_train(capsys: pytest.CaptureFixture[str], out: Path, method: str, timesteps: int,
               config: Path | None = None) -> tuple[int, str, str]:  # fmt: skip
    """rpt train's exit code, stdout, and what stderr says after its first line, the budget (checked there)."""
    args = ["train", "--method", method, "--timesteps", str(timesteps), "--num-envs", "2", "--eval-every", "0",
            "--learner-processes", "0", "--no-progress", "--out", str(out)]  # fmt: skip
    code, out_text, err = rpt_in_process(capsys, *args, *(["--config", str(config)] if config else []))
    budget, _, rest = err.partition("\n")
    assert budget.startswith(f"budget: {timesteps:,} steps per policy ({method}, "), err
    return code, out_text, rest


def test_a_learner_that_never_reaches_learning_starts_is_named_on_stderr(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # DDQN, one learner per slot: its own steps are the env steps (200 of the paper's 16,000 learning_starts).
    code, _, err = ddqn_train(capsys, tmp_path / "ddqn", "ddqn", 200)
    assert code == 0, err
    assert err == ("warning: ddqn learners ddqn_observer_0, ddqn_observer_1, ddqn_drone_0, ddqn_drone_1 get about "
                   "200 own steps each but learning_starts is 16,000: they will never update (lower [ddqn] "
                   "learning_starts or raise --timesteps)\n")  # fmt: skip
    # On stderr only: nothing of it in the run folder.
    assert not any(b"warning" in data for data in snapshot(tmp_path / "ddqn").values())
    # RPT: the budget is 3 x timesteps env steps, each member plays its slot a third of the time.
    code, _, err = ddqn_train(capsys, tmp_path / "rpt", "rpt", 100)
    assert code == 0, err
    assert err.startswith("warning: dqn learners dqn_observer_0, dqn_observer_1, dqn_drone_0, dqn_drone_1 get about "
                          "100 own steps each but learning_starts is 16,000") and err.count("\n") == 1  # fmt: skip
    # A learning_starts the budget passes: no warning.
    config = tmp_path / "starts.toml"
    config.write_text("[ddqn]\nlearning_starts = 150\nrandom_steps = 40\n")
    code, _, err = ddqn_train(capsys, tmp_path / "starts", "ddqn", 200, config)
    assert code == 0 and err == "", err
    # One at the edge (own steps == learning_starts: an update needs more): named.
    config.write_text("[ddqn]\nlearning_starts = 200\nrandom_steps = 40\n")
    code, _, err = ddqn_train(capsys, tmp_path / "edge", "ddqn", 200, config)
    assert code == 0 and "about 200 own steps each but learning_starts is 200" in err, err
