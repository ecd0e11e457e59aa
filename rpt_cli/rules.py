"""The one checker of rpt's config dataclasses: ``TrainConfig``, ``EvalSettings`` and the learner configs.

A field's type is its annotation's (int, float, bool, a ``Literal``'s choices, a tuple, any of them ``| None``); a
:class:`Rule` adds what the annotation cannot say: a number's bounds, each end open or closed (a tuple's bounds hold
for each element), a str's choices, and the words a refusal states them in where the words made from the rest do
not fit. A rule between two fields is data too (:class:`NotAbove`, :class:`NotBoth`), checked once every field
holds. A config's ``__post_init__`` makes one call: :func:`check`, or :func:`refusal` where the config words its
refusals itself ("timesteps must be a positive integer, got 0"). A config file's loader asks :func:`fits` whether a
TOML value has a field's type before the config is built.

Imports nothing heavy: the learner configs' module and the run config's use it alike.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rpt_cli.errors import RptError

#: How a None value is written in a run's config.toml (TOML has no null).
NONE = "none"
INF = math.inf


class FieldError(RptError):
    """A config field refused: ``PPOConfig.n_epochs=0 is invalid: use an integer >= 1`` from Python; a config file's
    loader says it in the file's own terms (its name, the section, the TOML value)."""

    def __init__(self, cls: type, field: str, value: Any, rule: str) -> None:
        super().__init__(f"{cls.__name__}.{field}={value!r} is invalid: {rule}")
        self.field, self.value, self.rule = field, value, rule


def is_int(value: Any) -> bool:
    """An integer that is not a bool: TOML's ``true`` arrives as Python's True, and bool is a subclass of int."""
    return isinstance(value, int) and not isinstance(value, bool)


def fits(value: Any, hint: Any, *, toml: bool = False) -> bool:
    """Whether ``value`` has the type of a field annotated ``hint`` (an int passes for a float).

    ``toml``: the value as a config file holds it, a list for a tuple and :data:`NONE` for None; a ``Literal`` and
    the types this does not know (tables) pass, for the config's own check to refuse. Without it, a Python value: a
    tuple must be a tuple, and a ``Literal`` takes its choices alone."""
    if hint is type(None):
        return value is None or (toml and value == NONE)
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        return any(fits(value, h, toml=toml) for h in typing.get_args(hint))
    if typing.get_origin(hint) is typing.Literal:
        return toml or value in typing.get_args(hint)
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return is_int(value)
    if hint is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if hint is str:
        return isinstance(value, str)
    if hint is Path:
        return isinstance(value, str) or (not toml and isinstance(value, Path))
    if typing.get_origin(hint) is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, (list, tuple) if toml else tuple):
            return False
        if len(args) == 2 and args[1] is Ellipsis:
            return all(fits(v, args[0], toml=toml) for v in value)
        return len(value) == len(args) and all(fits(v, h, toml=toml) for v, h in zip(value, args, strict=True))
    return True


@dataclass(frozen=True)
class Rule:
    """What one field takes beyond its annotation's type. Bounds are written in messages as given (``0.0`` or
    ``0``); an integer with closed ends takes "an integer >= 1" or "an integer in 1..256"."""

    low: float = -INF
    high: float = INF
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] = ()
    """A str field's values (a ``Literal`` field's come from its annotation)."""
    low_while: tuple[str, float] | None = None
    """``(flag, low)``: the lower bound is ``low`` while the config's field ``flag`` is true."""
    says: str = ""
    """What the field takes, as a refusal says it ("a positive integer"), where the words made from the rest do
    not fit."""
    each: str = ""
    """A tuple's element as a refusal names it ("layer width") when one breaks the bounds."""


#: The rule of a field that its annotation says all of (a flag, a ``Literal``).
AS_ANNOTATED = Rule()


@dataclass(frozen=True)
class NotAbove:
    """``field`` may not exceed the config's field ``limit`` (a None value passes); ``rule`` is the refusal, its
    ``{limit}`` the limit's value."""

    field: str
    limit: str
    rule: str

    def breaks(self, cfg: Any) -> bool:
        value = getattr(cfg, self.field)
        return value is not None and value > getattr(cfg, self.limit)

    def words(self, cfg: Any) -> str:
        return self.rule.format(**{self.limit: getattr(cfg, self.limit)})


@dataclass(frozen=True)
class NotBoth:
    """The flags ``field`` and ``other`` may not both be true; refused as ``field``'s, in ``rule``."""

    field: str
    other: str
    rule: str

    def breaks(self, cfg: Any) -> bool:
        return bool(getattr(cfg, self.field) and getattr(cfg, self.other))

    def words(self, cfg: Any) -> str:
        return self.rule


@dataclass(frozen=True)
class Rules:
    """A config class's rules: ``fields`` by name, then ``relations``. ``every_field``: a field missing from
    ``fields`` is checked by its annotation alone; otherwise only the fields named are checked."""

    fields: Mapping[str, Rule] = field(default_factory=dict)
    relations: tuple[NotAbove | NotBoth, ...] = ()
    every_field: bool = True


