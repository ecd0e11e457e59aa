"""SB3's MLPs as chains of ``nn.Linear`` layers with ReLU or Tanh between them, for the C++ gradient steps and for
acting without module calls.

:func:`dense_chain` reads a chain off SB3's ``create_mlp`` networks on a flat Box observation; the C++ steps
(:mod:`native`) take its parameters and activations, and :func:`output` runs its forward pass with the kernels
``nn.Linear`` and the activations call (``addmm`` against the transposed weight, ``relu_``/``tanh_``), so the same
bits. Anything this module does not recognise (another layer type, a frozen parameter, an image or dict
observation) returns ``None`` from :func:`dense_chain`, and the caller keeps SB3's modules and autograd; so do
modules someone has put a hook on (:func:`observed`).
"""

from __future__ import annotations

import weakref
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple, Protocol, TypeVar, cast

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import FlattenExtractor
from torch.nn.modules import module as nn_module

Activation = str
"""``"relu"`` or ``"tanh"``: the activations SB3's MLPs use (``nn.ReLU`` for DQN, ``nn.Tanh`` for PPO/A2C)."""

_ACTIVATIONS: dict[type[torch.nn.Module], Activation] = {torch.nn.ReLU: "relu", torch.nn.Tanh: "tanh"}


class DenseChain(NamedTuple):
    """``Linear, act, Linear, act, ..., Linear[, act]``: the layers and, after each, its activation (or None)."""

    layers: tuple[torch.nn.Linear, ...]
    activations: tuple[Activation | None, ...]

    def parameters(self) -> list[torch.Tensor]:
        """``W0, b0, W1, b1, ...``: the order ``nn.Sequential.parameters()`` gives."""
        return [p for layer in self.layers for p in (layer.weight, layer.bias)]


def dense_chain(*modules: torch.nn.Module) -> DenseChain | None:
    """The modules, flattened through ``nn.Sequential``, as one :class:`DenseChain`; None if any part is not a
    biased ``nn.Linear`` whose parameters all train, an ``nn.ReLU`` / ``nn.Tanh`` after a layer, or an empty
    ``nn.Sequential``/``nn.Identity`` (SB3's empty MLP)."""
    layers: list[torch.nn.Linear] = []
    activations: list[Activation | None] = []
    stack = list(reversed(modules))
    while stack:
        module = stack.pop()
        kind = type(module)
        if kind is torch.nn.Sequential:
            stack.extend(reversed(list(module.children())))
        elif kind is torch.nn.Identity:
            continue
        elif kind is torch.nn.Linear:
            linear = module
            assert isinstance(linear, torch.nn.Linear)
            if linear.bias is None or not (linear.weight.requires_grad and linear.bias.requires_grad):
                return None
            layers.append(linear)
            activations.append(None)
        elif kind in _ACTIVATIONS and activations and activations[-1] is None:
            activations[-1] = _ACTIVATIONS[kind]
        else:
            return None
    if not layers:
        return None
    return DenseChain(tuple(layers), tuple(activations))


def observed(modules: Sequence[torch.nn.Module]) -> bool:
    """Whether anyone watches these modules' calls: a forward or backward hook on one of them, or a global one.
    The dense path calls no module, so it would skip them: callers then keep the modules and autograd."""
    if (
        nn_module._global_forward_hooks
        or nn_module._global_forward_pre_hooks
        or nn_module._global_backward_hooks
        or nn_module._global_backward_pre_hooks
    ):
        return True
    for m in modules:  # a loop, not any() over a generator: this runs before every update and every act
        if m._forward_hooks or m._forward_pre_hooks or m._backward_hooks or m._backward_pre_hooks:
            return True
    return False


ChainsT = TypeVar("ChainsT", bound="WatchedChains")


class WatchedChains(Protocol):
    """What a learner keeps of its policy's chains: at least every module of the policy, watched for hooks."""

    @property
    def modules(self) -> tuple[torch.nn.Module, ...]: ...


_CHAINS: weakref.WeakKeyDictionary[torch.nn.Module, Any] = weakref.WeakKeyDictionary()


def cached_chains(
    policy: torch.nn.Module, build: Callable[[], ChainsT | None], fresh: Callable[[ChainsT], bool] | None = None
) -> ChainsT | None:
    """A policy's chains, made by ``build`` once per policy (again where ``fresh`` says the cached ones no longer
    describe it; a policy found unfit stays so); None while a hook watches any of its modules (:func:`observed`)."""
    chains = _CHAINS.get(policy, _CHAINS)
    if chains is _CHAINS or (chains is not None and fresh is not None and not fresh(chains)):
        chains = _CHAINS[policy] = build()
    return None if chains is None or observed(chains.modules) else cast(ChainsT, chains)


def flat_features(extractor: torch.nn.Module, observation_space: object) -> bool:
    """Whether SB3's ``extract_features`` is the identity on float32 batches here: a ``FlattenExtractor`` over a
    1-D float32 Box (``preprocess_obs`` of a Box is ``.float()``, a no-op on float32; flattening (B, n) returns it)."""
    return (
        type(extractor) is FlattenExtractor
        and isinstance(observation_space, spaces.Box)
        and len(observation_space.shape) == 1
        and observation_space.dtype == np.float32
    )


