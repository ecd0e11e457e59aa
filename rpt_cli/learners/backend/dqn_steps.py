"""The DQN family's update by the C++ steps (:mod:`native`): the online and target Q-networks read as dense chains,
the replay rows drawn and the whole update's gradient steps and target blends in two calls. :func:`update` hands
the call out where it applies; :func:`proof.choose` decides whether it runs.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NamedTuple, cast

import numpy as np
import numpy.typing as npt
import torch
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.dqn.policies import DQNPolicy

from rpt_cli.learners.backend import densegrad, native
from rpt_cli.learners.backend.adam import fused_adam_state, plain_fused_group
from rpt_cli.learners.hparams import LossName

if TYPE_CHECKING:
    from rpt_cli.learners.dqn import DQNLearner, StepProbe


class _QChains(NamedTuple):
    q_net: torch.nn.Module
    q_net_target: torch.nn.Module
    online: densegrad.DenseChain
    target: densegrad.DenseChain
    params: list[torch.Tensor]
    modules: tuple[torch.nn.Module, ...]
    """All of the policy's modules, watched for hooks (``densegrad.observed``)."""
    codes: list[int]
    """The online chain's activations as the C++ steps' codes (:mod:`native`)."""
    target_codes: list[int]
    """The target chain's."""
    target_params: list[torch.Tensor]
    """The target chain's parameters (``DenseChain.parameters``), listed once."""
    paired: bool
    """Whether the online and target parameters pair up in shape and dtype, so that a target blend is two foreach
    calls (``DQNLearner._blend_target``; dense chains have no running statistics to copy)."""


class _NativePlan(NamedTuple):
    """What the C++ update takes that stays the same from one update to the next (:func:`native_plan`):
    read once, and used while the objects it was read from are the ones the learner holds."""

    chains: _QChains
    group: dict[str, Any]
    """The fused Adam's param group (its learning rate and betas are read from it at every update)."""
    state: object
    """The optimiser's state mapping the Adam lists were read from (``load_state_dict`` puts a new one)."""
    exp_avgs: list[torch.Tensor]
    exp_avg_sqs: list[torch.Tensor]
    steps: list[torch.Tensor]
    buffer: ReplayBuffer
    arrays: tuple[npt.NDArray[Any], ...]
    """The buffer's arrays (:func:`replay_arrays`) that ``tensors`` view."""
    tensors: list[torch.Tensor]
    threads: int
    """torch's thread count, which the two measured answers below hold for."""
    independent: bool
    stacked: int
    row_means: bool
    one: torch.Tensor


def _q_chains(policy: DQNPolicy) -> _QChains | None:
    """The online and target Q-networks as dense chains (:mod:`densegrad`), or None where autograd must run:
    another network shape, a features extractor that is not the identity, an optimiser over other parameters."""
    q_net, q_net_target = policy.q_net, policy.q_net_target
    return densegrad.cached_chains(
        policy, lambda: _build_q_chains(policy), lambda c: c.q_net is q_net and c.q_net_target is q_net_target
    )


def _build_q_chains(policy: DQNPolicy) -> _QChains | None:
    q_net, q_net_target = policy.q_net, policy.q_net_target
    extractors = (q_net.features_extractor, q_net_target.features_extractor)
    if not all(densegrad.flat_features(e, policy.observation_space) for e in extractors):
        return None
    online, target = densegrad.dense_chain(q_net.q_net), densegrad.dense_chain(q_net_target.q_net)
    groups = policy.optimizer.param_groups
    if online is None or target is None or len(groups) != 1:
        return None
    if [id(p) for p in groups[0]["params"]] != [id(p) for p in online.parameters()]:
        return None
    return _QChains(
        q_net,
        q_net_target,
        online,
        target,
        list(groups[0]["params"]),
        tuple(policy.modules()),
        native.activation_codes(online.activations),
        native.activation_codes(target.activations),
        target.parameters(),
        len(online.layers) == len(target.layers)
        and all(
            p.shape == q.shape and p.dtype == q.dtype
            for p, q in zip(online.parameters(), target.parameters(), strict=True)
        ),
    )


