"""``rpt train --help`` takes each option's meaning and default from the typed config (``TrainConfig``'s field
docstrings, the shipped protocol's ``[train]`` values), with no second copy of either in the command line."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import typer
from typer.testing import CliRunner

from rpt_cli.cli import app
from rpt_cli.config import PAPER_TOML, TrainConfig, read_toml
from rpt_cli.options import DERIVED_DEFAULTS, train_fields, train_help

#: rpt train's options that are not TrainConfig fields.
NOT_CONFIG = {"config", "progress", "allow_changed_env"}


def test_fields_parsed_from_the_source_match_the_dataclass() -> None:
    fields = train_fields()
    assert list(fields) == [f.name for f in dataclasses.fields(TrainConfig)]
    for f in dataclasses.fields(TrainConfig):
        default, doc = fields[f.name]
        assert doc, f"TrainConfig.{f.name} has no docstring"
        if f.default is not dataclasses.MISSING and not isinstance(f.default, Path):
            assert default == f.default, f.name


def test_every_train_option_help_comes_from_the_config() -> None:
    command = typer.main.get_command(app).commands["train"]  # type: ignore[attr-defined]
    options = {p.name: p for p in command.params if p.name not in NOT_CONFIG and p.name != "help"}
    assert options and set(options) <= set(train_fields())
    protocol = read_toml(PAPER_TOML)["train"]
    for name, param in options.items():
        assert param.help == train_help(name), name
        _, doc = train_fields()[name]
        assert param.help.startswith(doc.replace("``", "'").replace("[", "\\[")), name
        if name in DERIVED_DEFAULTS:
            assert param.help.endswith(f"\\[default: {DERIVED_DEFAULTS[name]}]")
        elif name in protocol:
            assert "(paper.toml)]" in param.help, name
    assert train_help("timesteps").endswith("\\[default: 3,000,000 (paper.toml)]")
    assert train_help("tensorboard").endswith("\\[default: false]")


def test_help_renders_the_defaults() -> None:
    result = CliRunner().invoke(app, ["train", "--help"], env={"COLUMNS": "200"}, terminal_width=200)
    assert result.exit_code == 0
    text = " ".join(result.output.replace("│", " ").split())
    for needle in ("[default: 3,000,000 (paper.toml)]", "[default: 128 (paper.toml)]",
                   "[default: runs/<method>_seed<seed>]", "(pip install 'rpt[tensorboard]')"):  # fmt: skip
        assert needle in text, needle