def _layer(layer: torch.nn.Linear, act: Activation | None, h: torch.Tensor) -> torch.Tensor:
    h = torch.addmm(layer.bias, h, layer.weight.t())
    # In place on the product, which nothing else holds: the same kernel as nn.ReLU's / nn.Tanh's, elementwise,
    # so the same values, without allocating a second output.
    if act == "relu":
        return torch.relu_(h)
    if act == "tanh":
        return torch.tanh_(h)
    return h


def output(chain: DenseChain, x: torch.Tensor) -> torch.Tensor:
    """The chain's output on ``x`` (no saved inputs), under ``torch.no_grad()``."""
    h = x
    for layer, act in zip(chain.layers, chain.activations, strict=True):
        h = _layer(layer, act, h)
    return h


MAX_STACKED = 16
"""The most blocks of rows that one forward pass takes at once where :func:`rows_independent` allows it."""

_INDEPENDENT: dict[tuple[Any, ...], bool] = {}


def rows_independent(chain: DenseChain, rows: int) -> bool:
    """Whether every layer of ``chain`` gives a block of ``rows`` rows the same bits alone as with up to
    :data:`MAX_STACKED` - 1 such blocks stacked around it: whether forward passes over several minibatches at once
    (a DQN target over a run of steps, the online net over observations and next observations) give each
    minibatch what its own pass would.

    A row of ``addmm`` need not come out the same whatever rows stand beside it: the BLAS picks its kernel and
    blocking by the number of rows. With one thread and MKL on an AVX-512 CPU, for instance, [256, 256] layers
    keep their bits for minibatches of 64 rows and change them in the last bits for 10 rows or fewer. So this
    is measured, once per layer shapes, dtype, ``rows`` and thread count, on random operands from a private
    generator (the global ones are not touched), with the call :func:`forward` makes (``addmm`` against the
    transposed weight); where it fails, callers pass one minibatch at a time, as the autograd step does.
    """
    first = chain.layers[0].weight
    shapes = tuple((layer.in_features, layer.out_features) for layer in chain.layers)
    return measured_once(
        _INDEPENDENT,
        (shapes, first.dtype, first.device, rows),
        first.device,
        lambda gen: _probe_rows(shapes, first.dtype, first.device, rows, gen),
    )


def measured_once(
    cache: dict[tuple[Any, ...], bool],
    key: tuple[Any, ...],
    device: torch.device,
    check: Callable[[torch.Generator], bool],
) -> bool:
    """``check``'s answer for ``key`` and torch's thread count (appended to the key in ``cache``), computed the
    first time only: whether a kernel gives the bits an exact shortcut relies on, measured on random operands that
    ``check`` draws from the private generator it is given (torch's and numpy's global ones are not touched),
    under ``torch.no_grad()``."""
    full = (*key, torch.get_num_threads())
    known = cache.get(full)
    if known is None:
        with torch.no_grad():
            known = cache[full] = check(torch.Generator(device=device).manual_seed(0))
    return known


def _probe_rows(
    shapes: tuple[tuple[int, int], ...], dtype: torch.dtype, device: torch.device, rows: int, gen: torch.Generator
) -> bool:
    for n_in, n_out in set(shapes):
        weight = torch.randn(n_out, n_in, generator=gen, dtype=dtype, device=device)
        bias = torch.randn(n_out, generator=gen, dtype=dtype, device=device)
        x = torch.randn(MAX_STACKED * rows, n_in, generator=gen, dtype=dtype, device=device)
        alone = [torch.addmm(bias, x[j * rows : (j + 1) * rows], weight.t()) for j in range(MAX_STACKED)]
        for blocks in range(2, MAX_STACKED + 1):
            stacked = torch.addmm(bias, x[: blocks * rows], weight.t())
            if not all(same_bits(stacked[j * rows : (j + 1) * rows], alone[j]) for j in range(blocks)):
                return False
    return True


def same_bits(a: torch.Tensor, b: torch.Tensor) -> bool:
    """Bit for bit (``torch.equal`` would take ``-0.0`` for ``0.0``); both contiguous."""
    return torch.equal(a.view(torch.uint8), b.view(torch.uint8))


MEAN = 1
"""torch's reduction enum for ``reduction="mean"`` (``torch.nn._reduction.get_enum("mean")``): what
``F.mse_loss``/``F.smooth_l1_loss`` pass to the ``torch._C._nn`` kernels (whose stubs say ``str``)."""

NONE = 0
"""torch's reduction enum for ``reduction="none"``: the elementwise losses."""

_CONSTANTS: dict[tuple[float, torch.dtype, torch.device], torch.Tensor] = {}


def constant(value: float, like: torch.Tensor) -> torch.Tensor:
    """A 0-d tensor of ``value`` in ``like``'s dtype and device, made once (read, never written): the ``1`` that
    ``loss.backward()`` starts from, the ``0`` of ``where(..., grad, 0)`` in torch's backward formulas."""
    key = (value, like.dtype, like.device)
    tensor = _CONSTANTS.get(key)
    if tensor is None:
        tensor = _CONSTANTS[key] = torch.full((), value, dtype=like.dtype, device=like.device)
    return tensor
