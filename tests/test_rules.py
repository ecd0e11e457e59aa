"""The one checker of the config dataclasses (rpt_cli/rules.py): every field of every learner config, every integer
of [train] and [eval], and every relation between two fields, each given a bad value, is refused in one line that
names the field; and the refusals keep the words the hand-written checks had."""

from __future__ import annotations

import dataclasses
import math
import re
import typing
from pathlib import Path
from typing import Any

import pytest

from rpt_cli.config import EVAL_INTS, TRAIN_RULES, EvalSettings, TrainConfig, load_train_config, toml_literal
from rpt_cli.errors import RptError
from rpt_cli.learners import hparams
from rpt_cli.learners.hparams import A2CConfig, DQNConfig, FieldError, PPOConfig
from rpt_cli.rules import INF, NotAbove, NotBoth, Rule, Rules

#: An int too large for a float.
HUGE = 10**400
LEARNER_RULES: dict[type, Rules] = {
    PPOConfig: hparams.PPO_RULES,
    A2CConfig: hparams.A2C_RULES,
    DQNConfig: hparams.DQN_RULES,
}
SECTION = {PPOConfig: "ppo", A2CConfig: "a2c", DQNConfig: "dqn"}


def _kind(hint: Any) -> Any:
    """``hint`` less its None."""
    rest = [h for h in typing.get_args(hint) if h is not type(None)] if type(None) in typing.get_args(hint) else []
    return rest[0] if rest else hint


def _out_of_bounds(rule: Rule, integer: bool) -> list[Any]:
    """Numbers just past each finite bound of ``rule``."""
    step = 1 if integer else 0.5
    values = []
    if rule.low > -INF:
        values.append(rule.low if rule.low_open else rule.low - step)
    if rule.high < INF:
        values.append(rule.high if rule.high_open else rule.high + step)
    return values


def _bad_values(cls: type, name: str) -> list[Any]:
    """Values of the wrong type for the field ``name`` of ``cls``, and values past its rule's bounds."""
    kind = _kind(typing.get_type_hints(cls)[name])
    rule = LEARNER_RULES[cls].fields.get(name, Rule())
    if kind is bool:
        return [1, "true", None]
    if typing.get_origin(kind) is typing.Literal:
        return ["not-a-choice", 0, None]
    if kind is int:
        return [2.5, "64", True, *_out_of_bounds(rule, integer=True)]
    if kind is float:
        return ["0.5", False, math.nan, math.inf, HUGE, *_out_of_bounds(rule, integer=False)]
    if typing.get_origin(kind) is tuple:
        return [[256, 256], (256, 1.5), (256, True), 256, *[(256, v) for v in _out_of_bounds(rule, integer=True)]]
    raise AssertionError(f"{cls.__name__}.{name}: no bad values for {kind}")


LEARNER_CASES = [
    pytest.param(cls, f.name, bad, id=f"{cls.__name__}.{f.name}={'HUGE' if bad is HUGE else repr(bad)}")
    for cls in LEARNER_RULES
    for f in dataclasses.fields(cls)
    for bad in _bad_values(cls, f.name)
]


@pytest.mark.parametrize(("cls", "name", "bad"), LEARNER_CASES)
def test_every_learner_field_refuses_a_bad_value_in_one_line(cls: type, name: str, bad: Any, tmp_path: Path) -> None:
    """From Python, in the config's own terms; from a config file, in the file's (the same rule)."""
    with pytest.raises(FieldError) as err:
        cls(**{name: bad})
    exc = err.value
    assert (exc.field, repr(exc.value)) == (name, repr(bad))
    assert str(exc) == f"{cls.__name__}.{name}={bad!r} is invalid: {exc.rule}"
    assert "\n" not in str(exc) and exc.rule
    if bad is None or isinstance(bad, list):
        return  # TOML has no null, and the loader makes a list the tuple the field wants
    toml = tmp_path / "c.toml"
    toml.write_text(f"[{SECTION[cls]}]\n{name} = {toml_literal(bad)}\n")
    with pytest.raises(RptError) as loaded:
        load_train_config(toml, {})
    assert str(loaded.value) == f"{toml}: [{SECTION[cls]}] {name} = {toml_literal(bad)} is invalid: {exc.rule}"


def test_every_number_of_a_learner_config_has_bounds() -> None:
    """A number field without a rule would take any number: each one's bounds are declared."""
    for cls, rules in LEARNER_RULES.items():
        for name, hint in typing.get_type_hints(cls).items():
            if _kind(hint) in (int, float):
                assert _out_of_bounds(rules.fields.get(name, Rule()), integer=True), f"{cls.__name__}.{name}"