@dataclass(frozen=True)
class Refusal:
    """The first field of a config that breaks its rule: what it takes ("an integer >= 1") and the refusal's rule
    ("use an integer >= 1", or a relation's own words)."""

    field: str
    value: Any
    wanted: str
    rule: str


def check(cfg: Any, rules: Rules) -> None:
    """Raise :class:`FieldError` for the first field of the dataclass ``cfg`` that breaks ``rules``: the fields in
    the order the class declares them, then the relations."""
    found = refusal(cfg, rules)
    if found is not None:
        raise FieldError(type(cfg), found.field, found.value, found.rule)


def refusal(cfg: Any, rules: Rules) -> Refusal | None:
    """The first field of ``cfg`` that breaks ``rules`` (as :func:`check` orders them), or None."""
    hints = _hints(type(cfg))
    for f in dataclasses.fields(cfg):
        if f.name in rules.fields or rules.every_field:
            found = _refuse_field(cfg, f.name, hints[f.name], rules.fields.get(f.name, AS_ANNOTATED))
            if found is not None:
                return found
    for relation in rules.relations:
        if relation.breaks(cfg):
            words = relation.words(cfg)
            return Refusal(relation.field, getattr(cfg, relation.field), words, words)
    return None


_HINTS: dict[type, dict[str, Any]] = {}


def _hints(cls: type) -> dict[str, Any]:
    """``cls``'s annotations, resolved once."""
    if cls not in _HINTS:
        _HINTS[cls] = typing.get_type_hints(cls)
    return _HINTS[cls]


def _refuse_field(cfg: Any, name: str, hint: Any, rule: Rule) -> Refusal | None:
    value = getattr(cfg, name)
    low = rule.low_while[1] if rule.low_while is not None and getattr(cfg, rule.low_while[0]) else rule.low
    found = complaint(value, hint, rule, low)
    return None if found is None else Refusal(name, value, words(hint, rule, low), found)


def complaint(value: Any, hint: Any, rule: Rule, low: float | None = None) -> str | None:
    """Why ``value`` breaks ``rule`` for a field annotated ``hint``, as a refusal says it ("use an integer >= 1",
    "every layer width must be >= 1"), or None when it holds (``low``: as in :func:`words`)."""
    kind = _without_none(hint)
    if value is None and kind is not hint:
        return None
    low = rule.low if low is None else low
    refused = f"use {words(kind, rule, low)}"
    if not fits(value, kind) or (kind is float and not _finite(value)):
        return refused
    if kind in (int, float):
        return None if _within(value, low, rule) else refused
    if rule.choices and value not in rule.choices:
        return refused
    if typing.get_origin(kind) is tuple and not all(_within(v, low, rule) for v in value):
        bound = f">= {low}" if rule.high == INF and not rule.low_open else f"in {_interval(low, rule)}"
        return f"every {rule.each or 'element'} must be {bound}"
    return None


def _without_none(hint: Any) -> Any:
    """``hint`` less its None: ``int | None`` is ``int`` (a union of more types stays as it is)."""
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        rest = [h for h in typing.get_args(hint) if h is not type(None)]
        return rest[0] if len(rest) == 1 else hint
    return hint


def _finite(value: int | float) -> bool:
    """Whether ``value`` is a finite float once converted (an int too large for a float is not)."""
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def _within(value: Any, low: float, rule: Rule) -> bool:
    """Whether a number lies within ``low`` and the rule's upper bound (anything passes a rule without bounds)."""
    if low == -INF and rule.high == INF:
        return True
    above = value > low if rule.low_open else value >= low
    return above and (value < rule.high if rule.high_open else value <= rule.high)


def _interval(low: float, rule: Rule) -> str:
    return f"{'(' if rule.low_open else '['}{low}, {rule.high}{')' if rule.high_open else ']'}"


def words(hint: Any, rule: Rule, low: float | None = None) -> str:
    """What a field annotated ``hint`` takes under ``rule``, as a refusal says it: the rule's own words, else words
    made from the annotation and the bounds (``low``: the lower bound in force, when ``low_while`` raised it)."""
    if rule.says:
        return rule.says
    kind = _without_none(hint)
    low = rule.low if low is None else low
    choices = rule.choices or (typing.get_args(kind) if typing.get_origin(kind) is typing.Literal else ())
    if choices:
        return f"one of {', '.join(map(repr, choices))}"
    if kind is bool:
        return "True or False"
    if kind is int and not (rule.low_open or rule.high_open):
        if rule.high == INF:
            return f"an integer >= {low}" if low > -INF else "an integer"
        return f"an integer in {low}..{rule.high}"
    if kind in (int, float):
        noun = "an integer" if kind is int else "a number"
        return f"{noun} in {_interval(low, rule)}" if low > -INF or rule.high < INF else noun
    return f"a {getattr(kind, '__name__', kind)}"
