"""The ablations of shared PPO: their names, what each changes, and how a run folder's name gives one back. Light
(no torch), for the modules that read run names (:mod:`rpt_cli.runfolder`); the teams are built in
:mod:`rpt_cli.team`."""

from __future__ import annotations

#: Ablations of shared PPO, each a departure from the method as the paper describes it (one policy per role, each
#: agent its own trajectory), named ``shared-ppo:VARIANT``: what it changes.
SHARED_PPO_ABLATIONS: dict[str, str] = {
    "one-trajectory": "a role's slots of one env copy are one rollout stream, their steps in alternation",
    "one-network": "one PPO for every slot, observations zero-padded to the largest",
    "one-network-id": "one PPO for every slot, observations zero-padded to the largest, then the slot's one-hot id",
}


def base_method(method: str) -> str:
    """The method an ablation varies (``shared-ppo:one-network`` -> ``shared-ppo``); any other method itself."""
    head, sep, variant = method.partition(":")
    return head if sep and head == "shared-ppo" and variant in SHARED_PPO_ABLATIONS else method


def method_of_label(label: str) -> str:
    """The method a run folder's label names: an ablation's label has a hyphen for its colon
    (``shared-ppo-one-network`` -> ``shared-ppo:one-network``); any other label is its method."""
    for variant in SHARED_PPO_ABLATIONS:
        if label == f"shared-ppo-{variant}":
            return f"shared-ppo:{variant}"
    return label
