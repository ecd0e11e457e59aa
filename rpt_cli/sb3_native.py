"""SB3-native copies of rpt learners: the observation standardiser moved inside the saved policy.

An rpt learner standardises observations before its net sees them (``rpt_cli.learners.normalizer``), so its own
``.zip``, loaded with plain ``stable_baselines3.PPO.load``, holds a policy that expects standardised inputs. The
copy written here puts the standardiser into the policy as its features extractor, a fixed preprocessing step
with no parameters to train (its statistics are buffers of the state dict), so that::

    PPO.load("drone_0.zip").predict(raw_obs, deterministic=True)

chooses the actions ``rpt``'s own ``predict`` chooses, bit for bit: the extractor computes what the standardiser
computes, in the same float64 arithmetic, before the same float32 cast. The extractor's class is stored by value
in the zip (cloudpickle), so loading needs SB3 and torch, not rpt.
"""

from __future__ import annotations

import copy
import sys
from pathlib import Path
from typing import Any, cast

import cloudpickle
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor


class StandardizedObservations(BaseFeaturesExtractor):
    """``clip((x - mean) / std, -clip, clip)`` in float64, cast to float32 and flattened; ``std`` is the
    standardiser's ``sqrt(var + epsilon)``. Fixed: ``mean`` and ``std`` are buffers, not parameters."""

    def __init__(self, observation_space: spaces.Box, mean: list[Any], std: list[Any], clip: float) -> None:
        super().__init__(observation_space, int(np.prod(observation_space.shape)))
        shape = tuple(observation_space.shape)
        self.register_buffer("mean", torch.tensor(np.asarray(mean, dtype=np.float64).reshape(shape)))
        self.register_buffer("std", torch.tensor(np.asarray(std, dtype=np.float64).reshape(shape)))
        self.clip = float(clip)

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        mean, std = cast(torch.Tensor, self.mean), cast(torch.Tensor, self.std)
        scaled = (observations.double() - mean) / std
        return scaled.clamp(-self.clip, self.clip).float().flatten(start_dim=1)


def save_sb3_native(learner: Any, path: Path) -> Path:
    """Write ``learner`` (an rpt :class:`~rpt_cli.learners.base.Learner`) as a plain SB3 ``.zip`` that acts on raw
    observations; returns the path written. A learner without a standardiser is saved as it is."""
    model = learner.model
    scaler = learner.normalizer
    export = copy.copy(model)  # shallow: the copy's own policy and kwargs replace the learner's below
    if scaler is not None:
        kwargs = dict(model.policy_kwargs)
        kwargs["features_extractor_class"] = StandardizedObservations
        kwargs["features_extractor_kwargs"] = {
            "mean": scaler.mean.tolist(),
            "std": np.sqrt(scaler.var + scaler.epsilon).tolist(),
            "clip": scaler.clip,
        }
        with torch.random.fork_rng(devices=[]):  # building a policy draws initial weights; keep the caller's RNG
            policy = model.policy_class(model.observation_space, model.action_space, model.lr_schedule, **kwargs)
        state = model.policy.state_dict()
        missing, unexpected = policy.load_state_dict(state, strict=False)
        extractor_keys = {k for k in policy.state_dict() if k.rsplit(".", 1)[-1] in ("mean", "std")}
        if unexpected or set(missing) != extractor_keys:
            raise RuntimeError(f"policy layout changed: missing {missing}, unexpected {unexpected}")
        policy.to(model.device)
        export.policy = policy
        export.policy_kwargs = kwargs
        for alias in ("q_net", "q_net_target"):  # DQN's aliases of its policy's nets
            if hasattr(model, alias):
                setattr(export, alias, getattr(policy, alias))
    path.parent.mkdir(parents=True, exist_ok=True)
    module = sys.modules[__name__]
    cloudpickle.register_pickle_by_value(module)
    try:
        export.save(path)
    finally:
        cloudpickle.unregister_pickle_by_value(module)
    return path
