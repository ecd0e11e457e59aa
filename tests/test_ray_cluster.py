"""`rpt sweep --backend ray --address` on a real two-node Ray cluster, started the way a user starts one (`ray start
--head`, then `ray start --address` for a second node; here both on this machine, sharing the run folder), gives
the local backend's result files, with jobs run on both nodes.

The teardown stops exactly this cluster's processes (they carry a marker in their environment), so another Ray
instance of the user, or another Ray test running beside it, is left alone. It is slow, so `make test` leaves it
out (`make test-slow`).
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from conftest import assert_same_results, tiny_config

pytestmark = [
    # About 90 s on two idle cores: the local sweep (~32 s, shared with tests/test_sweep.py), the cluster's start
    # (~8 s), the sweep on it (~42 s), stopping its processes (a few s).
    pytest.mark.slow,
    pytest.mark.skipif(not sys.platform.startswith("linux"), reason="watches the job processes through /proc"),
]

RAY = Path(sys.executable).parent / "ray"
#: Set in the environment of both `ray start`, so inherited by the whole cluster and the job processes it starts.
MARKER = "RPT_TEST_RAY_CLUSTER"


def _cmdline(pid: int) -> list[str]:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace").split("\0")
    except OSError:
        return []


def _parent(pid: int) -> int | None:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return int(stat.rsplit(")", 1)[1].split()[1])


def _pids() -> list[int]:
    return [int(d) for d in os.listdir("/proc") if d.isdigit()]


def _marked(value: str) -> list[int]:
    """The processes whose environment carries MARKER=value."""
    needle = f"{MARKER}={value}".encode()
    found = []
    for pid in _pids():
        try:
            env = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
        except OSError:
            continue
        if needle in env:
            found.append(pid)
    return found


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _ray(*args: str, env: dict[str, str], timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(RAY), *args], env=env, capture_output=True, text=True, timeout=timeout, check=False)


@dataclass
class Cluster:
    address: str
    temp_dir: Path
    env: dict[str, str]
    node_ids: set[str] = field(default_factory=set)

    def alive_nodes(self) -> set[str]:
        """The IDs of the cluster's alive nodes, as a driver connected to ``address`` sees them (ray.nodes())."""
        code = (
            "import json, ray\n"
            f"ray.init(address={self.address!r}, log_to_driver=False, logging_level='ERROR')\n"
            "print(json.dumps([n['NodeID'] for n in ray.nodes() if n['Alive']]))\n"
            "ray.shutdown()\n"
        )
        proc = subprocess.run([sys.executable, "-c", code], env=self.env, capture_output=True, text=True,
                              timeout=120, check=False)  # fmt: skip
        assert proc.returncode == 0, proc.stderr[-3000:]
        return set(json.loads(proc.stdout.strip().splitlines()[-1]))

    def raylets(self) -> dict[int, str]:
        """pid -> node ID of the cluster's raylets (one per node)."""
        out = {}
        for pid in _pids():
            argv = _cmdline(pid)
            if argv and os.path.basename(argv[0]) == "raylet" and f"--temp_dir={self.temp_dir}" in argv:
                node = [a.split("=", 1)[1] for a in argv if a.startswith("--node_id=")]
                if node:
                    out[pid] = node[0]
        return out


@pytest.fixture
def ray_cluster() -> Iterator[Cluster]:
    """A head node and a second node on this machine, one CPU each; afterwards its processes (and only its:
    another Ray instance of this user is left alone) are stopped."""
    # make install puts Ray in (rpt[ray]): its absence is a broken environment, not a reason to skip.
    assert importlib.util.find_spec("ray") is not None, "Ray is missing: pip install 'rpt[ray]' (make install does)"
    assert RAY.is_file(), f"no ray executable at {RAY}"
    # Short: Ray's socket paths (<temp dir>/session_<date>_<pid>/sockets/plasma_store.1) must fit in 107 bytes.
    temp_dir = Path(tempfile.mkdtemp(prefix="rpt-ray-", dir="/tmp"))
    env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_")}
    env["RAY_USAGE_STATS_ENABLED"] = "0"
    env[MARKER] = str(temp_dir)
    port = _free_port()
    common = ["--num-cpus", "1", "--disable-usage-stats", "--temp-dir", str(temp_dir)]
    try:
        head = _ray("start", "--head", "--port", str(port), "--include-dashboard=false", *common, env=env)
        assert head.returncode == 0, head.stdout[-3000:] + head.stderr[-3000:]
        address = f"127.0.0.1:{port}"
        node = _ray("start", "--address", address, *common, env=env)
        assert node.returncode == 0, node.stdout[-3000:] + node.stderr[-3000:]
        cluster = Cluster(address, temp_dir, env)
        deadline = time.monotonic() + 60
        while len(cluster.node_ids) < 2 and time.monotonic() < deadline:
            cluster.node_ids = cluster.alive_nodes()
            if len(cluster.node_ids) < 2:
                time.sleep(1)
        assert len(cluster.node_ids) == 2, f"alive nodes: {cluster.node_ids}"
        assert set(cluster.raylets().values()) == cluster.node_ids
        yield cluster
    finally:
        left = _stop_marked(str(temp_dir))
        shutil.rmtree(temp_dir, ignore_errors=True)
        assert left == [], f"cluster processes still alive after SIGKILL: {left}"


