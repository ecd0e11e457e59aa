"""rpt's C++ gradient steps (``csrc/dense_steps.cpp``), built on first use and cached, and when they may run.

A DQN update and a PPO update's epochs are one call each. They carry the formulas of :mod:`losses` in C++ and
make the aten calls autograd's backward of those losses and of SB3's MLPs makes, in the same order; their loops
(PPO's loss head, the DQN step's MSE head, Adam's step counters) do only float32 operations whose result IEEE 754
fixes, in the kernels' order, compiled without fast-math or contraction; so they give autograd's bits
(``tests/test_densegrad.py``, ``tests/test_kernels.py``). What they save is the interpreter between those calls.
:func:`fast_path` hands them out only while the functions of :mod:`losses` they carry are the code they were
written for (:data:`WRITTEN_FOR`); an edited loss trains through autograd, so an edit is always what trains.

The extension is compiled once per source, torch and Python version by torch's ``cpp_extension`` (a C++
compiler and ``ninja``, a dependency of rpt), in a private temporary folder, then moved into the cache
(``$RPT_CACHE_DIR``, else ``$XDG_CACHE_HOME/rpt``, else ``~/.cache/rpt``) in one rename, so processes that
build at the same time do not wait on each other or on a lock a killed build left behind. ``make install``
builds it (:func:`main`). Where it cannot be built (no compiler), or with
``RPT_NATIVE=0``, :func:`module` returns None once and for all, with one warning, and autograd runs.
"""

from __future__ import annotations

import ast
import hashlib
import importlib.machinery
import importlib.util
import inspect
import os
import shutil
import sys
import tempfile
import textwrap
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


FAST_LOSSES = {"ppo": ("categorical", "ppo_loss"), "dqn": ("dqn_target", "double_dqn_target", "q_loss")}
"""Per algorithm with C++ steps, the functions of :mod:`losses` whose formulas those steps carry."""

WRITTEN_FOR = {
    "categorical": "98d62c96cdff242022937f5e3de8c9cbb82e6f98adcb1cc7487b9c02df9b2853",
    "ppo_loss": "36d50ad10b614f6cb0c94cefacdc5d32184f33a6f9a0fa71a29ffd0a91151932",
    "dqn_target": "253b2e77807a8a595c7f3d0fc1d12fb347a32c8f4383aa6afca63fdd543e3dc6",
    "double_dqn_target": "abe653441328f5ff30dbc4398640015c2ed1bf456c36b2dd3aa6628eed731b8a",
    "q_loss": "a5067229e29ebca265e8f3caf60f084decbf193e678c8a5cf1b8f87e8c6610b4",
}
"""The source fingerprint (:func:`fingerprint`) of each of those functions as the C++ steps implement it. An edit to
one of them turns its algorithm's C++ steps off; ``tests/test_losses.py`` holds these to the sources, so that a
change to a loss in rpt itself comes with the same change to ``csrc/dense_steps.cpp`` and a new fingerprint."""

_FINGERPRINTS: dict[int, tuple[object, str | None]] = {}
_WARNED: set[tuple[str, tuple[str, ...]]] = set()


def fingerprint(fn: object) -> str | None:
    """The SHA-256 of a function's code as Python parses it, its docstring, comments and layout left out (None
    where Python cannot find its source: a function made by ``exec`` or typed in an interactive session), once
    per function object."""
    known = _FINGERPRINTS.get(id(fn))
    if known is not None and known[0] is fn:
        return known[1]
    digest: str | None = None
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(fn)))  # type: ignore[arg-type]
    except (OSError, TypeError, SyntaxError):
        tree = None
    if tree is not None and tree.body and isinstance(tree.body[0], ast.FunctionDef | ast.AsyncFunctionDef):
        node = tree.body[0]
        if node.body and isinstance(node.body[0], ast.Expr) and isinstance(node.body[0].value, ast.Constant):
            node.body = node.body[1:] or [ast.Pass()]
        digest = hashlib.sha256(ast.unparse(node).encode()).hexdigest()
    _FINGERPRINTS[id(fn)] = (fn, digest)
    return digest


def changed_losses(algo: str) -> list[str]:
    """The functions of :mod:`losses` behind ``algo``'s C++ steps that are no longer what those steps implement."""
    from rpt_cli.learners import losses

    return [name for name in FAST_LOSSES[algo] if fingerprint(getattr(losses, name)) != WRITTEN_FOR[name]]


def fast_path(algo: str) -> Any:
    """The C++ steps for ``algo`` (``"ppo"`` or ``"dqn"``, which covers double DQN), or None: where they are off
    or cannot be built, and where a function of :mod:`losses` they carry has changed (edited, or replaced at run
    time). Then the update runs through autograd on :mod:`losses` as it is, and one warning says so."""
    ext = module()
    if ext is None:
        return None
    changed = changed_losses(algo)
    if not changed:
        return ext
    key = (algo, tuple(changed))
    if key not in _WARNED:
        _WARNED.add(key)
        names = ", ".join(f"rpt_cli/learners/losses.py:{name}" for name in changed)
        warnings.warn(
            f"rpt: {names} differs from what the C++ {algo.upper()} steps implement; {algo.upper()} updates run "
            "through autograd on the loss as it is now (slower; see docs/changing-a-learner.md)",
            RuntimeWarning,
            stacklevel=2,
        )
    return None


def main() -> None:
    """Build the extension now (``make install`` calls this), and say where it is."""
    if module() is None:
        raise SystemExit(
            "rpt: the C++ gradient steps are off or could not be built; training will run through autograd"
        )
    print(f"rpt: C++ gradient steps ready ({cache_dir() / _name()}.so)")
