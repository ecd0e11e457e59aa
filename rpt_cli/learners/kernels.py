"""Elementwise parts of a gradient step as compiled loops: the same float32 operations, in the same order, as the
torch ops they stand for, in one pass instead of one kernel call each.

A PPO minibatch's loss and its gradient at the logits are some forty elementwise torch ops on (batch, n_actions)
and (batch,) tensors, each a few hundred multiplications. Their cost is the calls, not the arithmetic, and it
grows when the matrix products around them have pushed torch's and Python's own data out of the caches. These
loops do that arithmetic in four calls. Only operations whose float32 result IEEE 754 fixes are written here
(``+ - * /``, comparisons, selections, ``min``/``max``); the transcendental functions and the reductions
(``logsumexp``, ``softmax`` and its backward, ``exp``, ``mean``, ``std``, row sums) stay torch's, whose kernels
order and round them their own way. numba compiles without ``fastmath`` and with numpy's error model, so nothing
is contracted into a fused multiply-add, reordered or checked for a zero divisor: each line gives the bits of the
torch op it stands for. ``tests/test_kernels.py`` holds every output equal, bit for bit, to the torch ops
(``onpolicy._torch_head``) on random and edge-case minibatches, and the PPO updates built on them equal to the
autograd step (``tests/test_densegrad.py``).
"""

from __future__ import annotations

import numba as nb
import numpy as np

_jit = nb.njit(cache=True, nogil=True, fastmath=False, error_model="numpy")

F32 = np.float32


@_jit
def ppo_logits(raw, lse, actions, old_log_prob, advantages, mean, std_eps, normalize, f32_min, out_logits,
               out_clamped, out_log_prob, out_log_ratio, out_advantages):  # fmt: skip
    """From the actor's raw logits and their ``logsumexp`` (``lse``, (n, 1)): ``logits = raw - lse``, ``clamped =
    clamp(logits, min=f32_min)`` (NaN kept), the taken action's log-probability and its log-ratio to the old one,
    and the advantages, ``(a - mean) / std_eps`` where ``normalize`` (``std_eps``: ``std + 1e-8`` in float32)."""
    n, n_actions = raw.shape
    for i in range(n):
        shift = lse[i, 0]
        for j in range(n_actions):
            x = raw[i, j] - shift
            out_logits[i, j] = x
            out_clamped[i, j] = x if (x != x or x >= f32_min) else f32_min
        a = actions[i]
        if a < 0 or a >= n_actions:
            raise IndexError("action index out of range")
        out_log_prob[i] = out_logits[i, a]
        out_log_ratio[i] = out_logits[i, a] - old_log_prob[i]
        out_advantages[i] = (advantages[i] - mean) / std_eps if normalize else advantages[i]


@_jit
def ppo_objective_grads(advantages, ratio, probs, clamped, logits, low, high, grad_min, grad_half, grad_entropy,
                        f32_min, out_unclipped, out_clipped, out_grad_probs, out_grad_clamp,
                        out_grad_log_prob):  # fmt: skip
    """The clipped objective's two surrogates, and the gradients that flow back from ``policy_loss +
    ent_coef * entropy_loss``: at the log-probability (through ``min``, the ratio and its ``clamp``), at the
    softmax's output (``grad_probs``) and through the entropy's ``clamp`` (zero where a logit is below
    ``f32_min``). ``grad_min = -1/n`` and ``grad_half = grad_min / 2`` are ``-mean``'s gradient at each element and
    ``minimum``'s share of it at a tie; ``grad_entropy`` is ``-(-ent_coef / n)``, the gradient at each product
    ``clamped * probs`` of the entropy's sum."""
    n, n_actions = probs.shape
    zero = F32(0.0)
    for i in range(n):
        r = ratio[i]
        a = advantages[i]
        kept = r if r != r else (low if r < low else (high if r > high else r))
        unclipped = a * r
        clipped = a * kept
        out_unclipped[i] = unclipped
        out_clipped[i] = clipped
        share = grad_half if unclipped == clipped else grad_min
        g_unclipped = zero if unclipped > clipped else share
        g_clipped = zero if unclipped < clipped else share
        g_ratio = g_unclipped * a + ((g_clipped * a) if (r >= low and r <= high) else zero)
        out_grad_log_prob[i] = g_ratio * r
        for j in range(n_actions):
            out_grad_probs[i, j] = grad_entropy * clamped[i, j]
            out_grad_clamp[i, j] = (grad_entropy * probs[i, j]) if logits[i, j] >= f32_min else zero


@_jit
def ppo_logit_grads(grad_clamp, grad_softmax, grad_log_prob, actions, out_grad_logits, out_negated):
    """The logits' three gradients summed in autograd's order, ``(clamp's + softmax's) + gather's`` (the gather's
    being ``0 + g`` at the taken action, as its ``scatter_add`` into zeros gives, and ``0`` elsewhere), and their
    negation, whose row sums are the ``logsumexp``'s gradient."""
    n, n_actions = grad_clamp.shape
    zero = F32(0.0)
    for i in range(n):
        a = actions[i]
        for j in range(n_actions):
            g = (grad_clamp[i, j] + grad_softmax[i, j]) + ((zero + grad_log_prob[i]) if j == a else zero)
            out_grad_logits[i, j] = g
            out_negated[i, j] = -g


@_jit
def ppo_raw_grads(grad_logits, grad_lse, exp_logits, out):
    """The raw logits' gradient: the logits' own plus the ``logsumexp``'s times ``exp(raw - lse)``."""
    n, n_actions = grad_logits.shape
    for i in range(n):
        g = grad_lse[i, 0]
        for j in range(n_actions):
            out[i, j] = grad_logits[i, j] + g * exp_logits[i, j]


@_jit
def gae_recursion(delta, carry, successor, out):
    """``A[i] = delta[i] + carry[i] * A[successor[i]]`` (``0`` where a transition has no successor), from the last
    transition back: a successor always comes later in insertion order."""
    zero = F32(0.0)
    for i in range(delta.shape[0] - 1, -1, -1):
        k = successor[i]
        out[i] = delta[i] + carry[i] * (out[k] if k >= 0 else zero)
