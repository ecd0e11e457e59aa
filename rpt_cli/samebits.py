"""Same bits: whether two revisions of rpt train the same runs, bit for bit.

A study staged over several machines (the study store, ``rpt sweep --store``) can hold runs trained by different
revisions of the code. Those runs are combined in one report only where this check, run on both revisions and
committed, shows that they train the same bits::

    python -m rpt_cli.samebits REV_A REV_B [--out experiments/same_bits] [--keep DIR]

Each revision is checked out into a temporary git worktree, and the same short runs are trained in each with that
revision's own code (``python -m rpt_cli.cli train`` run in the worktree): IPPO, RPT (every member of its pool
updating) and DDQN, each with checkpoints and periodic evaluation. Then every file the two revisions both wrote is
compared:

* CSV, TOML and team files: byte for byte (but the interval columns of ``eval_during_training.csv``, listed apart:
  :data:`INTERVAL_COLUMNS`);
* learner zips (final and every checkpoint): every tensor of SB3's ``policy.pth`` and, where both keep it, of
  ``policy.optimizer.pth``; SB3's ``data`` member with object addresses masked; and of rpt's state every entry
  both hold (RNG states, counters, the normaliser, replay buffers, pending transitions);
* ``loop_state.pkl``: equal once unpickled.

Files that only one revision writes, and members only one keeps (a newer revision keeping policies alone in the
checkpoints before the latest, say) are listed as layout differences, not bit differences: what was trained is
the same. The record, ``<out>/<a>-<b>.json``, holds both revisions, the fingerprints of their run code
(:func:`rpt_cli.store.run_code_fingerprint`), every difference found, and ``equal``; ``rpt report`` reads these
records to combine runs of the two revisions.
"""

from __future__ import annotations

import argparse
import io
import json
import pickle
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rpt_cli.errors import RptError

#: Where the committed records live, relative to the repository root.
RECORDS = Path("experiments/same_bits")

#: Small learners and DQN thresholds: every member of RPT and the DDQN partner update within seconds.
CONFIG = """
[ppo]
n_steps = 128
batch_size = 32

[a2c]
n_steps = 128
minibatch_size = 32

[dqn]
random_steps = 40
learning_starts = 150
buffer_size = 400

[ddqn]
random_steps = 40
learning_starts = 150
buffer_size = 400
"""

#: name -> the ``rpt train`` arguments of each short run (flags every revision since the study store knows).
RUNS: dict[str, list[str]] = {
    "ippo": ["--method", "ippo", "--timesteps", "1024", "--num-envs", "4", "--checkpoint-every", "512",
             "--eval-every", "512", "--eval-episodes", "3"],
    "rpt": ["--method", "rpt", "--timesteps", "600", "--num-envs", "4", "--checkpoint-every", "600",
            "--eval-every", "900", "--eval-episodes", "3"],
    "ddqn": ["--method", "ddqn", "--timesteps", "1200", "--num-envs", "4", "--checkpoint-every", "600",
             "--eval-every", "600", "--eval-episodes", "3"],
}  # fmt: skip

#: Files whose content is not part of what was trained (where and when, the process's command and timing).
NOT_COMPARED = {"versions.json", "command.txt", "summary.json", ".rpt.lock"}
#: Columns of the evaluation-over-training files (eval_during_training.csv: ``evaluate.CURVE_COLUMNS``) that the
#: statistics code makes from a point's episodes, not what was played: its interval. A revision that changed how
#: intervals are made writes other values there from the same episodes; they are listed apart
#: (``interval_differences``) and do not make the bits differ. The report reads these files' means alone
#: (``plots.plot_eval_over_training``), so runs joined despite them give the same figures.
INTERVAL_COLUMNS = ("ci_low", "ci_high")
ADDRESS = re.compile(rb"0x[0-9a-f]+")


def _git(root: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["git", *args], capture_output=True, text=True, cwd=root, timeout=120, check=False)


def resolve(root: Path, rev: str) -> str:
    res = _git(root, "rev-parse", "--verify", f"{rev}^{{commit}}")
    if res.returncode != 0:
        raise RptError(f"unknown revision '{rev}' (git rev-parse: {res.stderr.strip() or 'not found'})")
    return res.stdout.strip()


def train_runs(root: Path, rev: str, work: Path) -> Path:
    """The short runs trained by revision ``rev``'s code (a worktree of ``root`` under ``work``); their folder."""
    tree = work / f"tree-{rev[:12]}"
    res = _git(root, "worktree", "add", "--detach", str(tree), rev)
    if res.returncode != 0:
        raise RptError(f"cannot check out {rev[:12]} into a worktree: {res.stderr.strip()}")
    runs = work / f"runs-{rev[:12]}"
    runs.mkdir()
    config = work / "small.toml"
    config.write_text(CONFIG)
    try:
        for name, args in RUNS.items():
            argv = [sys.executable, "-m", "rpt_cli.cli", "train", *args, "--config", str(config),
                    "--learner-processes", "0", "--no-progress", "--out", str(runs / name)]  # fmt: skip
            proc = subprocess.run(argv, cwd=tree, capture_output=True, text=True, timeout=1800, check=False)
            if proc.returncode != 0:
                tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["no output"]
                raise RptError(f"{name} run at {rev[:12]} failed: {tail[0]}")
    finally:
        _git(root, "worktree", "remove", "--force", str(tree))
    return runs