def _breaking(cls: type, relation: NotAbove | NotBoth) -> dict[str, Any]:
    """Field values, each fine alone, that together break ``relation``."""
    if isinstance(relation, NotBoth):
        return {relation.field: True, relation.other: True}
    value = getattr(cls(), relation.field)
    return {relation.limit: value // 2 if isinstance(value, int) else value / 2}


RELATION_CASES = [
    pytest.param(cls, relation, id=f"{cls.__name__}:{relation.field}")
    for cls in LEARNER_RULES
    for relation in LEARNER_RULES[cls].relations
]


@pytest.mark.parametrize(("cls", "relation"), RELATION_CASES)
def test_every_relation_is_refused_as_its_field(cls: type, relation: NotAbove | NotBoth) -> None:
    values = _breaking(cls, relation)
    with pytest.raises(FieldError) as err:
        cls(**values)
    assert err.value.field == relation.field and "\n" not in str(err.value)
    if isinstance(relation, NotAbove):
        assert f"{relation.limit}={values[relation.limit]}" in err.value.rule  # the limit it broke
    else:
        assert err.value.rule == relation.rule


#: The refusals of the hand-written checks the rules replaced, word for word (and one they did not have: a float
#: field given an int too large for a float raised OverflowError).
WORDS: list[tuple[type, dict[str, Any], str]] = [
    (PPOConfig, {"n_epochs": 0}, "PPOConfig.n_epochs=0 is invalid: use an integer >= 1"),
    (PPOConfig, {"n_steps": 1}, "PPOConfig.n_steps=1 is invalid: use an integer >= 2"),
    (PPOConfig, {"batch_size": 1}, "PPOConfig.batch_size=1 is invalid: use an integer >= 2"),
    (
        PPOConfig,
        {"batch_size": 0, "normalize_advantage": False},
        "PPOConfig.batch_size=0 is invalid: use an integer >= 1",
    ),
    (PPOConfig, {"learning_rate": 0.0}, "PPOConfig.learning_rate=0.0 is invalid: use a number in (0.0, inf)"),
    (PPOConfig, {"gamma": 0}, "PPOConfig.gamma=0 is invalid: use a number in (0.0, 1.0]"),
    (PPOConfig, {"gae_lambda": 1.5}, "PPOConfig.gae_lambda=1.5 is invalid: use a number in [0.0, 1.0]"),
    (PPOConfig, {"ent_coef": -1}, "PPOConfig.ent_coef=-1 is invalid: use a number in [0.0, inf)"),
    (PPOConfig, {"fast_update": 1}, "PPOConfig.fast_update=1 is invalid: use True or False"),
    (
        PPOConfig,
        {"adam_impl": "fast"},
        "PPOConfig.adam_impl='fast' is invalid: use one of 'fused', 'foreach', 'for-loop'",
    ),
    (
        PPOConfig,
        {"net_arch": [256]},
        "PPOConfig.net_arch=[256] is invalid: use a tuple of layer widths, e.g. (256, 256)",
    ),
    (PPOConfig, {"net_arch": (256, 0)}, "PPOConfig.net_arch=(256, 0) is invalid: every layer width must be >= 1"),
    (
        PPOConfig,
        {"batch_size": 600},
        "PPOConfig.batch_size=600 is invalid: a minibatch cannot exceed the rollout (n_steps=512); use batch_size <= "
        "n_steps",
    ),
    (A2CConfig, {"n_steps": 1}, "A2CConfig.n_steps=1 is invalid: use an integer >= 2"),
    (A2CConfig, {"minibatch_size": 0}, "A2CConfig.minibatch_size=0 is invalid: use an integer >= 1"),
    (A2CConfig, {"rms_prop_eps": 0}, "A2CConfig.rms_prop_eps=0 is invalid: use a number in (0.0, inf)"),
    (
        A2CConfig,
        {"minibatch_size": 600},
        "A2CConfig.minibatch_size=600 is invalid: a minibatch cannot exceed the rollout (n_steps=512); use "
        "minibatch_size <= n_steps or None for one full-batch step",
    ),
    (
        A2CConfig,
        {"normalize_advantage": True},
        "A2CConfig.normalize_advantage=True is invalid: pick one normalisation: normalize_advantage_over_rollout=True "
        "(the paper's framework) already standardises the advantages; set normalize_advantage=False, or "
        "normalize_advantage_over_rollout=False for SB3's per-step normalisation",
    ),
    (DQNConfig, {"random_steps": -1}, "DQNConfig.random_steps=-1 is invalid: use an integer >= 0"),
    (DQNConfig, {"tau": 0.0}, "DQNConfig.tau=0.0 is invalid: use a number in (0.0, 1.0]"),
    (DQNConfig, {"max_grad_norm": 0}, "DQNConfig.max_grad_norm=0 is invalid: use a number in (0.0, inf)"),
    (DQNConfig, {"loss": "l1"}, "DQNConfig.loss='l1' is invalid: use one of 'mse', 'huber'"),
    (
        DQNConfig,
        {"epsilon_schedule": "cosine"},
        "DQNConfig.epsilon_schedule='cosine' is invalid: use one of 'exponential', 'linear'",
    ),
    (DQNConfig, {"exploration_mode": "skrl"}, "DQNConfig.exploration_mode='skrl' is invalid: use one of 'rpt', 'sb3'"),
    (DQNConfig, {"epsilon_final": 0.8}, "DQNConfig.epsilon_final=0.8 is invalid: must not exceed epsilon_initial=0.7"),
    (
        DQNConfig,
        {"batch_size": 20_000},
        "DQNConfig.batch_size=20000 is invalid: a minibatch cannot exceed the replay capacity (buffer_size=10000)",
    ),
    (
        DQNConfig,
        {"learning_rate": HUGE},
        f"DQNConfig.learning_rate={HUGE} is invalid: use a number in (0.0, inf)",
    ),
    (TrainConfig, {"timesteps": 0}, "timesteps must be a positive integer, got 0"),
    (TrainConfig, {"seed": -1}, "seed must be a non-negative integer, got -1"),
    (TrainConfig, {"num_envs": 4097}, "num_envs must be an integer in 1..4096, got 4097"),
    (TrainConfig, {"torch_threads": 0}, "torch_threads must be an integer in 1..256, got 0"),
    (TrainConfig, {"learner_processes": -2}, "learner_processes must be -1 (auto) or an integer in 0..64, got -2"),
    (TrainConfig, {"device": "tpu"}, "device must be auto, cpu or cuda, got 'tpu'"),
    (TrainConfig, {"diagnostics": 1}, "diagnostics must be true or false, got 1"),
    (TrainConfig, {"resumable_checkpoints": "some"}, "resumable_checkpoints must be latest or all, got 'some'"),
    (TrainConfig, {"schedule_scale": 0}, "schedule_scale must be a number in (0, 100], got 0"),
    (TrainConfig, {"schedule_scale": 101.0}, "schedule_scale must be a number in (0, 100], got 101.0"),
    (EvalSettings, {"torch_threads": 0}, "[eval] torch_threads must be an integer in 1..256, got 0"),
    (EvalSettings, {"num_envs": 0}, "[eval] num_envs must be a positive integer, got 0"),
    (EvalSettings, {"partner_seed": -1}, "[eval] partner_seed must be a non-negative integer, got -1"),
]


@pytest.mark.parametrize(("cls", "values", "words"), WORDS, ids=[f"{c.__name__}:{','.join(v)}" for c, v, _ in WORDS])
def test_the_refusals_keep_their_words(cls: type, values: dict[str, Any], words: str) -> None:
    with pytest.raises(RptError) as err:
        cls(**values)
    assert str(err.value) == words


@pytest.mark.parametrize(
    "values",
    [
        {"batch_size": 1, "normalize_advantage": False},
        {"batch_size": 512, "n_steps": 512},
        {"learning_rate": 1, "gamma": 1, "gae_lambda": 0, "ent_coef": 0, "net_arch": ()},
    ],
)
def test_edges_a_ppo_config_takes(values: dict[str, Any]) -> None:
    """The bounds' closed ends and a two-sample minimum that only holds while advantages are standardised."""
    cfg = PPOConfig(**values)
    assert {k: getattr(cfg, k) for k in values} == values


def _int_cases(table: dict[str, Rule]) -> list[Any]:
    return [
        pytest.param(name, bad, id=f"{name}={bad!r}")
        for name, rule in table.items()
        for bad in [True, 1.0, "1", None, *_out_of_bounds(rule, integer=True)]
    ]


@pytest.mark.parametrize(("name", "bad"), _int_cases(TRAIN_RULES))
def test_every_train_integer_refuses_a_bad_value_in_one_line(name: str, bad: Any) -> None:
    with pytest.raises(RptError, match=rf"^{name} must be [^\n]+, got {re.escape(repr(bad))}$"):
        TrainConfig(**{name: bad})


@pytest.mark.parametrize(("name", "bad"), _int_cases(EVAL_INTS))
def test_every_eval_integer_refuses_a_bad_value_in_one_line(name: str, bad: Any) -> None:
    with pytest.raises(RptError, match=rf"^\[eval\] {name} must be [^\n]+, got {re.escape(repr(bad))}$"):
        EvalSettings(**{name: bad})
