"""When a learner's update may take the C++ steps: only where they have shown, on the code that runs now, that they
give the bits the update written in Python gives.

Two conditions, both required, checked by :func:`choose` at every update that the C++ steps could take:

* **The code is the code they were written for.** The Python update they stand in for (its reference: PPO's
  epoch loop, the DQN family's gradient steps and target blends) and everything it calls in rpt, followed
  through the names its bytecode reads (module functions, constants, methods of the learner's class, attributes
  of rpt modules), is fingerprinted function by function and constant by constant (:func:`update_code`) and
  compared with :data:`WRITTEN_FOR_FILE`. An edit anywhere on that path, a constant included, a function or constant
  put in place of another at run time, a subclass's or an instance's override, turns the C++ steps off for that
  learner: it trains through autograd on the code as it is, with one warning per process that names what
  changed. This covers edits whose effect shows only in some states (an early stop on a KL threshold that the
  first update never reaches).
* **It is shown, not assumed.** The first time in a process that a learner's update could take the C++ steps,
  it runs that update both ways from the same state (parameters, optimiser moments and step counters, generator
  states, counters) and compares every tensor and figure bit for bit. Equal: the C++ steps take this learner's
  updates from then on. Different, or the C++ call failed: the learner trains through autograd, with one warning
  per process naming the learner and the first value that differs. Either way that update's result is
  autograd's. This covers what no fingerprint sees: another torch or SB3, a hook, a machine.

``--fast-path off`` (:func:`set_mode`) or ``RPT_NATIVE=0`` turns the C++ steps off everywhere. Worker processes
import rpt's files afresh, so a replacement made at run time does not reach them: :func:`replaced_at_run_time`
lets the learner pool refuse such a run. :func:`main` (``python -c "from rpt_cli.learners.backend import proof;
proof.main()"``) writes :data:`WRITTEN_FOR_FILE` anew, and ``tests/test_fast_path.py`` holds it to the code: a
change to an update in rpt itself comes with the same change to ``csrc/dense_steps.cpp``.
"""

from __future__ import annotations

import ast
import hashlib
import inspect
import json
import os
import sys
import textwrap
import types
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, Literal, TypeVar

import numpy as np
import torch

from rpt_cli.learners.backend import densegrad

Mode = Literal["auto", "off"]
MODES: tuple[str, ...] = ("auto", "off")

WRITTEN_FOR_FILE = Path(__file__).resolve().parent / "written_for.json"
"""Per algorithm with C++ steps, the fingerprint of each function and constant of its reference update."""

REFERENCES: dict[str, tuple[str, ...]] = {"ppo": ("_ppo_epochs",), "dqn": ("_stepwise_update",)}
"""Per algorithm with C++ steps, the learner methods whose work those steps do: the start of the walk."""

_LITERALS = (int, float, complex, str, bytes, bool, type(None), tuple, frozenset)

_mode: Mode = "off" if os.environ.get("RPT_FAST_PATH") == "off" else "auto"
_WRITTEN_FOR: dict[str, dict[str, str]] | None = None
_WARNED: set[tuple[str, ...]] = set()

T = TypeVar("T")


def set_mode(mode: str) -> None:
    """``"auto"``: the C++ steps where :func:`choose` finds they apply; ``"off"``: autograd for every update."""
    global _mode
    if mode not in MODES:
        raise ValueError(f"fast path {mode!r}: use one of {', '.join(MODES)}")
    _mode = "off" if mode == "off" else "auto"


def mode() -> Mode:
    """The mode in force in this process."""
    return _mode


# ----------------------------------------------------------------------------------------------- the code walk


def _ours(fn: object) -> bool:
    """Whether a function belongs on the walk: rpt's own, or a researcher's (a script, a notebook, a package of
    theirs), not the standard library's or an installed third-party package's (those are the proof's to cover)."""
    module = getattr(fn, "__module__", None) or ""
    top = module.split(".")[0]
    if top == "rpt_cli":
        return True
    if not top or top in sys.stdlib_module_names or top == "builtins":
        return False
    where = str(getattr(sys.modules.get(top), "__file__", "") or "")
    return "site-packages" not in where and "dist-packages" not in where


def _codes(code: types.CodeType) -> Iterator[types.CodeType]:
    yield code
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            yield from _codes(const)


def _function(value: object) -> types.FunctionType | None:
    """The Python function behind a value found on the walk (a function, a method's or property's function)."""
    if isinstance(value, staticmethod | classmethod):
        value = value.__func__
    if isinstance(value, property):
        value = value.fget
    if isinstance(value, types.MethodType):
        value = value.__func__
    return value if isinstance(value, types.FunctionType) else None