def _loss_kernel(loss: LossName, current: torch.Tensor, target: torch.Tensor, reduction: int) -> torch.Tensor:
    """``F.smooth_l1_loss`` / ``F.mse_loss`` (``reduction``: torch's enum) by their kernels, without the Python
    checks (same shapes here)."""
    if loss == "huber":
        return torch._C._nn.smooth_l1_loss(current, target, reduction, 1.0)  # type: ignore[arg-type]
    return torch._C._nn.mse_loss(current, target, reduction)  # type: ignore[arg-type]


MAX_LOSS_BLOCKS = 64
"""The most minibatches whose loss values the C++ update takes in one pass."""


_LOSS_MEANS: dict[tuple[Any, ...], bool] = {}


def _row_means_exact(loss: LossName, rows: int, dtype: torch.dtype, device: torch.device) -> bool:
    """Whether the loss kernel's elementwise values averaged per block of ``rows`` (``.view(-1, rows).mean(1)``,
    for 1 to :data:`MAX_LOSS_BLOCKS` blocks) give each block the bits of the kernel's own mean over that block.
    The reductions' order depends on the sizes, not on the values, so this is measured once per loss, ``rows``,
    dtype, device and thread count (:func:`densegrad.measured_once`)."""

    def check(gen: torch.Generator) -> bool:
        shape = (MAX_LOSS_BLOCKS, rows, 1)
        current = torch.randn(shape, generator=gen, dtype=dtype, device=device) * 4
        target = torch.randn(shape, generator=gen, dtype=dtype, device=device)
        pairs = zip(current, target, strict=True)
        alone = torch.stack([_loss_kernel(loss, c, t, densegrad.MEAN) for c, t in pairs])
        elementwise = _loss_kernel(loss, current.view(-1, 1), target.view(-1, 1), densegrad.NONE)
        return all(
            densegrad.same_bits(elementwise[: blocks * rows].view(blocks, rows).mean(1), alone[:blocks])
            for blocks in range(1, MAX_LOSS_BLOCKS + 1)
        )

    return densegrad.measured_once(_LOSS_MEANS, (loss, rows, dtype, device), device, check)


def _stacking(chains: _QChains, size: int) -> tuple[bool, int]:
    """Whether both chains' rows are independent at minibatches of ``size`` rows (:func:`densegrad.rows_independent`,
    measured once and cached there), and so how many minibatches one target pass takes."""
    independent = densegrad.rows_independent(chains.target, size) and densegrad.rows_independent(chains.online, size)
    return independent, densegrad.MAX_STACKED if independent else 1


def replay_arrays(buffer: ReplayBuffer) -> tuple[npt.NDArray[Any], ...]:
    """The buffer's arrays in the order the C++ ``replay_rows`` takes them: observations, actions, next
    observations, dones, timeouts, rewards."""
    return (buffer.observations, buffer.actions, buffer.next_observations, buffer.dones, buffer.timeouts,
            buffer.rewards)  # fmt: skip


def replay_tensors(buffer: ReplayBuffer) -> list[torch.Tensor]:
    """:func:`replay_arrays` as tensors sharing their memory (``torch.from_numpy``)."""
    return [torch.from_numpy(array) for array in replay_arrays(buffer)]


