"""rpt's learners: SB3's PPO, A2C and DQN/DDQN driven by a rotating, multi-stream rollout loop.

One file per algorithm, each with its whole update next to its loss: :mod:`ppo`, :mod:`a2c` and :mod:`dqn` (double
DQN a flag of it); :mod:`onpolicy` holds what PPO and A2C share (the rollouts and GAE), :mod:`base` the SB3 boundary
(the ``Learner`` interface, generators, save and load), :mod:`hparams` the configs and ``make_learner``. The speed
backend (``backend/``: the C++ steps and their proof) is needed by none of them to be read.

``make_learner(algo, observation_space, action_space, seed=...)`` builds a member with the paper's
hyperparameters (``hparams``); ``Learner.load(path)`` restores one saved with ``learner.save(path)``.
"""

from rpt_cli.learners import a2c, dqn, ppo
from rpt_cli.learners.a2c import A2CLearner
from rpt_cli.learners.backend import proof
from rpt_cli.learners.base import (
    ALGO_NAMES,
    SB3_PRIVATE_FIELDS,
    ActionRows,
    AlgoName,
    GlobalRngStream,
    Learner,
    LearnerState,
    ObsRows,
    Sb3PrivateField,
    StreamIds,
    UpdateStats,
)
from rpt_cli.learners.dqn import DoubleDQN, DQNLearner, dqn_gradient_step, epsilon_at
from rpt_cli.learners.hparams import A2CConfig, DQNConfig, PPOConfig, default_config, make_learner
from rpt_cli.learners.normalizer import RunningStandardScaler, ScalerState
from rpt_cli.learners.onpolicy import GaeResult, OnPolicyLearner, compute_rotation_gae, stream_successors
from rpt_cli.learners.ppo import PPOLearner

# The learners' code as imported: what a replacement at run time is told apart from (worker processes see only this).
proof.record_imports()

__all__ = [
    "ALGO_NAMES",
    "SB3_PRIVATE_FIELDS",
    "A2CConfig",
    "A2CLearner",
    "ActionRows",
    "AlgoName",
    "DQNConfig",
    "DQNLearner",
    "DoubleDQN",
    "GaeResult",
    "GlobalRngStream",
    "Learner",
    "LearnerState",
    "ObsRows",
    "OnPolicyLearner",
    "PPOConfig",
    "PPOLearner",
    "RunningStandardScaler",
    "Sb3PrivateField",
    "ScalerState",
    "StreamIds",
    "UpdateStats",
    "a2c",
    "compute_rotation_gae",
    "default_config",
    "dqn",
    "dqn_gradient_step",
    "epsilon_at",
    "make_learner",
    "ppo",
    "stream_successors",
]