def source_digest(fn: types.FunctionType) -> str:
    """SHA-256 of a function's code as Python parses it, its docstring, comments and layout left out; for one whose
    source Python cannot find (made by ``exec``, typed at a prompt), of its bytecode, which matches no fingerprint."""
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(fn)))
    except (OSError, TypeError, SyntaxError):
        tree = None
    node = tree.body[0] if tree is not None and tree.body else None
    if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
        if node.body and isinstance(node.body[0], ast.Expr) and isinstance(node.body[0].value, ast.Constant):
            node.body = node.body[1:] or [ast.Pass()]
        text = ast.unparse(node)
    else:
        text = f"no source: {fn.__code__.co_code.hex()} {fn.__code__.co_consts!r}"
    return hashlib.sha256(text.encode()).hexdigest()


Binding = tuple[Any, str, object]
"""Where the walk found a value: (the namespace or class or learner, the name, the value)."""


def walk(learner: object, algo: str) -> dict[str, Binding]:
    """The reference update of ``algo`` (:data:`REFERENCES`) on ``learner`` and everything in it the walk reaches,
    by key: ``self.<name>`` for the learner's methods (its own attribute, else its class's), ``<module>.<name>``
    for a module's function or constant."""
    cls = type(learner)
    found: dict[str, Binding] = {}
    todo: list[tuple[str, Binding]] = []

    def method(name: str) -> None:
        own = _function(vars(learner).get(name))
        if own is not None:  # a function set on the learner itself stands in for its class's method
            todo.append((f"self.{name}", (learner, name, vars(learner)[name])))
            return
        for klass in cls.__mro__:
            if name in vars(klass):
                value = vars(klass)[name]
                if _function(value) is not None and _ours(_function(value)):
                    todo.append((f"self.{name}", (klass, name, value)))
                return

    for name in REFERENCES[algo]:
        method(name)
    while todo:
        key, binding = todo.pop()
        if key in found:
            continue
        found[key] = binding
        fn = _function(binding[2])
        if fn is None:
            continue
        names = {name for code in _codes(fn.__code__) for name in code.co_names}
        spaces = [fn.__globals__]
        spaces += [vars(v) for v in fn.__globals__.values() if isinstance(v, types.ModuleType) and _ours_module(v)]
        for name in sorted(names):
            if any(name in vars(klass) for klass in cls.__mro__) or _function(vars(learner).get(name)) is not None:
                method(name)
            for space in spaces:
                if name not in space:
                    continue
                value = space[name]
                where = f"{space.get('__name__', '?')}.{name}"
                inner = _function(value)
                if inner is not None and _ours(inner):
                    todo.append((where, (space, name, value)))
                elif isinstance(value, _LITERALS):
                    todo.append((where, (space, name, value)))
    return found


def _ours_module(module: types.ModuleType) -> bool:
    """Whether a module's functions belong on the walk (:func:`_ours`; this module's own do not)."""
    return module.__name__ != __name__ and _ours(types.SimpleNamespace(__module__=module.__name__))


def digest(binding: Binding) -> str:
    """The fingerprint of one value the walk found: a function's :func:`source_digest`, a literal's repr."""
    fn = _function(binding[2])
    if fn is not None:
        return source_digest(fn)
    return hashlib.sha256(f"{type(binding[2]).__name__} {binding[2]!r}".encode()).hexdigest()


def update_code(learner: object, algo: str) -> dict[str, str]:
    """The fingerprint of each function and constant on ``algo``'s reference update, as it is now."""
    return {key: digest(binding) for key, binding in sorted(walk(learner, algo).items())}


def written_for() -> dict[str, dict[str, str]]:
    """:data:`WRITTEN_FOR_FILE`, read once."""
    global _WRITTEN_FOR
    if _WRITTEN_FOR is None:
        _WRITTEN_FOR = json.loads(WRITTEN_FOR_FILE.read_text()) if WRITTEN_FOR_FILE.is_file() else {}
    return _WRITTEN_FOR


def changed(now: dict[str, str], then: dict[str, str]) -> list[str]:
    """The keys whose fingerprints differ, or that one side has and the other not, in order."""
    return sorted(k for k in now.keys() | then.keys() if now.get(k) != then.get(k))


class _CodeCheck:
    """One learner's view of its reference update: the walk's bindings, checked for identity at every update (a
    few dozen lookups), and walked and fingerprinted again only where one has changed."""

    def __init__(self) -> None:
        self.bindings: list[Binding] = []
        self.methods: set[str] = set()
        """The learner methods on the walk that its class, not the learner itself, provides."""
        self.differs: list[str] = []

    def current(self, learner: object, algo: str) -> list[str]:
        if (
            self.bindings
            and not any(_function(vars(learner).get(name)) is not None for name in self.methods)
            and all(_lookup(owner, name) is value for owner, name, value in self.bindings)
        ):
            return self.differs
        found = walk(learner, algo)
        self.bindings = list(found.values())
        self.methods = {k[5:] for k, (owner, _, _) in found.items() if k.startswith("self.") and owner is not learner}
        self.differs = changed({k: digest(b) for k, b in found.items()}, written_for().get(algo, {}))
        return self.differs


