"""Hyperparameters of rpt's learners and the ``make_learner`` factory.

Defaults are the paper's appendix values.  Where the paper's table is silent a comment on the field says
what fills the gap:

* DQN/DDQN gaps use skrl's DQN defaults (``DQN_DEFAULT_CONFIG`` in skrl's ``skrl/agents/torch/dqn/dqn.py``;
  the DDQN agent shares them): batch size 64, final epsilon 0.05, epsilon decayed *exponentially*
  ``final + (initial - final) * exp(-t / timesteps)``, update interval 1, gradient steps 1, target update
  interval 10 with polyak 0.005 (soft update), MSE loss, no gradient clipping.
* PPO/A2C gaps use SB3's own defaults for that algorithm (the wrapped implementation), e.g. ``vf_coef``,
  ``normalize_advantage``.  A2C follows the paper's framework instead (skrl's A2C: Adam, advantages
  standardised over the rollout); SB3's RMSprop A2C stays available with ``use_rms_prop=True``.
* Every Adam uses torch's fused CPU kernel (``adam_impl``, rpt's choice for speed): the same update rule as
  torch's default for-loop kernel, rounded differently in the last bits.

Paper values: PPO rollout 512, minibatch 64, 3 epochs, clip 0.2, GAE λ 0.95, max grad norm 0.4,
entropy 0.015, lr 1e-4, γ 0.99, separate [256, 256] policy and value MLPs; A2C rollout 512 and
minibatch 64; DQN lr 5e-5, γ 0.99, MLP [256, 256], replay 10,000, random actions for the first 1,024
own steps, ε from 0.7 decaying over 600,000 own steps, learning from own step 16,000; observations
standardised with a running standard scaler.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass
from typing import Any, Literal

import torch
from gymnasium import spaces

from rpt_cli.errors import RptError, did_you_mean
from rpt_cli.learners.base import ALGO_NAMES, Learner, learner_type
from rpt_cli.rules import FieldError as FieldError  # refused configs raise it; callers catch it from here
from rpt_cli.rules import NotAbove, NotBoth, Rule, Rules, check

EpsilonSchedule = Literal["exponential", "linear"]
LossName = Literal["mse", "huber"]
ExplorationMode = Literal["rpt", "sb3"]
AdamImpl = Literal["fused", "foreach", "for-loop"]

#: AdamImpl's choices.
ADAM_IMPLS: tuple[str, ...] = typing.get_args(AdamImpl)


def adam_kwargs(impl: str) -> dict[str, bool]:
    """``torch.optim.Adam`` keyword arguments selecting ``impl`` (none for torch's default for-loop)."""
    if impl == "fused":
        return {"fused": True}
    if impl == "foreach":
        return {"foreach": True}
    return {}


# The learner configs' rules beyond their annotations (rpt_cli/rules.py checks them; flags and Literal choices need
# none). Bounds are written as the messages say them: 0.0, 1.0, inf.
_ABOVE_ZERO = Rule(low=0.0, low_open=True, high_open=True)
_ZERO_OR_MORE = Rule(low=0.0, high_open=True)
_ZERO_TO_ONE = Rule(low=0.0, high=1.0)
_ABOVE_ZERO_TO_ONE = Rule(low=0.0, high=1.0, low_open=True)
_LAYER_WIDTHS = Rule(low=1, says="a tuple of layer widths, e.g. (256, 256)", each="layer width")

#: The rules PPOConfig and A2CConfig share.
_ON_POLICY: dict[str, Rule] = {
    "learning_rate": _ABOVE_ZERO,
    "gamma": _ABOVE_ZERO_TO_ONE,
    "gae_lambda": _ZERO_TO_ONE,
    "ent_coef": _ZERO_OR_MORE,
    "vf_coef": _ZERO_OR_MORE,
    "max_grad_norm": _ABOVE_ZERO,
    "net_arch": _LAYER_WIDTHS,
}
#: PPOConfig's: a standard deviation needs two samples, so advantages standardised per minibatch need minibatches
#: of two.
PPO_RULES = Rules(
    {
        **_ON_POLICY,
        "n_steps": Rule(low=2),
        "batch_size": Rule(low=1, low_while=("normalize_advantage", 2)),
        "n_epochs": Rule(low=1),
        "clip_range": _ABOVE_ZERO,
    },
    (
        NotAbove(
            "batch_size",
            "n_steps",
            "a minibatch cannot exceed the rollout (n_steps={n_steps}); use batch_size <= n_steps",
        ),
    ),
)
#: A2CConfig's: advantages standardised over the rollout need two samples, and a rollout holds at least n_steps
#: transitions.
A2C_RULES = Rules(
    {
        **_ON_POLICY,
        "n_steps": Rule(low=1, low_while=("normalize_advantage_over_rollout", 2)),
        "minibatch_size": Rule(low=1),
        "rms_prop_eps": _ABOVE_ZERO,
    },
    (
        NotAbove(
            "minibatch_size",
            "n_steps",
            "a minibatch cannot exceed the rollout (n_steps={n_steps}); use minibatch_size <= n_steps or None for one "
            "full-batch step",
        ),
        NotBoth(
            "normalize_advantage",
            "normalize_advantage_over_rollout",
            "pick one normalisation: normalize_advantage_over_rollout=True (the paper's framework) already "
            "standardises the advantages; set normalize_advantage=False, or normalize_advantage_over_rollout=False "
            "for SB3's per-step normalisation",
        ),
    ),
)
#: DQNConfig's.
DQN_RULES = Rules(
    {
        "learning_rate": _ABOVE_ZERO,
        "gamma": _ABOVE_ZERO_TO_ONE,
        "net_arch": _LAYER_WIDTHS,
        "buffer_size": Rule(low=1),
        "random_steps": Rule(low=0),
        "learning_starts": Rule(low=0),
        "epsilon_initial": _ZERO_TO_ONE,
        "epsilon_timesteps": Rule(low=1),
        "epsilon_final": _ZERO_TO_ONE,
        "batch_size": Rule(low=1),
        "update_interval": Rule(low=1),
        "gradient_steps": Rule(low=1),
        "target_update_interval": Rule(low=1),
        "tau": _ABOVE_ZERO_TO_ONE,
        "max_grad_norm": _ABOVE_ZERO,
    },
    (
        NotAbove("epsilon_final", "epsilon_initial", "must not exceed epsilon_initial={epsilon_initial}"),
        NotAbove(
            "batch_size", "buffer_size", "a minibatch cannot exceed the replay capacity (buffer_size={buffer_size})"
        ),
    ),
)


@dataclass(frozen=True)
class PPOConfig:
    """PPO member (clip objective), trained by SB3's ``PPO.train()`` on rotation-correct GAE data."""

    n_steps: int = 512
    """Rollout size: update once this many own transitions are held, summed over all streams (paper)."""
    batch_size: int = 64
    """Minibatch size of each gradient step (paper)."""
    n_epochs: int = 3
    """Passes over the rollout per update (paper)."""
    learning_rate: float = 1e-4
    """Adam learning rate, constant (paper)."""
    gamma: float = 0.99
    """Discount factor (paper)."""
    gae_lambda: float = 0.95
    """GAE λ (paper)."""
    clip_range: float = 0.2
    """PPO ratio clip ε (paper)."""
    fast_update: bool = True  # ours (ppo.py), the same bits; False runs SB3's own PPO.train(), the reference
    """Run the PPO update with rpt's own minibatch loop over SB3's policy and optimiser (Discrete actions;
    bit-equal to ``PPO.train()``, tested); False calls ``PPO.train()`` itself."""
    ent_coef: float = 0.015
    """Entropy bonus coefficient (paper)."""
    vf_coef: float = 0.5  # paper silent: SB3's PPO default
    """Value-loss coefficient."""
    max_grad_norm: float = 0.4
    """Global gradient-norm clip (paper)."""
    normalize_advantage: bool = True  # paper silent: SB3's PPO default
    """Standardise advantages per minibatch."""
    net_arch: tuple[int, ...] = (256, 256)
    """Hidden widths of the policy MLP and, separately, of the value MLP (paper)."""
    normalize_obs: bool = True  # paper: skrl's RunningStandardScaler as state preprocessor
    """Standardise observations with a running mean/variance before the nets."""
    adam_impl: AdamImpl = "fused"  # ours: torch's default update at under half its cost
    """Adam kernel: 'fused' (one kernel over all parameters), 'foreach' (batched per-op kernels) or
    'for-loop' (one op per parameter tensor: torch's CPU default, what a plain SB3 model gets).  Same update
    rule; the rounding differs in the last bits, so runs with different kernels drift apart slowly."""

    def __post_init__(self) -> None:
        check(self, PPO_RULES)


@dataclass(frozen=True)
class A2CConfig:
    """A2C member as in the paper's framework (skrl's A2C): Adam, advantages standardised over the rollout.

    skrl's A2C computes GAE over the rollout, takes the returns from the raw advantages and then
    standardises the advantages once over the whole rollout, ``(A - mean(A)) / (std(A) + 1e-8)`` with
    torch's (unbiased, n-1) std, before splitting it into minibatches; its optimiser is Adam.  Each
    gradient step is SB3's ``A2C.train()`` (see ``OnPolicyLearner``).  ``use_rms_prop=True,
    normalize_advantage_over_rollout=False`` is SB3's own A2C (RMSprop, raw advantages).
    """

    n_steps: int = 512
    """Rollout size: update once this many own transitions are held, summed over all streams (paper)."""
    minibatch_size: int | None = 64
    """Paper: 64 — one shuffled pass over the rollout, one A2C gradient step per 64 samples.
    None: SB3's single full-batch step per rollout."""
    learning_rate: float = 1e-4  # paper: A2C column
    """Optimiser learning rate, constant."""
    gamma: float = 0.99  # paper's discount for all members
    """Discount factor."""
    gae_lambda: float = 0.95  # paper: A2C column
    """GAE λ."""
    ent_coef: float = 0.015  # paper: A2C column (initial entropy coefficient; kept constant)
    """Entropy bonus coefficient."""
    vf_coef: float = 0.5  # paper silent: SB3's A2C default
    """Value-loss coefficient."""
    max_grad_norm: float = 0.4  # paper: A2C column
    """Global gradient-norm clip."""
    use_rms_prop: bool = False  # paper's framework: skrl's A2C optimises with Adam
    """RMSprop (True, SB3's A2C default) or Adam (False).  Adam is the SB3 policy's default Adam, the same
    as rpt's PPO: ``torch.optim.Adam`` with ε = 1e-5 (skrl's Adam keeps torch's ε = 1e-8)."""
    rms_prop_eps: float = 1e-5  # SB3's A2C default
    """RMSprop ε (only with ``use_rms_prop``)."""
    normalize_advantage_over_rollout: bool = True  # paper's framework: skrl's A2C
    """Standardise the advantages once over the whole rollout (skrl's A2C), before it is split into
    minibatches: ``(A - mean) / (std + 1e-8)``, torch's unbiased std, float32; the returns (value targets)
    stay ``A + V`` of the raw advantages."""
    normalize_advantage: bool = False  # SB3's A2C default
    """Standardise advantages per gradient step (SB3's A2C option): per minibatch when ``minibatch_size`` is
    set, which is not the paper's framework.  Exclusive with ``normalize_advantage_over_rollout``."""
    net_arch: tuple[int, ...] = (256, 256)  # paper: MLP [256, 256]
    """Hidden widths of the policy MLP and, separately, of the value MLP."""
    normalize_obs: bool = True  # paper: skrl's RunningStandardScaler as state preprocessor
    """Standardise observations with a running mean/variance before the nets."""
    adam_impl: AdamImpl = "fused"  # ours: torch's default update at under half its cost
    """Adam kernel (with ``use_rms_prop=False``): 'fused' (one kernel over all parameters), 'foreach'
    (batched per-op kernels) or 'for-loop' (one op per parameter tensor: torch's CPU default, what a plain SB3
    model gets).  Same update rule; the rounding differs in the last bits, so runs drift apart slowly."""

    def __post_init__(self) -> None:
        check(self, A2C_RULES)


@dataclass(frozen=True)
class DQNConfig:
    """DQN member; ``double=True`` is DDQN.  All counts are in the learner's own transitions.

    With ``n`` = own transitions recorded so far: the action for the next transition is uniformly random
    while ``n < random_steps``, ε-greedy with ε(n) afterwards; after recording, an update round
    (``gradient_steps`` steps) runs whenever ``n > learning_starts`` and ``n % update_interval == 0``, and
    the target net is blended in (``tau``) whenever ``n > learning_starts`` and
    ``n % target_update_interval == 0`` (before that step's gradient steps).  Those are SB3's phase
    conventions; skrl tests the same intervals on a 0-based step, so with ``update_interval=1`` the update
    times coincide and target updates fall one own step later than in skrl.
    """

    learning_rate: float = 5e-5
    """Adam learning rate, constant (paper)."""
    gamma: float = 0.99
    """Discount factor (paper)."""
    net_arch: tuple[int, ...] = (256, 256)
    """Hidden widths of the Q-network MLP (paper)."""
    buffer_size: int = 10_000
    """Replay capacity in transitions (paper)."""
    random_steps: int = 1_024
    """Own steps acted uniformly at random before ε-greedy starts (paper)."""
    learning_starts: int = 16_000
    """No update or target blend until more than this many own transitions are recorded (paper)."""
    epsilon_initial: float = 0.7
    """ε at own step 0 (paper)."""
    epsilon_timesteps: int = 600_000
    """Decay time of ε in own steps: the time constant of the exponential schedule (paper)."""
    epsilon_final: float = 0.05  # paper silent: skrl default
    """Value ε decays towards."""
    epsilon_schedule: EpsilonSchedule = "exponential"  # paper silent: skrl's schedule shape
    """'exponential': final + (initial-final)*exp(-n/timesteps); 'linear': reaches final at timesteps."""
    batch_size: int = 64  # paper silent: skrl default
    """Replay minibatch size."""
    update_interval: int = 1  # paper silent: skrl default
    """Own transitions between update rounds (SB3's train_freq)."""
    gradient_steps: int = 1  # paper silent: skrl default
    """Gradient steps per update round, each on a fresh minibatch."""
    target_update_interval: int = 10  # paper silent: skrl default
    """Own transitions between target-network blends."""
    tau: float = 0.005  # paper silent: skrl's polyak default (soft update)
    """Target blend factor: target <- tau * online + (1 - tau) * target; 1.0 is a hard copy."""
    loss: LossName = "mse"  # paper silent: skrl's loss
    """TD loss: 'mse' or 'huber' (SB3's smooth L1)."""
    max_grad_norm: float | None = None  # paper silent: skrl's DQN does not clip
    """Global gradient-norm clip, or None for none."""
    double: bool = False
    """Double DQN target: next action chosen by the online net, scored by the target net."""
    exploration_mode: ExplorationMode = "rpt"  # our choice
    """'rpt': per-row ε draws and random actions from the learner's own numpy Generator.  'sb3': SB3-
    compatible draws — one np.random.rand() per act() call from the learner's numpy-global state deciding
    for all rows, random actions from action_space.sample() of a copy seeded with the learner seed.  Only
    for reproducing SB3's own DQN.learn() (equivalence tests)."""
    normalize_obs: bool = True  # paper: skrl's RunningStandardScaler as state preprocessor
    """Standardise observations with a running mean/variance before the net."""
    adam_impl: AdamImpl = "fused"  # ours: torch's default update at under half its cost
    """Adam kernel: 'fused' (one kernel over all parameters), 'foreach' (batched per-op kernels) or
    'for-loop' (one op per parameter tensor: torch's CPU default, what a plain SB3 model gets).  Same update
    rule; the rounding differs in the last bits, so runs with different kernels drift apart slowly."""

    def __post_init__(self) -> None:
        check(self, DQN_RULES)


def default_config(algo: str) -> PPOConfig | A2CConfig | DQNConfig:
    """The paper's configuration for ``algo`` (``"ddqn"`` is ``DQNConfig(double=True)``)."""
    key = _canonical_algo(algo)
    if key == "ppo":
        return PPOConfig()
    if key == "a2c":
        return A2CConfig()
    return DQNConfig(double=key == "ddqn")


def config_from_dict(config_type: type, data: dict[str, Any]) -> Any:
    """Rebuild a config dataclass from its JSON form (lists back to tuples); unknown keys are refused."""
    names = {f.name for f in dataclasses.fields(config_type)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise RptError(f"{config_type.__name__} has no field(s) {', '.join(unknown)}; the file is from another rpt")
    values = {key: tuple(value) if isinstance(value, list) else value for key, value in data.items()}
    return config_type(**values)


def _canonical_algo(algo: str) -> str:
    key = str(algo).strip().lower()
    if key not in ALGO_NAMES:
        hint = did_you_mean(key, ALGO_NAMES, cutoff=0.4)
        raise RptError(f"unknown learner algorithm {algo!r}; {hint}known: {', '.join(ALGO_NAMES)}")
    return key


_CONFIG_FOR_ALGO: dict[str, type] = {"ppo": PPOConfig, "a2c": A2CConfig, "dqn": DQNConfig, "ddqn": DQNConfig}


def make_learner(
    algo: str,
    observation_space: spaces.Space[Any],
    action_space: spaces.Space[Any],
    *,
    seed: int,
    device: str | torch.device = "cpu",
    config: PPOConfig | A2CConfig | DQNConfig | None = None,
    slot: str = "",
) -> Learner:
    """Build a learner for ``algo`` ("ppo", "a2c", "dqn", "ddqn") with the paper's defaults or ``config``.

    ``slot`` names the agent slot in error messages (e.g. a DQN member on a Box action slot).
    """
    key = _canonical_algo(algo)
    cfg = default_config(key) if config is None else config
    expected = _CONFIG_FOR_ALGO[key]
    if not isinstance(cfg, expected):
        raise RptError(f"algo {key!r} takes a {expected.__name__}; got {type(cfg).__name__}")
    if isinstance(cfg, DQNConfig) and cfg.double != (key == "ddqn"):
        fix = "use algo 'ddqn'" if cfg.double else "use algo 'dqn' or DQNConfig(double=True)"
        raise RptError(f"algo {key!r} was given DQNConfig(double={cfg.double}); {fix}")
    return learner_type(key)(observation_space, action_space, seed=seed, device=device, config=cfg, slot=slot)