def _zip_members(path: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as z:
        return {n: z.read(n) for n in z.namelist()}


def _tensors(raw: bytes) -> dict[str, Any]:
    import torch

    obj = torch.load(io.BytesIO(raw), map_location="cpu", weights_only=False)
    return obj if isinstance(obj, dict) else {"": obj}


def _equal(a: Any, b: Any) -> bool:
    """Deep equality of unpickled state: numpy arrays and tensors by their bits, dicts and sequences entry by entry."""
    import numpy as np
    import torch

    if isinstance(a, torch.Tensor) or isinstance(b, torch.Tensor):
        return (
            isinstance(a, torch.Tensor)
            and isinstance(b, torch.Tensor)
            and a.shape == b.shape
            and bool(torch.equal(a, b))
        )
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (
            np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True) and np.asarray(a).dtype == np.asarray(b).dtype
        )
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b, strict=True))
    return bool(a == b)


def compare_zip(a: Path, b: Path) -> tuple[list[str], list[str]]:
    """(bit differences, layout differences) between two learner zips."""
    from rpt_cli.learners.base import STATE_ENTRY, TRAINING_DATA_KEYS

    ma, mb = _zip_members(a), _zip_members(b)
    bits: list[str] = []
    layout = [f"member {n} only in one" for n in sorted(set(ma) ^ set(mb))]
    for name in sorted(set(ma) & set(mb)):
        if name.endswith(".pth"):
            ta, tb = _tensors(ma[name]), _tensors(mb[name])
            if not _equal(ta, tb):
                bits.append(f"{name} differs")
        elif name == "data":
            if ADDRESS.sub(b"0x?", ma[name]) != ADDRESS.sub(b"0x?", mb[name]):
                bits.append("data differs")
        elif name == STATE_ENTRY:
            sa, sb = pickle.loads(ma[name]), pickle.loads(mb[name])
            for key in sorted(set(sa) | set(sb)):
                if key == "policy_only":
                    continue
                va, vb = sa.get(key), sb.get(key)
                if key in TRAINING_DATA_KEYS and (va is None) != (vb is None):
                    layout.append(f"{STATE_ENTRY} {key} kept in one only")
                elif key not in sa or key not in sb:
                    layout.append(f"{STATE_ENTRY} {key} in one only")
                elif not _equal(va, vb):
                    bits.append(f"{STATE_ENTRY} {key} differs")
        elif name in ("system_info.txt", "_stable_baselines3_version"):
            continue  # the machine and SB3's version string: where it ran, not what it trained
        elif name == "rpt_learner.json":
            ja, jb = json.loads(ma[name]), json.loads(mb[name])
            if {k: v for k, v in ja.items() if k != "policy_only"} != {
                k: v for k, v in jb.items() if k != "policy_only"
            }:
                bits.append(f"{name} differs")
        elif ma[name] != mb[name]:
            bits.append(f"{name} differs")
    return bits, layout


def compare_runs(a: Path, b: Path) -> dict[str, Any]:
    """Every file two run folders share, compared (see the module docstring)."""
    fa = {p.relative_to(a).as_posix() for p in a.rglob("*") if p.is_file()}
    fb = {p.relative_to(b).as_posix() for p in b.rglob("*") if p.is_file()}
    bits: list[str] = []
    layout = [f"{rel} only in one" for rel in sorted(fa ^ fb) if Path(rel).name not in NOT_COMPARED]
    compared = 0
    intervals: list[str] = []
    for rel in sorted(fa & fb):
        if Path(rel).name in NOT_COMPARED:
            continue
        compared += 1
        pa, pb = a / rel, b / rel
        if rel.endswith(".zip"):
            zb, zl = compare_zip(pa, pb)
            bits += [f"{rel}: {d}" for d in zb]
            layout += [f"{rel}: {d}" for d in zl]
        elif Path(rel).name == "config.toml":
            from rpt_cli.store import train_spec

            # The resolved config, less where the run folder lay (the two revisions train into two folders).
            if train_spec(pa.read_text()) != train_spec(pb.read_text()):
                bits.append(f"{rel} differs")
        elif rel.endswith(".pkl"):
            if not _equal(pickle.loads(pa.read_bytes()), pickle.loads(pb.read_bytes())):
                bits.append(f"{rel} differs")
        elif pa.read_bytes() != pb.read_bytes():
            if Path(rel).name == "eval_during_training.csv" and _same_but_intervals(pa, pb):
                intervals.append(f"{rel}: {', '.join(INTERVAL_COLUMNS)} differ, every other column is the same")
            else:
                bits.append(f"{rel} differs")
    return {"files_compared": compared, "bit_differences": bits, "layout_differences": layout,
            "interval_differences": intervals, "equal": not bits}  # fmt: skip


