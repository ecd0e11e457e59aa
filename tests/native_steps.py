"""The C++ gradient steps for tests that run them: skipped only where they cannot be built here (``RPT_NATIVE=0``,
or no C++ compiler); where a compiler is and the build still failed, the test fails instead of passing quietly."""

from __future__ import annotations

import shutil
from typing import Any

import pytest

from rpt_cli.learners.backend import native

HAVE_COMPILER = shutil.which("c++") is not None or shutil.which("g++") is not None


def cpp_steps() -> Any:
    """The built extension, or a skip where this machine cannot have it, or a failure where it should."""
    ext = native.module()
    if ext is None:
        if not native.enabled():
            pytest.skip("RPT_NATIVE=0 turns the C++ gradient steps off")
        if not HAVE_COMPILER:
            pytest.skip("no C++ compiler here to build the C++ gradient steps")
        pytest.fail("a C++ compiler is here, but the C++ gradient steps did not build (see the warning)")
    return ext
