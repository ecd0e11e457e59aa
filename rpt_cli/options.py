"""The help of ``rpt train``'s options, from one source: each ``TrainConfig`` field's docstring and its default.

The default shown is the one a run gets: the shipped protocol's value (``rpt_cli/paper.toml``, ``[train]``)
where it sets the field, else the dataclass default. Both are read from the files without importing
``rpt_cli.config`` (which imports torch), so ``rpt --help`` stays fast.
"""

from __future__ import annotations

import ast
import functools
import tomllib
from pathlib import Path
from typing import Any

_HERE = Path(__file__).resolve().parent
#: Shown instead of a field's dataclass default, where ``rpt train`` derives the value or the default is a word.
DERIVED_DEFAULTS = {"out": "runs/<method>_seed<seed>", "team": "every agent"}


@functools.cache
def train_fields() -> dict[str, tuple[Any, str]]:
    """``TrainConfig`` field -> (dataclass default, docstring with its whitespace collapsed)."""
    tree = ast.parse((_HERE / "config.py").read_text())
    cls = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "TrainConfig")
    fields: dict[str, tuple[Any, str]] = {}
    body = cls.body
    for node, after in zip(body, [*body[1:], None], strict=True):
        if not (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)):
            continue
        doc = ""
        if isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant) and isinstance(after.value.value, str):
            doc = " ".join(after.value.value.split())
        try:
            default = ast.literal_eval(node.value) if node.value is not None else None
        except ValueError:  # field(default_factory=...), Path(...): not a literal
            default = ast.unparse(node.value) if node.value is not None else None
        fields[node.target.id] = (default, doc)
    return fields


@functools.cache
def protocol_defaults() -> dict[str, Any]:
    """The shipped protocol's ``[train]`` table."""
    return dict(tomllib.loads((_HERE / "paper.toml").read_text()).get("train", {}))


def _fmt(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return f"{value:,}"
    return "none" if value is None else str(value)


def train_help(name: str) -> str:
    """The help of the option for ``TrainConfig.<name>``: its docstring, then its default and where it comes from
    (square brackets escaped for Typer's rich markup)."""
    default, doc = train_fields()[name]
    doc = doc.replace("``", "'").replace("[", "\\[")
    protocol = protocol_defaults()
    if name in DERIVED_DEFAULTS:
        shown = DERIVED_DEFAULTS[name]
    elif name in protocol:
        shown = f"{_fmt(protocol[name])} (paper.toml)"
    else:
        shown = _fmt(default)
    return f"{doc} \\[default: {shown}]"