def _same_but_intervals(a: Path, b: Path) -> bool:
    """Whether two CSV files have the same header and rows once :data:`INTERVAL_COLUMNS` are left out."""
    la, lb = a.read_text().splitlines(), b.read_text().splitlines()
    if len(la) != len(lb) or not la or la[0] != lb[0]:
        return False
    header = la[0].split(",")
    keep = [i for i, name in enumerate(header) if name not in INTERVAL_COLUMNS]
    if len(keep) == len(header):
        return False
    return all([r.split(",")[i] for i in keep] == [q.split(",")[i] for i in keep] for r, q in zip(la, lb, strict=True))


def same_bits(root: Path, rev_a: str, rev_b: str, keep: Path | None = None) -> dict[str, Any]:
    """Train the short runs at both revisions and compare them; the record."""
    from rpt_cli.store import run_code_fingerprint

    a, b = resolve(root, rev_a), resolve(root, rev_b)
    t0 = time.perf_counter()
    work = Path(tempfile.mkdtemp(prefix="rpt-samebits-"))
    try:
        runs_a = train_runs(root, a, work)
        runs_b = train_runs(root, b, work)
        results = {name: compare_runs(runs_a / name, runs_b / name) for name in RUNS}
        if keep is not None:
            shutil.copytree(work, keep, dirs_exist_ok=True, ignore=shutil.ignore_patterns("tree-*"))
    finally:
        shutil.rmtree(work, ignore_errors=True)
        _git(root, "worktree", "prune")
    return {
        "revision_a": a,
        "revision_b": b,
        "run_code_a": run_code_fingerprint(a),
        "run_code_b": run_code_fingerprint(b),
        "equal": all(r["equal"] for r in results.values()),
        "runs": {name: {"argv": RUNS[name], **r} for name, r in results.items()},
        "config": CONFIG.strip(),
        "machine": f"{platform.processor() or platform.machine()}, python {platform.python_version()}",
        "seconds": round(time.perf_counter() - t0, 1),
        "made": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def record_path(folder: Path, rev_a: str, rev_b: str) -> Path:
    return folder / f"{rev_a[:12]}-{rev_b[:12]}.json"


def load_records(folder: Path) -> list[dict[str, Any]]:
    """Every committed same-bits record in ``folder`` (unreadable ones left out)."""
    out = []
    for path in sorted(folder.glob("*.json")) if folder.is_dir() else []:
        try:
            doc = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(doc, dict) and {"run_code_a", "run_code_b", "equal"} <= doc.keys():
            out.append(doc)
    return out


def equal_code_groups(fingerprints: Sequence[str], records: Sequence[dict[str, Any]]) -> list[set[str]]:
    """The distinct ``fingerprints`` in groups joined by records that show equal bits; a chain joins too (records
    A=B and B=C put A and C in one group, whether or not B is among ``fingerprints``)."""
    parent: dict[str, str] = {}

    def find(x: str) -> str:
        parent.setdefault(x, x)
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for rec in records:
        a, b = rec.get("run_code_a"), rec.get("run_code_b")
        if rec.get("equal") is True and isinstance(a, str) and isinstance(b, str):
            parent[find(a)] = find(b)
    groups: dict[str, set[str]] = {}
    for fp in dict.fromkeys(fingerprints):
        groups.setdefault(find(fp), set()).add(fp)
    return list(groups.values())


def main(argv: list[str] | None = None) -> int:
    from rpt_cli.provenance import ROOT

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("rev_a", help="a git revision (the older)")
    ap.add_argument("rev_b", help="a git revision (the newer)")
    ap.add_argument("--out", type=Path, default=ROOT / RECORDS, help="folder of the records (default: %(default)s)")
    ap.add_argument("--keep", type=Path, default=None, help="copy both revisions' run folders here")
    args = ap.parse_args(argv)
    try:
        record = same_bits(ROOT, args.rev_a, args.rev_b, args.keep)
    except RptError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    path = record_path(args.out, record["revision_a"], record["revision_b"])
    path.write_text(json.dumps(record, indent=2) + "\n")
    for name, r in record["runs"].items():
        state = "same bits" if r["equal"] else f"{len(r['bit_differences'])} differences"
        layout = f"; {len(r['layout_differences'])} layout differences" if r["layout_differences"] else ""
        print(f"{name}: {r['files_compared']} files compared, {state}{layout}")
        for d in r["bit_differences"][:10]:
            print(f"  differs: {d}")
    verdict = "the same bits" if record["equal"] else "different bits"
    print(f"{record['revision_a'][:12]} and {record['revision_b'][:12]} train {verdict} -> {path}")
    return 0 if record["equal"] else 1


if __name__ == "__main__":
    sys.exit(main())