def _lookup(owner: Any, name: str) -> object:
    if isinstance(owner, dict):
        return owner.get(name)
    if isinstance(owner, type):
        return vars(owner).get(name)
    return vars(owner).get(name, vars(type(owner)).get(name))


# ------------------------------------------------------------------------------------------------ the proof


State = dict[str, Any]
"""A learner's training state as the proof saves, restores and compares it: names to tensors, arrays or figures."""


def module_state(policy: torch.nn.Module, optimizer: torch.optim.Optimizer) -> State:
    """The policy's parameters and buffers and the optimiser's per-parameter state, cloned, by name."""
    out: State = {f"parameter {name}": t.detach().clone() for name, t in policy.state_dict(keep_vars=True).items()}
    names = {id(p): name for name, p in policy.named_parameters()}
    for group in optimizer.param_groups:
        for p in group["params"]:
            for key, value in optimizer.state.get(p, {}).items():
                out[f"optimizer {names.get(id(p), '?')} {key}"] = (
                    value.detach().clone() if isinstance(value, torch.Tensor) else value
                )
    return out


def restore_module_state(policy: torch.nn.Module, optimizer: torch.optim.Optimizer, saved: State) -> None:
    """Put :func:`module_state`'s tensors back in place (the same tensor objects, so plans that hold them stay
    valid), and drop optimiser state that the saved state did not have."""
    params = policy.state_dict(keep_vars=True)
    names = {id(p): name for name, p in policy.named_parameters()}
    with torch.no_grad():
        for name, tensor in params.items():
            tensor.copy_(saved[f"parameter {name}"])
        for group in optimizer.param_groups:
            for p in group["params"]:
                state = optimizer.state.get(p)
                if state is None:
                    continue
                for key in list(state):
                    value = saved.get(f"optimizer {names.get(id(p), '?')} {key}")
                    if value is None:
                        del state[key]
                    elif isinstance(state[key], torch.Tensor):
                        state[key].copy_(value)
                    else:
                        state[key] = value
                if not state:
                    del optimizer.state[p]


def flatten(value: Any, name: str = "result") -> State:
    """A result (tensors, numbers, arrays, in lists, tuples and dicts) as names to leaves, for :func:`difference`."""
    if isinstance(value, dict):
        return {k: v for key, item in value.items() for k, v in flatten(item, f"{name} {key}").items()}
    if isinstance(value, list | tuple):
        return {k: v for i, item in enumerate(value) for k, v in flatten(item, f"{name}[{i}]").items()}
    return {name: value}


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, torch.Tensor) or isinstance(b, torch.Tensor):
        if not (isinstance(a, torch.Tensor) and isinstance(b, torch.Tensor)):
            return False
        if a.shape != b.shape or a.dtype != b.dtype:
            return False
        # Flat, so that a 0-d tensor (an optimiser's step count) has a byte view too.
        return densegrad.same_bits(a.detach().reshape(-1).contiguous(), b.detach().reshape(-1).contiguous())
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()
    if isinstance(a, float) and isinstance(b, float):
        return np.float64(a).tobytes() == np.float64(b).tobytes()
    return bool(a == b)


def difference(a: State, b: State) -> str | None:
    """The first name (in ``a``'s order) whose values differ bit for bit, or that one side lacks; None if none."""
    for name in [*a, *(k for k in b if k not in a)]:
        if name not in a or name not in b or not _same(a[name], b[name]):
            return name
    return None


class FastPath:
    """Per learner: whether its updates take the C++ steps (:func:`choose` decides)."""

    def __init__(self, algo: str) -> None:
        self.algo = "dqn" if algo == "ddqn" else algo  # double DQN is a flag of DQN's update
        self.proven: bool | None = None
        """None until this process's proof has run for this learner; then whether the C++ steps passed it."""
        self.code = _CodeCheck()

    def __deepcopy__(self, memo: dict[int, Any]) -> FastPath:
        # A copy of a learner proves itself again (the walk's bindings hold module namespaces, which do not copy).
        return FastPath(self.algo)

    def __getstate__(self) -> dict[str, Any]:
        return {"algo": self.algo}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["algo"])  # type: ignore[misc]


