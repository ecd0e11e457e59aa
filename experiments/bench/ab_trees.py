"""The gradient-step timings of this checkout against another revision's, alternated in one run on one machine.

Usage: python experiments/bench/ab_trees.py REV [--repeats 3] [--rounds 7]

``REV`` is checked out into a temporary git worktree; each repeat runs ``experiments/bench/bench_train.py --only
gradient-steps`` there and here, in alternating order (REV first on odd repeats), each tree's own script on its
own code, with this interpreter. The rows are matched by their place in the table (the two trees may word a
variant differently) and each row's median over the repeats is printed beside REV's, with the ratio: above 1, this
checkout is faster.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
ROW = re.compile(r"^\| (?P<kind>[^|]+) \| (?P<variant>[^|]+) \| (?P<us>[\d,]+) \|")


def timings(tree: Path, rounds: int) -> list[tuple[str, str, float]]:
    """(kind, variant, µs) of each row of one tree's gradient-step table."""
    done = subprocess.run(
        [sys.executable, "experiments/bench/bench_train.py", "--only", "gradient-steps", "--rounds", str(rounds)],
        cwd=tree,
        env={**os.environ, "PYTHONPATH": str(tree)},
        capture_output=True,
        text=True,
        check=True,
    )
    rows = [ROW.match(line) for line in done.stdout.splitlines()]
    return [(m["kind"].strip(), m["variant"].strip(), float(m["us"].replace(",", ""))) for m in rows if m]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("rev", help="the revision to compare with (the parent, say)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--rounds", type=int, default=7, help="bench_train's interleaved rounds per run")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="rpt-ab-"))
    other = work / "tree"
    subprocess.run(["git", "worktree", "add", "--detach", str(other), args.rev], cwd=ROOT, check=True,
                   capture_output=True)  # fmt: skip
    try:
        runs: dict[str, list[list[tuple[str, str, float]]]] = {"here": [], "rev": []}
        for repeat in range(args.repeats):
            order = ["rev", "here"] if repeat % 2 == 0 else ["here", "rev"]
            for which in order:
                runs[which].append(timings(ROOT if which == "here" else other, args.rounds))
                print(f"# repeat {repeat + 1}: {which} done", flush=True)
        here, rev = runs["here"], runs["rev"]
        if len({len(r) for r in here + rev}) != 1:
            raise SystemExit("the two trees' tables have different rows; compare them by hand")
        print(f"\n| gradient step | variant | µs here | µs {args.rev} | {args.rev} / here |\n|---|---|---:|---:|---:|")
        for i, (kind, variant, _) in enumerate(here[0]):
            a = statistics.median(run[i][2] for run in here)
            b = statistics.median(run[i][2] for run in rev)
            print(f"| {kind} | {variant} | {a:,.0f} | {b:,.0f} | {b / a:.3f} |")
    finally:
        subprocess.run(["git", "worktree", "remove", "--force", str(other)], cwd=ROOT, capture_output=True)
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
