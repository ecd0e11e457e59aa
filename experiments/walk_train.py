"""The walk of one parameter through ``rpt train``: the files of rpt it passes through, how often it climbs back
into a file it came through, how many times the command builds its env spec, and where a bad input is refused.

    PYTHONPATH=. python experiments/walk_train.py [--messages] [--no-refusals] [--keep DIR]

It follows the code of its own checkout (the ``rpt_cli/`` beside it). To measure another revision, run a copy of
this file inside that revision's tree::

    mkdir /tmp/old && git archive REV | tar -x -C /tmp/old && cp experiments/walk_train.py /tmp/old/experiments/
    PYTHONPATH=/tmp/old python /tmp/old/experiments/walk_train.py

Three tiny commands are run in this process, through the console entry point (``rpt_cli.cli.main``), under a
profile hook that sees every call into ``rpt_cli/`` (``sys.setprofile``):

* ``train``: ``rpt train --method ippo --timesteps 256 --horizon 16 --checkpoint-every 128 --eval-every 128
  --eval-episodes 2 --resumable-checkpoints all --learner-processes 0 --config SMALL --out RUN --force
  --no-progress`` (small networks, the learner config of tests/conftest.py; the horizon derives 2 env copies);
* ``resume``: the same run cut back to its checkpoint at 128 env steps (later checkpoints, final policies,
  ``summary.json`` and ``DONE`` removed), then ``rpt train --resume --out RUN --no-progress``;
* ``game``: ``rpt train --method ippo --scenario lever_game --team left --horizon 16 --timesteps 64`` (no
  checkpoints or evaluations): a factory-made scenario, copies derived from the horizon and --team roles, each of
  which asks for the game before the run starts.

The parameter followed is the run folder, ``--out``: from the command line to the last file written into it (the
``DONE`` marker).

Definitions, the same before and after any change to rpt:

* A call *carries* the parameter when one of its arguments (``self`` included) is the run folder's path (a
  ``Path`` or a string naming it), a ``RunFolder`` of it, a dict, list or tuple holding one of those, or an
  object of rpt's that holds one of those in an attribute (a ``TrainConfig``'s ``out``, a team's ``run``, a sink's
  ``folder``). The *walk* is the carrying calls into files of ``rpt_cli/``, each a step from the nearest carrying
  call it runs under (its parent on the walk).
* *Rooms*: the distinct files of ``rpt_cli/`` the walk visits.
* *Climbs*: the distinct steps from one file to another (a caller's file, a callee's file) whose callee file the
  walk had visited before that step was first taken: a call back up into a module the path came through. A walk
  that enters each file once, from one file, has none; every climb is a link beyond that tree. Steps are counted
  once however often they repeat, so the figure does not grow with the budget.
* *Env spec builds*: the ``EnvSpec`` objects the command constructs (``rpt_cli/vecenv.py``), by the function that
  builds them, and how many of them *probe* the game (make it to read its slots and spaces).
* *Refusals*: a set of bad ``rpt train`` inputs (below), each run through ``rpt --debug train ...`` so that the
  error arrives with its traceback. For each: the file whose ``raise`` refused it, the *door* (the file of the
  call that the command function ``rpt_cli.cli.train`` made and the refusal came out of; ``cli.py`` when the
  command refused it itself), and the work done before it: env copies made (``EnvSpec.make``), teams built
  (``build_team``), and whether any file or folder was created. ``--messages`` prints each refusal's message, to
  compare two revisions' wording.

The issue (39) reports 17 rooms and 34 climbs without saying how it counted; these definitions are this script's
own, so compare its figures before and after a change, not with the issue's.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import types
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
PACKAGE = str(REPO / "rpt_cli") + os.sep

#: Small learners, the test suite's (experiments/small.toml): the run takes seconds.
SMALL = (REPO / "experiments" / "small.toml").read_text()

TRAIN = ["train", "--method", "ippo", "--timesteps", "256", "--horizon", "16", "--checkpoint-every", "128",
         "--eval-every", "128", "--eval-episodes", "2", "--resumable-checkpoints", "all", "--learner-processes", "0",
         "--no-progress"]  # fmt: skip

GAME = ["train", "--method", "ippo", "--scenario", "lever_game", "--team", "left", "--horizon", "16",
        "--timesteps", "64", "--checkpoint-every", "0", "--eval-every", "0", "--learner-processes", "0",
        "--no-progress"]  # fmt: skip

#: (name, the command line after ``rpt --debug``, files to write first): bad inputs of ``rpt train``. ``{tmp}`` is
#: a fresh folder; ``{done}`` a finished run; ``{nockpt}`` an unfinished one without a checkpoint; ``{live}`` a run
#: folder whose lock another process holds.
BAD_INPUTS: list[tuple[str, str, dict[str, str]]] = [
    ("unknown method", "train --method ipo --out {tmp}/o", {}),
    ("unknown scenario", "train --scenario simple_fleet_2q3o --out {tmp}/o", {}),
    ("config: invalid TOML", "train --config {tmp}/c.toml --out {tmp}/o", {"c.toml": "[ppo\n"}),
    ("config: bad [train] value", "train --config {tmp}/c.toml --out {tmp}/o", {"c.toml": "[train]\nnum_envs = 0\n"}),
    ("zero timesteps", "train --timesteps 0 --out {tmp}/o", {}),
    ("cuda without a GPU", "train --device cuda --timesteps 10 --out {tmp}/o", {}),
    ("--env module missing", "train --env no_such_mod:make --out {tmp}/o", {}),
    ("--env factory makes no env", "train --env os:getcwd --timesteps 10 --out {tmp}/o", {}),
    ("--team unknown role", "train --team droen --timesteps 10 --out {tmp}/o", {}),
    ("scripted method on --env", "train --method scripted:greedy --env envs.hemac.parallel:parallel_env --out {tmp}/o",
     {}),
    ("DQN on continuous actions", "train --method dqn --config {tmp}/c.toml --out {tmp}/o",
     {"c.toml": "[scenario]\ndrone_discrete_actions = false\n"}),
    ("--out is a file", "train --timesteps 10 --out {tmp}/afile", {"afile": "x"}),
    ("--out holds a finished run", "train --timesteps 10 --out {done}", {}),
    ("--resume without --out", "train --resume", {}),
    ("--resume and --force", "train --resume --force --out {done}", {}),
    ("--resume of a missing run", "train --resume --out {tmp}/none", {}),
    ("--resume of a finished run", "train --resume --out {done}", {}),
    ("--resume: no checkpoint yet", "train --resume --out {nockpt}", {}),
    ("--allow-changed-env without --resume", "train --allow-changed-env --timesteps 10 --out {tmp}/o", {}),
    ("train into a live folder", "train --timesteps 10 --out {live}", {}),
    ("--resume of a live folder", "train --resume --out {live}", {}),
    ("--eval-partner missing", "train --eval-partner {tmp}/ddqn_seed100 --eval-every 100 --timesteps 10 --out {tmp}/o",
     {}),
    ("--eval-partner is the run itself", "train --eval-partner {tmp}/o --eval-every 100 --timesteps 10 --out {tmp}/o",
     {}),
    ("--eval-partner no run", "train --eval-partner {tmp}/nope --eval-every 100 --timesteps 10 --out {tmp}/o", {}),
    ("--eval-partner unknown scripted", "train --eval-partner scripted:gredy --eval-every 100 --out {tmp}/o", {}),
    ("--eval-partner scripted on --env", "train --env envs.hemac.parallel:parallel_env --eval-partner scripted:greedy "
     "--eval-every 100 --out {tmp}/o", {}),
    ("--eval-partner on another game", "train --scenario simple_fleet_1q1o --eval-partner {done} --eval-every 100 "
     "--timesteps 10 --out {tmp}/o", {}),
]  # fmt: skip


def _short(filename: str) -> str:
    """``rpt_cli/train.py`` for a file of the package."""
    return str(Path(filename).relative_to(REPO))


def _names(value: Any, target: str) -> bool:
    """Whether ``value`` is the run folder itself: its path, a string naming it, or a RunFolder of it."""
    from rpt_cli.runfolder import RunFolder

    if isinstance(value, RunFolder):
        value = getattr(value, "path", None)  # None while RunFolder.__init__ runs
    if isinstance(value, Path) or (isinstance(value, str) and 0 < len(value) < 4096):
        return os.path.abspath(value) == target
    return False


def carries(value: Any, target: str) -> bool:
    """Whether an argument carries the run folder (the module docstring's definition)."""
    if _names(value, target):
        return True
    if isinstance(value, dict):
        return any(_names(v, target) for v in list(value.values())[:256])
    if isinstance(value, list | tuple):
        return any(_names(v, target) for v in value[:256])
    held = getattr(value, "__dict__", None)
    if isinstance(held, dict) and type(value).__module__.startswith("rpt_cli"):
        return any(_names(v, target) for v in list(held.values()))
    return False


@dataclass
class Walk:
    """What the profile hook saw of one command."""

    target: str
    rooms: list[str] = field(default_factory=list)
    steps: list[tuple[str, str]] = field(default_factory=list)
    climbs: list[tuple[str, str]] = field(default_factory=list)
    spec_builds: Counter[str] = field(default_factory=Counter)
    probes: int = 0
    env_copies: int = 0
    teams: int = 0
    #: The frames of rpt_cli/ now running: (frame, carries, file).
    _stack: list[tuple[types.FrameType, bool, str]] = field(default_factory=list)

    def hook(self, frame: types.FrameType, event: str, arg: Any) -> None:
        filename = frame.f_code.co_filename
        if not filename.startswith(PACKAGE):
            return
        if event == "return":
            while self._stack:
                top = self._stack.pop()[0]
                if top is frame:
                    break
            return
        if event != "call":
            return
        code, here = frame.f_code, _short(filename)
        self._notice(code.co_name, frame, here)
        n = code.co_argcount + code.co_kwonlyargcount
        n += bool(code.co_flags & 0x04) + bool(code.co_flags & 0x08)  # *args, **kwargs
        args = frame.f_locals
        carried = any(carries(args.get(name), self.target) for name in code.co_varnames[:n])
        if carried:
            parent = next((f for _, c, f in reversed(self._stack) if c), None)
            if here not in self.rooms:
                if parent is not None and parent != here:
                    self.steps.append((parent, here))
                self.rooms.append(here)
            elif parent is not None and parent != here and (parent, here) not in self.steps:
                self.steps.append((parent, here))
                self.climbs.append((parent, here))
        self._stack.append((frame, carried, here))

    def _notice(self, name: str, frame: types.FrameType, here: str) -> None:
        """The env spec's builds and probes, env copies made, teams built."""
        if here == "rpt_cli/team.py" and name == "build_team":
            self.teams += 1
        if here != "rpt_cli/vecenv.py" or type(frame.f_locals.get("self")).__name__ != "EnvSpec":
            return
        if name == "__init__":
            # Named by the function that asked for it (scenario_env builds for its caller).
            callers = (f"{f}:{fr.f_code.co_name}" for fr, _, f in reversed(self._stack))
            self.spec_builds[next((c for c in callers if not c.endswith(":scenario_env")), "?")] += 1
        elif name == "_spaces" and getattr(frame.f_locals["self"], "_probe", True) is None:
            self.probes += 1
        elif name == "make":
            self.env_copies += 1


def rpt(argv: list[str]) -> tuple[int, BaseException | None]:
    """``rpt ARGV`` through the console entry point: (exit code, the exception when ``--debug`` let it through)."""
    from rpt_cli import cli

    old = sys.argv
    sys.argv = ["rpt", *argv]
    try:
        cli.main()
    except SystemExit as exc:
        return (exc.code if isinstance(exc.code, int) else 0), None
    except Exception as exc:  # --debug: the refusal with its traceback
        return int(getattr(exc, "exit_code", 2)), exc
    finally:
        sys.argv = old
        cli._DEBUG = False
    return 0, None


def walked(argv: list[str], out: Path) -> Walk:
    """``rpt ARGV`` under the profile hook, following ``out``."""
    walk = Walk(os.path.abspath(out))
    sys.setprofile(walk.hook)
    try:
        code, exc = rpt(argv)
    finally:
        sys.setprofile(None)
    if code != 0:
        raise SystemExit(f"rpt {' '.join(argv)} failed with exit code {code}: {exc}")
    return walk


def cut_back(run: Path, keep: str) -> None:
    """A finished run as if killed just after checkpoint ``keep``."""
    for ckpt in (run / "checkpoints").glob("step_*"):
        if ckpt.name > keep:
            shutil.rmtree(ckpt)
    shutil.rmtree(run / "learners")
    (run / "DONE").unlink()
    (run / "summary.json").unlink()


def print_walk(name: str, argv: list[str], walk: Walk) -> None:
    print(f"== {name}: rpt {' '.join(argv)}")
    print(f"rooms: {len(walk.rooms)}  climbs: {len(walk.climbs)}  steps between files: {len(walk.steps)}")
    print(f"  rooms, in the order first visited: {', '.join(r.removeprefix('rpt_cli/') for r in walk.rooms)}")
    for a, b in walk.climbs:
        print(f"  climb: {a.removeprefix('rpt_cli/')} -> {b.removeprefix('rpt_cli/')}")
    builds = sum(walk.spec_builds.values())
    print(f"env spec builds: {builds} ({walk.probes} probing the game); env copies made: {walk.env_copies}")
    for builder, n in sorted(walk.spec_builds.items()):
        print(f"  built by {builder.removeprefix('rpt_cli/')}: {n}")


@dataclass
class Refusal:
    name: str
    code: int
    message: str
    raised_in: str
    door: str
    env_copies: int
    teams: int
    wrote: bool


def _traceback_frames(exc: BaseException) -> Iterator[types.FrameType]:
    tb = exc.__traceback__
    while tb is not None:
        yield tb.tb_frame
        tb = tb.tb_next


def refusal(name: str, argv: list[str], tmp: Path) -> Refusal:
    """One bad input, refused: where, through which door, after what work."""
    before = sorted(str(p) for p in tmp.rglob("*"))
    counter = Walk("")
    sys.setprofile(counter.hook)
    try:
        code, exc = rpt(["--debug", *argv])
    finally:
        sys.setprofile(None)
    wrote = sorted(str(p) for p in tmp.rglob("*")) != before
    if exc is None:
        # Refused before --debug took effect (the command line itself), or not refused at all.
        return Refusal(name, code, "", "rpt_cli/cli.py" if code else "-", "cli.py" if code else "-",
                       counter.env_copies, counter.teams, wrote)  # fmt: skip
    frames = [f for f in _traceback_frames(exc) if f.f_code.co_filename.startswith(PACKAGE)]
    raised_in = _short(frames[-1].f_code.co_filename) if frames else "?"
    door = "?"
    for i, f in enumerate(frames):
        if f.f_code.co_name == "train" and f.f_code.co_filename.endswith("rpt_cli/cli.py"):
            door = _short(frames[i + 1].f_code.co_filename) if i + 1 < len(frames) else "rpt_cli/cli.py"
    message = " ".join(str(exc).split())
    return Refusal(name, code, message, raised_in, door.removeprefix("rpt_cli/"), counter.env_copies, counter.teams,
                   wrote)  # fmt: skip


def refusals(root: Path, done: Path) -> list[Refusal]:
    """Every case of :data:`BAD_INPUTS`, each in a fresh folder beside the fixtures made from ``done``."""
    import fcntl

    nockpt = root / "nockpt"
    shutil.copytree(done, nockpt)
    for sub in ("learners", "checkpoints"):
        shutil.rmtree(nockpt / sub)
    for name in ("DONE", "summary.json"):
        (nockpt / name).unlink()
    live = root / "live"
    shutil.copytree(nockpt, live)
    found = []
    with open(live / ".rpt.lock", "a+") as held:
        fcntl.flock(held.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        for i, (name, line, files) in enumerate(BAD_INPUTS):
            tmp = root / f"case{i:02d}"
            tmp.mkdir()
            for file, text in files.items():
                (tmp / file).write_text(text)
            argv = line.format(tmp=tmp, done=done, nockpt=nockpt, live=live).split()
            found.append(refusal(name, argv, tmp))
    return found


def print_refusals(found: list[Refusal], messages: bool = False) -> None:
    print("== refusals of bad rpt train input")
    width = max(len(r.name) for r in found)
    for r in found:
        work = []
        if r.env_copies:
            work.append(f"{r.env_copies} env made")
        if r.teams:
            work.append(f"{r.teams} team built")
        if r.wrote:
            work.append("files written")
        after = f" after: {', '.join(work)}" if work else ""
        print(f"  {r.name:<{width}}  exit {r.code}  raised in {r.raised_in.removeprefix('rpt_cli/'):<12} "
              f"door {r.door:<12}{after}")  # fmt: skip
        if messages:
            print(f"    {r.message}")
    raisers = Counter(r.raised_in for r in found)
    doors = Counter(r.door for r in found)
    late = [r.name for r in found if r.env_copies or r.teams or r.wrote]
    print(f"modules that raise: {len(raisers)}: " + ", ".join(f"{k.removeprefix('rpt_cli/')} {v}"
                                                           for k, v in sorted(raisers.items())))  # fmt: skip
    print(
        f"doors (where the command's call refused): {len(doors)}: "
        + ", ".join(f"{k} {v}" for k, v in sorted(doors.items()))
    )
    print(f"refused after work: {len(late)}" + (f" ({'; '.join(late)})" if late else ""))
    unrefused = [r.name for r in found if r.code == 0]
    if unrefused:
        print(f"NOT refused: {'; '.join(unrefused)}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--keep", type=Path, help="Make the runs in this folder (default: a temporary one, removed).")
    ap.add_argument("--no-refusals", action="store_true", help="Walk the two commands only.")
    ap.add_argument("--messages", action="store_true", help="Print each refusal's message too.")
    args = ap.parse_args(argv)
    root = args.keep or Path(tempfile.mkdtemp(prefix="rpt-walk-"))
    root.mkdir(parents=True, exist_ok=True)
    try:
        small = root / "small.toml"
        small.write_text(SMALL)
        run = root / "run"
        fresh = [*TRAIN, "--config", str(small), "--out", str(run), "--force"]
        walk = walked(fresh, run)
        done = root / "done"
        shutil.copytree(run, done)
        print_walk("train", fresh, walk)
        cut_back(run, "step_0000000128")
        again = ["train", "--resume", "--out", str(run), "--no-progress"]
        print_walk("resume", again, walked(again, run))
        other = root / "game"
        game = [*GAME, "--config", str(small), "--out", str(other)]
        print_walk("game", game, walked(game, other))
        if not args.no_refusals:
            print_refusals(refusals(root, done), args.messages)
    finally:
        if args.keep is None:
            shutil.rmtree(root, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
