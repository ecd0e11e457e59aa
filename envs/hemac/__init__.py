"""HeMAC Simple Fleet for rpt: a batched core and a PettingZoo Parallel facade (see :mod:`envs.hemac.parallel`)."""

from envs.hemac.config import PRESETS, ScenarioConfig, ScenarioError, get_preset, make_config
from envs.hemac.core import HeMACCore, StepResult, end_reason_name
from envs.hemac.parallel import HeMACParallelEnv, env, parallel_env

__all__ = [
    "PRESETS",
    "HeMACCore",
    "HeMACParallelEnv",
    "ScenarioConfig",
    "ScenarioError",
    "StepResult",
    "end_reason_name",
    "env",
    "get_preset",
    "make_config",
    "parallel_env",
]
