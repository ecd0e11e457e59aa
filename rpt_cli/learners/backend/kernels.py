"""GAE's backward recursion as a compiled loop: the same float32 operations, in the same order, as the Python loop
it stands for (``+`` and ``*``, whose float32 result IEEE 754 fixes), without the interpreter per transition. numba
compiles without ``fastmath`` and with numpy's error model, so nothing is contracted into a fused multiply-add or
reordered (``tests/test_gae.py`` holds it to a float64 oracle and to SB3's own recursion).
"""

from __future__ import annotations

import numba as nb
import numpy as np

_jit = nb.njit(cache=True, nogil=True, fastmath=False, error_model="numpy")

F32 = np.float32


@_jit
def gae_recursion(delta, carry, successor, out):
    """``A[i] = delta[i] + carry[i] * A[successor[i]]`` (``0`` where a transition has no successor), from the last
    transition back: a successor always comes later in insertion order."""
    zero = F32(0.0)
    for i in range(delta.shape[0] - 1, -1, -1):
        k = successor[i]
        out[i] = delta[i] + carry[i] * (out[k] if k >= 0 else zero)
