"""rpt's learners: SB3's PPO, A2C and DQN/DDQN driven by a rotating, multi-stream rollout loop.

``make_learner(algo, observation_space, action_space, seed=...)`` builds a member with the paper's
hyperparameters (``hparams``); ``Learner.load(path)`` restores one saved with ``learner.save(path)``.
"""

from rpt_cli.learners import losses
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
from rpt_cli.learners.hparams import A2CConfig, DQNConfig, PPOConfig, default_config, make_learner
from rpt_cli.learners.normalizer import RunningStandardScaler, ScalerState
from rpt_cli.learners.offpolicy import DoubleDQN, OffPolicyLearner, dqn_gradient_step, epsilon_at
from rpt_cli.learners.onpolicy import GaeResult, OnPolicyLearner, compute_rotation_gae, stream_successors

# The learners' code as imported: what a replacement at run time is told apart from (worker processes see only this).
proof.record_imports()

__all__ = [
    "ALGO_NAMES",
    "SB3_PRIVATE_FIELDS",
    "A2CConfig",
    "ActionRows",
    "AlgoName",
    "DQNConfig",
    "DoubleDQN",
    "GaeResult",
    "GlobalRngStream",
    "Learner",
    "LearnerState",
    "ObsRows",
    "OffPolicyLearner",
    "OnPolicyLearner",
    "PPOConfig",
    "RunningStandardScaler",
    "Sb3PrivateField",
    "ScalerState",
    "StreamIds",
    "UpdateStats",
    "compute_rotation_gae",
    "default_config",
    "dqn_gradient_step",
    "epsilon_at",
    "losses",
    "make_learner",
    "stream_successors",
]
