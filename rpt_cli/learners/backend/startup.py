"""torch's compiler stack left unimported until something needs it.

torch marks some ``Optimizer`` methods (``add_param_group``, which ``__init__`` calls, ``zero_grad``,
``state_dict``, ``load_state_dict``) as never to be compiled, by a wrapper that imports ``torch._dynamo`` on its
first call. That import takes about 2.5 s on a 2 GHz CPU: more than training a small run, a third of a short
``rpt eval`` process.
rpt compiles nothing, and nothing can be compiling before ``torch._dynamo`` is imported (``torch.compile``
imports it), so until it is, such a method can run itself; from the first import on, torch's own wrapper runs,
as it would have. :func:`defer_dynamo` sets that up; ``base.optimizer_step`` starts a fused Adam's state without
``Optimizer.step`` (whose wrapper imports it too), so a default rpt training never imports it.
``tests/test_startup.py`` checks both.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

import torch
import torch._compile

_CACHE = "__dynamo_disable"
"""The attribute where torch's wrapper caches the compile-disabled function it builds on its first call."""


def _wrapper_code() -> object:
    return torch._compile._disable_dynamo(lambda: None).__code__


def _deferred(fn: Callable[..., Any], wrapper: Callable[..., Any]) -> Callable[..., Any]:
    def call(*args: Any, **kwargs: Any) -> Any:
        if "torch._dynamo" not in sys.modules:
            return fn(*args, **kwargs)
        # Imported since: hand over to torch's wrapper, which builds and caches its own (pop: another thread
        # may have handed over already).
        vars(fn).pop(_CACHE, None)
        return wrapper(*args, **kwargs)

    return call


def _subclasses(cls: type) -> list[type]:
    out = [cls]
    sub: type
    for sub in cls.__subclasses__():
        out += _subclasses(sub)
    return out


def defer_dynamo() -> int:
    """Let every torch ``Optimizer`` class's compile-disabled methods run without importing ``torch._dynamo``
    until it is imported; how many methods were set up (0 once it is imported, or when torch's wrapper is not
    the one this module knows)."""
    if "torch._dynamo" in sys.modules:
        return 0
    code = _wrapper_code()
    count = 0
    for cls in _subclasses(torch.optim.Optimizer):
        for attr in vars(cls).values():
            fn = getattr(attr, "__wrapped__", None)
            if getattr(attr, "__code__", None) is code and fn is not None and not hasattr(fn, _CACHE):
                setattr(fn, _CACHE, _deferred(fn, attr))
                count += 1
    return count