def choose(
    gate: FastPath,
    learner: Any,
    fast: Callable[[], T] | None,
    reference: Callable[[], T],
    save: Callable[[], State],
    restore: Callable[[State], None],
) -> T:
    """One update, by the C++ steps (``fast``, None where they do not apply) or by its Python reference.

    ``save`` returns the learner's training state (all the update changes), ``restore`` puts a saved one back. The
    reference runs where the mode is off, where the code is not the code the C++ steps were written for, and where
    the proof failed; the first update that could take the C++ steps runs both from one saved state and keeps the
    reference's result."""
    if fast is None or _mode == "off":
        return reference()
    differs = gate.code.current(learner, gate.algo)
    name = gate.algo.upper()
    if differs:
        listed = ", ".join(differs[:4]) + (", ..." if len(differs) > 4 else "")
        _warn_once(
            ("code", gate.algo, *differs),
            lambda: (
                f"rpt: {learner._describe()}: "
                f"the {name} update's code differs from what the C++ steps were written for ({listed}); "
                "it trains through autograd on the code as it is (same results as RPT_NATIVE=0, slower)"
            ),
        )
        return reference()
    if gate.proven:
        return fast()
    if gate.proven is False:
        return reference()
    before = save()
    try:
        by_fast = fast()
    except Exception as exc:  # a C++ step that cannot run here: the reference can
        failure = f"{type(exc).__name__}: {exc}"
        restore(before)
        gate.proven = False
        _warn_once(
            ("proof", gate.algo),
            lambda: f"rpt: {learner._describe()}: the C++ {name} steps failed ({failure}); it trains through autograd",
        )
        return reference()
    after_fast = {**flatten(save(), "state"), **flatten(by_fast)}
    restore(before)
    by_reference = reference()
    differs_at = difference({**flatten(save(), "state"), **flatten(by_reference)}, after_fast)
    gate.proven = differs_at is None
    if differs_at is not None:
        _warn_once(
            ("proof", gate.algo),
            lambda: (
                f"rpt: {learner._describe()}: the C++ {name} steps and autograd differ after one update "
                f"({differs_at} first); it trains through autograd (same results as RPT_NATIVE=0, slower)"
            ),
        )
    return by_reference


def _warn_once(key: tuple[str, ...], message: Callable[[], str]) -> None:
    """One warning per ``key`` and process; the message is made only when it is said (not at every update)."""
    if key not in _WARNED:
        _WARNED.add(key)
        warnings.warn(message(), RuntimeWarning, stacklevel=3)


# --------------------------------------------------------------------------------------- replaced at run time

_IMPORTED: dict[int, dict[str, object]] = {}
"""Per module namespace of rpt's learners (by the namespace's id) and per class (by the class's id), its bindings
as imported (:func:`record_imports`)."""


def record_imports() -> None:
    """Record the bindings of every loaded ``rpt_cli.learners`` module and of its classes as they are now: the
    package calls this once all its modules are imported, before any caller can have replaced anything."""
    for name, module in list(sys.modules.items()):
        if name.startswith("rpt_cli.learners") and isinstance(module, types.ModuleType):
            space = vars(module)
            _IMPORTED.setdefault(id(space), dict(space))
            for value in list(space.values()):
                if isinstance(value, type) and value.__module__ == name:
                    _IMPORTED.setdefault(id(value), dict(vars(value)))


def replaced_at_run_time(learner: object, algo: str) -> list[str]:
    """What a worker process, which imports rpt's files afresh, would not train as this process does: the keys on
    the reference update of ``algo`` (``"ppo"`` or ``"dqn"``) of ``learner`` (of the class to check) whose value is
    not the one rpt's modules had when imported (a function or constant put in place at run time, an instance's
    override). Walks the code, so it is for a pool's start, not for every update."""
    out: set[str] = set()
    for key, (owner, name, value) in walk(learner, algo).items():
        if not isinstance(owner, dict | type):  # a function set on the learner itself
            out.add(key)
            continue
        imported = _IMPORTED.get(id(owner))
        if imported is not None and imported.get(name) is not value:
            out.add(key)
    return sorted(out)


def main() -> None:
    """Write :data:`WRITTEN_FOR_FILE` from the code as it is (after the C++ steps were changed to match it)."""
    import gymnasium as gym

    from rpt_cli.learners import make_learner

    obs, act = gym.spaces.Box(-1.0, 1.0, (3,), np.float32), gym.spaces.Discrete(2)
    table = {algo: update_code(make_learner(algo, obs, act, seed=0), algo) for algo in REFERENCES}
    WRITTEN_FOR_FILE.write_text(json.dumps(table, indent=1, sort_keys=True) + "\n")
    print(f"rpt: wrote {WRITTEN_FOR_FILE} ({', '.join(f'{a}: {len(t)} entries' for a, t in table.items())})")
