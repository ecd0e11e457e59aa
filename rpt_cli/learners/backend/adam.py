"""A plain fused Adam stepped without ``Optimizer.step``'s Python layers, and ``zero_grad`` without its profiler
record: the same bits (``tests/test_startup.py``, ``tests/test_learner_io.py``), less interpreter per step.

:func:`optimizer_step` is ``optimizer.step()`` for any optimiser; the algorithms call it where they step, and
:func:`clear_grads` where they zero the gradients. The C++ steps take :func:`fused_adam_state`'s lists.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any, NamedTuple, cast

import torch
import torch.optim.optimizer as _torch_optimizer

from rpt_cli.learners.backend import densegrad


def clear_grads(optimizer: torch.optim.Optimizer) -> None:
    """``optimizer.zero_grad()`` (``set_to_none=True``, torch's default) without its per-call profiler record."""
    for group in optimizer.param_groups:
        for param in group["params"]:
            param.grad = None


class FusedAdamState(NamedTuple):
    """What ``Adam.step`` hands ``torch._fused_adam_`` for a plain fused Adam (:func:`fused_adam_state`)."""

    params: list[torch.Tensor]
    exp_avgs: list[torch.Tensor]
    exp_avg_sqs: list[torch.Tensor]
    steps: list[torch.Tensor]
    lr: float
    beta1: float
    beta2: float
    eps: float


def plain_fused_group(optimizer: torch.optim.Optimizer) -> dict[str, Any] | None:
    """The one param group of a plain fused ``torch.optim.Adam`` (one group, no hooks, no amsgrad, maximize,
    weight decay or capturable), else None."""
    if type(optimizer) is not torch.optim.Adam or len(optimizer.param_groups) != 1:
        return None
    group = optimizer.param_groups[0]
    plain = group.get("fused") and not (
        group["amsgrad"]
        or group["maximize"]
        or group["capturable"]
        or group["differentiable"]
        or group.get("decoupled_weight_decay")
        or group["weight_decay"]
        or optimizer._optimizer_step_pre_hooks
        or optimizer._optimizer_step_post_hooks
        or _torch_optimizer._global_optimizer_pre_hooks
        or _torch_optimizer._global_optimizer_post_hooks
    )
    return group if plain else None


def fused_adam_state(optimizer: torch.optim.Optimizer) -> FusedAdamState | None:
    """The fused kernel's arguments, for a plain fused ``torch.optim.Adam`` (:func:`plain_fused_group`) whose
    parameters all have a state (it has stepped once, or :func:`optimizer_step` started it); else None."""
    group = plain_fused_group(optimizer)
    if group is None:
        return None
    params = group["params"]
    state = optimizer.state
    if not all(p in state for p in params):
        return None
    states = [state[p] for p in params]
    return FusedAdamState(
        params,
        [st["exp_avg"] for st in states],
        [st["exp_avg_sq"] for st in states],
        [st["step"] for st in states],
        group["lr"],
        group["betas"][0],
        group["betas"][1],
        group["eps"],
    )


def _start_fused_adam_state(optimizer: torch.optim.Optimizer) -> bool:
    """A plain fused Adam's state, made as its first ``step()`` makes it (``Adam._init_group``): per parameter,
    in the group's order, a float32 zero step counter on the parameter's device and zero moments shaped like it.
    Only where no parameter has a state yet and each has a dense gradient, on real floating-point CPU tensors
    (what torch's fused CPU kernel takes); elsewhere ``step()`` does it (and raises where it must).
    ``tests/test_startup.py`` holds the state and the steps after it equal to ``step()``'s. Whether it started it."""
    group = plain_fused_group(optimizer)
    if group is None:
        return False
    params, state = group["params"], optimizer.state
    if not params or any(p in state for p in params):
        return False
    if not all(
        p.grad is not None
        and not p.grad.is_sparse
        and p.device.type == "cpu"
        and torch.is_floating_point(p)
        and not torch.is_complex(p)
        for p in params
    ):
        return False
    for p in params:
        state[p] = {
            "step": torch.zeros((), dtype=torch.float32, device=p.device),
            "exp_avg": torch.zeros_like(p, memory_format=torch.preserve_format),
            "exp_avg_sq": torch.zeros_like(p, memory_format=torch.preserve_format),
        }
    return True


def optimizer_step(optimizer: torch.optim.Optimizer) -> None:
    """``optimizer.step()``; for a fused Adam, the fused kernel called directly, bit-equal and cheaper.

    ``Optimizer.step`` spends about as long in Python (hooks, profiler records, per-parameter state checks) as
    the fused kernel takes on a [256, 256] actor-critic, and its first call imports torch's compiler stack
    (:mod:`startup`). For a plain fused Adam (:func:`fused_adam_state`) whose parameters all have a gradient,
    this makes the two calls ``Adam.step`` ends in: the step counters' increment and ``torch._fused_adam_``, after
    starting the state as the first ``Adam.step`` does (:func:`_start_fused_adam_state`). Anything else goes
    through ``optimizer.step()``.  ``tests/test_learner_io.py`` and ``tests/test_startup.py`` hold it bit-equal.
    """
    adam = fused_adam_state(optimizer)
    if adam is None and _start_fused_adam_state(optimizer):
        adam = fused_adam_state(optimizer)
    grads = [] if adam is None else [p.grad for p in adam.params]
    if adam is None or not all(g is not None for g in grads):
        # The class's step: inside direct_optimizer_steps, the instance's own is this function.
        type(optimizer).step(optimizer)
        return
    # Under no_grad already (the C++ steps' callers): not entered twice.
    with torch.no_grad() if torch.is_grad_enabled() else contextlib.nullcontext():
        # Adam's ``_foreach_add_(steps, 1)``: a tensor 1 adds the same integer-valued float to each counter,
        # without converting the Python 1 once per parameter.
        torch._foreach_add_(adam.steps, [densegrad.constant(1.0, adam.steps[0])] * len(adam.steps))
        torch._fused_adam_(
            adam.params,
            cast(list[torch.Tensor], grads),
            adam.exp_avgs,
            adam.exp_avg_sqs,
            [],
            adam.steps,
            amsgrad=False,
            lr=adam.lr,
            beta1=adam.beta1,
            beta2=adam.beta2,
            weight_decay=0.0,
            eps=adam.eps,
            maximize=False,
            grad_scale=None,
            found_inf=None,
        )


@contextlib.contextmanager
def direct_optimizer_steps(optimizer: torch.optim.Optimizer) -> Iterator[None]:
    """While the body runs, ``optimizer.step()`` is :func:`optimizer_step` (the same bits): for SB3's own
    ``train()``, which calls ``self.policy.optimizer.step()``. An attribute of the instance, removed after."""
    optimizer.step = lambda: optimizer_step(optimizer)  # type: ignore[method-assign,assignment]
    try:
        yield
    finally:
        del optimizer.step
