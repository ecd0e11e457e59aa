"""rpt's C++ gradient steps (``csrc/dense_steps.cpp``), built on first use and cached, and when they may run.

A DQN update and a PPO update's epochs are one call each. They carry the formulas of ``ppo.py`` and ``dqn.py`` in
C++ and make the aten calls autograd's backward of those losses and of SB3's MLPs makes, in the same order; their loops
(PPO's loss head, the DQN step's MSE head, Adam's step counters) do only float32 operations whose result IEEE 754
fixes, in the kernels' order, compiled without fast-math or contraction; so they give autograd's bits
(``tests/test_densegrad.py``, ``tests/test_kernels.py``). What they save is the interpreter between those calls.
A learner takes them only where :mod:`proof` finds that they give, on the code as it is, the bits of the Python
update they stand in for; anywhere else it trains through autograd, so an edit is always what trains.

The extension is compiled once per source, torch and Python version by torch's ``cpp_extension`` (a C++
compiler and ``ninja``, a dependency of rpt), in a private temporary folder, then moved into the cache
(``$RPT_CACHE_DIR``, else ``$XDG_CACHE_HOME/rpt``, else ``~/.cache/rpt``) in one rename, so processes that
build at the same time do not wait on each other or on a lock a killed build left behind. ``make install``
builds it (:func:`main`). Where it cannot be built (no compiler), or with
``RPT_NATIVE=0``, :func:`module` returns None once and for all, with one warning, and autograd runs.
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import os
import shutil
import sys
import tempfile
import warnings
from pathlib import Path
from types import ModuleType
from typing import Any

import torch

SOURCE = Path(__file__).resolve().parent / "csrc" / "dense_steps.cpp"

ACTIVATION_CODES = {None: 0, "relu": 1, "tanh": 2}
"""The C++ side's activation codes (``kNone``, ``kRelu``, ``kTanh``)."""

_UNSET = object()
_MODULE: Any = _UNSET


def enabled() -> bool:
    """Whether the environment allows the C++ steps (``RPT_NATIVE=0`` turns them off)."""
    return os.environ.get("RPT_NATIVE", "1") != "0"


def cache_dir() -> Path:
    """Where built extensions are kept."""
    root = os.environ.get("RPT_CACHE_DIR")
    if root:
        return Path(root)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "rpt"


def _name(source: Path | None = None) -> str:
    """The extension's module name: one per source (``SOURCE`` by default), torch and Python version (a change of
    any rebuilds it)."""
    digest = hashlib.sha256()
    digest.update((source or SOURCE).read_bytes())
    digest.update(f"{torch.__version__} {sys.version_info[:2]} {sys.platform}".encode())
    return f"rpt_dense_steps_{digest.hexdigest()[:16]}"


def _import(name: str, path: Path) -> ModuleType:
    loader = importlib.machinery.ExtensionFileLoader(name, str(path))
    spec = importlib.util.spec_from_file_location(name, path, loader=loader)
    assert spec is not None
    mod = importlib.util.module_from_spec(spec)
    loader.exec_module(mod)
    return mod


def _build(name: str, target: Path, source: Path) -> ModuleType:
    """Compile into a fresh temporary folder, then move the library into ``target`` in one rename."""
    from torch.utils import cpp_extension

    target.parent.mkdir(parents=True, exist_ok=True)
    build = Path(tempfile.mkdtemp(prefix=f"{name}-", dir=target.parent))
    path = os.environ.get("PATH", "")
    try:
        # ninja comes as a Python package; its binary sits beside this interpreter's scripts, which need not be
        # on PATH (a venv's rpt run without activating the venv).
        os.environ["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), path])
        # No fast-math and no contraction into fused multiply-adds: the head's loops must round as torch's ops.
        flags = ["-O3", "-fno-fast-math", "-ffp-contract=off"]
        mod = cpp_extension.load(name, [str(source)], extra_cflags=flags, build_directory=str(build), verbose=False)
        os.replace(build / f"{name}.so", target)
        return mod
    finally:
        os.environ["PATH"] = path
        shutil.rmtree(build, ignore_errors=True)


def module() -> Any:
    """The built extension, or None where the C++ steps are off or cannot be built (decided once per process)."""
    global _MODULE
    if _MODULE is _UNSET:
        _MODULE = None
        if enabled():
            try:
                _MODULE = load()
            except Exception as exc:  # any failure to build leaves autograd, which gives the same bits
                warnings.warn(
                    f"rpt: the C++ gradient steps could not be built ({type(exc).__name__}: {exc}); "
                    "training runs through autograd (same results, slower)",
                    RuntimeWarning,
                    stacklevel=2,
                )
    return _MODULE


def load(source: Path | None = None) -> ModuleType:
    """The extension built from ``source`` (``SOURCE`` by default): from the cache, else built into it first.
    :func:`module` loads this checkout's; ``experiments/bench/native_ab.py`` also loads another revision's, to
    time the two in one process."""
    source = source or SOURCE
    name = _name(source)
    target = cache_dir() / f"{name}.so"
    return _import(name, target) if target.exists() else _build(name, target, source)


def activation_codes(activations: tuple[str | None, ...]) -> list[int]:
    """A chain's activations as the C++ side's codes."""
    return [ACTIVATION_CODES[a] for a in activations]


def main() -> None:
    """Build the extension now (``make install`` calls this), and say where it is."""
    if module() is None:
        raise SystemExit(
            "rpt: the C++ gradient steps are off or could not be built; training will run through autograd"
        )
    print(f"rpt: C++ gradient steps ready ({cache_dir() / _name()}.so)")
