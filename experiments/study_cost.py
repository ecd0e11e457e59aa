"""What a sweep cost: seconds per job kind, the wall time, and how busy the workers kept the cores.

Usage: python experiments/study_cost.py runs/reproduce/sweep.json [--cores 2]
       python experiments/study_cost.py experiments/store/reproduce/store.json

Reads the ``sweep.json`` that ``rpt sweep`` writes (each job's seconds summed over every invocation that ran it,
and every invocation's wall time), or a study store's ``store.json`` (each stored job's seconds, and the wall
time of every invocation that staged the study: what a study run over several machines cost). Each job is one
single-threaded ``rpt`` process, so the sum of job seconds is
the core time the study used while its jobs ran; ``busy`` is that sum over (cores x wall). Where more jobs ran
side by side than there are cores, the sum counts waiting as work: pass ``--cores`` as the machine's count and
read ``busy`` above 1 as oversubscription.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

from rpt_cli.store import job_kind


def from_store(manifest: dict[str, Any]) -> dict[str, Any]:
    """A study store's manifest in a sweep record's terms: the jobs its invocations ran, with their seconds and
    status, and the wall time summed over those invocations. Jobs no invocation ran were taken from another
    study's store (``rpt sweep --reuse-store``): their seconds were spent there, so they are counted apart
    (``taken``), not in this study's job time."""
    invocations = manifest.get("invocations", [])
    ran = {str(j) for inv in invocations for j in inv.get("jobs_run", [])}
    jobs, taken = [], []
    for job_id, entry in manifest.get("jobs", {}).items():
        job = {"id": job_id, "status": "done" if entry.get("status") == "done" else "not done",
               "seconds": entry.get("seconds", 0.0)}  # fmt: skip
        (jobs if job_id in ran or not invocations else taken).append(job)
    workers = sorted({inv.get("workers") for inv in invocations if inv.get("workers")})
    return {"jobs": jobs, "wall_seconds_total": sum(float(inv.get("wall_seconds") or 0.0) for inv in invocations),
            "workers": "/".join(map(str, workers)) or None, "scale": None, "taken": taken}  # fmt: skip


def summarize(record: dict[str, Any], cores: int) -> dict[str, Any]:
    if isinstance(record.get("jobs"), dict):  # a study store's store.json
        record = from_store(record)
    kinds: dict[str, list[float]] = defaultdict(list)
    for job in record.get("jobs", []):
        seconds = float(job.get("seconds_total", job.get("seconds", 0.0)) or 0.0)
        if seconds > 0:
            kinds[job_kind(str(job["id"]))].append(seconds)
    wall = float(record.get("wall_seconds_total") or record.get("wall_seconds") or 0.0)
    total = sum(sum(v) for v in kinds.values())
    done = sum(job.get("status") == "done" for job in record.get("jobs", []))
    return {
        "kinds": {k: {"jobs": len(v), "mean_s": sum(v) / len(v), "total_s": sum(v)} for k, v in sorted(kinds.items())},
        "job_seconds": total,
        "wall_seconds": wall,
        "workers": record.get("workers"),
        "cores": cores,
        "busy": total / (cores * wall) if wall else None,
        "jobs_done": done,
        "jobs": len(record.get("jobs", [])),
        "scale": record.get("scale"),
        "taken_jobs": len(record.get("taken", [])),
        "taken_seconds": sum(float(j.get("seconds", 0.0) or 0.0) for j in record.get("taken", [])),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("record", type=Path, help="a sweep.json, or a study store's store.json")
    ap.add_argument("--cores", type=int, default=2, help="cores of the machine the sweep ran on (default 2)")
    args = ap.parse_args(argv)
    try:
        record = json.loads(args.record.read_text())
    except (OSError, ValueError) as exc:
        print(f"error: cannot read {args.record}: {exc}", file=sys.stderr)
        return 2
    s = summarize(record, args.cores)
    print(f"# {args.record}: {s['jobs_done']}/{s['jobs']} jobs done, scale {s['scale']}, {s['workers']} workers")
    print("| job kind | jobs | mean s/job | total core-h |\n|---|---:|---:|---:|")
    for kind, k in s["kinds"].items():
        print(f"| {kind} | {k['jobs']} | {k['mean_s']:,.0f} | {k['total_s'] / 3600:.2f} |")
    busy = "-" if s["busy"] is None else f"{s['busy']:.1%}"
    print(f"\nwall {s['wall_seconds'] / 3600:.2f} h; job time {s['job_seconds'] / 3600:.2f} core-h; "
          f"busy {busy} of {s['cores']} cores")  # fmt: skip
    if s["taken_jobs"]:
        print(f"taken from another study's store, not run here: {s['taken_jobs']} jobs, "
              f"{s['taken_seconds'] / 3600:.2f} core-h there")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