def _stop_marked(value: str, grace: float = 15.0) -> list[int]:
    """Stop every process of this cluster (they all carry MARKER=value: `ray start` passed its environment on to
    the GCS, the raylets, their workers and the job processes): SIGTERM, then SIGKILL after ``grace`` seconds.
    Returns those still alive (none, normally)."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        for pid in _marked(value):
            try:
                os.kill(pid, sig)
            except OSError:
                pass
        deadline = time.monotonic() + grace
        while _marked(value) and time.monotonic() < deadline:
            time.sleep(0.2)
    return _marked(value)


class JobWatcher:
    """Records, while a sweep runs, on which node (the raylet above it) each job process runs."""

    def __init__(self, raylets: dict[int, str], root: Path) -> None:
        self.raylets, self.root = raylets, root
        self.jobs: dict[int, tuple[str, str]] = {}
        """pid -> (the job as its command and output, e.g. 'eval ippo_seed0/eval/selfplay_stochastic.csv', the
        ID of its node)."""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, daemon=True)

    def _watch(self) -> None:
        while not self._stop.is_set():
            for pid in _pids():
                argv = _cmdline(pid)
                if pid in self.jobs or "rpt_cli.cli" not in argv:
                    continue
                # job process <- Ray worker (ray::_ray_job) <- raylet
                worker = _parent(pid)
                raylet = _parent(worker) if worker else None
                if raylet in self.raylets and "--out" in argv:
                    command, output = argv[argv.index("rpt_cli.cli") + 1], argv[argv.index("--out") + 1]
                    job = f"{command} {os.path.relpath(output, self.root)}"
                    if "--part" in argv:  # the cross-play matrix's parts share its output folder
                        job += f" part {argv[argv.index('--part') + 1]}"
                    self.jobs[pid] = (job, self.raylets[raylet])
            self._stop.wait(0.2)

    def __enter__(self) -> JobWatcher:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def test_sweep_on_a_two_node_cluster_gives_the_local_results(
    local_sweep: Path, ray_cluster: Cluster, tmp_path: Path
) -> None:
    # local_sweep first: the cluster is started once the local sweep has done, and does not slow it down.
    cfg = tiny_config(tmp_path, name="cluster")
    rpt = Path(sys.executable).parent / "rpt"
    entry = [str(rpt)] if rpt.is_file() else [sys.executable, "-m", "rpt_cli.cli"]
    # No --workers: the sweep asks the cluster, two nodes of one CPU each, so two jobs run side by side and Ray
    # must put them on different nodes.
    argv = [*entry, "sweep", str(cfg), "--backend", "ray", "--address", ray_cluster.address]
    out = tmp_path / "cluster"
    with JobWatcher(ray_cluster.raylets(), out) as watcher:
        proc = subprocess.run(argv, cwd=tmp_path, env=ray_cluster.env, capture_output=True, text=True, timeout=600,
                              check=False)  # fmt: skip
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    # 10 jobs: 2 trainings, 2 self-plays, 3 ZSC (one over training), and the cross-play matrix in one part per
    # worker (2) before the whole.
    assert "sweep complete: 10 jobs" in proc.stdout
    record = json.loads((out / "sweep.json").read_text())
    assert record["backend"] == "ray" and record["report"] == "done" and record["workers"] == 2
    assert_same_results(out, local_sweep)
    # Both nodes took jobs, and are still alive.
    by_node: dict[str, list[str]] = {}
    for job, node in watcher.jobs.values():
        by_node.setdefault(node, []).append(job)
    assert set(by_node) == ray_cluster.node_ids, by_node
    # Each job seen, once (none retried).
    assert sorted(job for job, _ in watcher.jobs.values()) == sorted({job for job, _ in watcher.jobs.values()})
    assert len(watcher.jobs) == len(record["jobs"]) == 9, by_node
    assert {j["id"] for j in record["jobs"]} >= {"crossplay-part:1-of-2", "crossplay-part:2-of-2", "crossplay"}
    assert ray_cluster.alive_nodes() == ray_cluster.node_ids