def native_plan(learner: DQNLearner, chains: _QChains, buffer: ReplayBuffer) -> _NativePlan | None:
    """The update's unchanging arguments (:class:`_NativePlan`), read again where the chains, the optimiser's
    param group or state, the buffer or its arrays, or torch's thread count are not those it was read from;
    None where the optimiser is not a plain fused Adam with a state (checked at every update: a hook may have
    come since)."""
    optimizer = learner._policy.optimizer
    group = plain_fused_group(optimizer)
    if group is None:
        return None
    plan = learner._native_plan
    threads = torch.get_num_threads()
    if (
        plan is not None
        and plan.chains is chains
        and plan.group is group
        and plan.state is optimizer.state
        and plan.buffer is buffer
        and plan.threads == threads
        and all(a is b for a, b in zip(plan.arrays, replay_arrays(buffer), strict=True))
    ):
        return plan
    adam = fused_adam_state(optimizer)
    if adam is None:
        return None
    size = learner._config.batch_size
    independent, stacked = _stacking(chains, size)
    tensors = replay_tensors(buffer)
    dones = tensors[3]  # replay_rows' done flags and TD coefficients have its dtype and device (float32, CPU)
    plan = learner._native_plan = _NativePlan(
        chains, group, optimizer.state, adam.exp_avgs, adam.exp_avg_sqs, adam.steps, buffer,
        replay_arrays(buffer), tensors, threads, independent, stacked,
        _row_means_exact(learner._config.loss, size, dones.dtype, dones.device), densegrad.constant(1.0, dones),
    )  # fmt: skip
    return plan


def update(
    learner: DQNLearner,
    chains: _QChains,
    n_steps: int,
    segments: list[tuple[bool, int]],
    probes: list[StepProbe] | None,
) -> Callable[[], list[float]] | None:
    """``DQNLearner._stepwise_update``'s values in two calls into the C++ steps, as a call to make: the replay rows
    with their TD coefficients (``replay_rows``: ``sample_block``'s rows, drawn from the same numpy state, and
    ``(1 - done) * gamma``), then the whole update (``dqn_update``: ``dqn_target`` or ``double_dqn_target`` and
    ``q_loss`` in C++, the target net's passes over up to ``densegrad.MAX_STACKED`` minibatches at once where the
    layers' rows are independent). None, with nothing drawn, where they do not apply: no C++ steps, target and
    online parameters that do not pair up (a blend is then not two foreach calls), an Adam that is not a plain fused
    one with its state, a replay layout ``sample_block`` leaves to SB3, or no step due. The arguments that do not
    change between updates come from :func:`native_plan`, read once."""
    from rpt_cli.learners.dqn import flat_replay

    ext = native.module()
    buffer = learner._buffer
    if ext is None or n_steps == 0 or not chains.paired or not flat_replay(buffer):
        return None
    plan = native_plan(learner, chains, buffer)
    if plan is None:
        return None
    return lambda: _steps(learner, ext, chains, plan, n_steps, segments, probes)


def _steps(
    learner: DQNLearner,
    ext: Any,
    chains: _QChains,
    plan: _NativePlan,
    n_steps: int,
    segments: list[tuple[bool, int]],
    probes: list[StepProbe] | None,
) -> list[float]:
    """The C++ update that :func:`update` hands out."""
    from rpt_cli.learners.dqn import StepProbe

    buffer = learner._buffer
    cfg = learner._config
    size = cfg.batch_size
    upper = buffer.buffer_size if buffer.full else buffer.pos
    rows = learner._rng.own_numpy().randint(0, upper, size=n_steps * size)
    observations, actions, next_observations, _, rewards, coef = ext.replay_rows(
        *plan.tensors, torch.from_numpy(rows.astype(np.int64, copy=False)), cfg.gamma
    )
    group = plan.group
    beta1, beta2 = group["betas"]
    blend_first = [blend for blend, _ in segments]
    stepped, fitted, norms, values = ext.dqn_update(
        chains.params, chains.codes, chains.target_params, chains.target_codes, observations, actions,
        next_observations, rewards, coef, blend_first, [length for _, length in segments], size, plan.stacked,
        cfg.double, plan.independent, cfg.loss == "huber", cfg.max_grad_norm, probes is not None, 1 - cfg.tau,
        cfg.tau, plan.row_means, MAX_LOSS_BLOCKS, plan.exp_avgs, plan.exp_avg_sqs, plan.steps, plan.one,
        group["lr"], beta1, beta2, group["eps"],
    )  # fmt: skip
    learner._n_target_updates += sum(blend_first)
    if probes is not None:
        probes.extend(map(StepProbe, stepped, fitted, norms))
    return cast(list[float], values.tolist())
