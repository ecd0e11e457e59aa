"""The ``rpt`` command line. Commands parse and validate, then hand a typed config to one core function; any
project error becomes one line on stderr and a non-zero exit (``--debug`` shows the traceback)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from rpt_cli.errors import RptError

app = typer.Typer(
    name="rpt",
    help="Experiment runner for zero-shot coordination in heterogeneous multi-agent teams (HeMAC).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

_DEBUG = False


@app.callback()
def _root(
    debug: Annotated[bool, typer.Option("--debug", help="Show full tracebacks on errors.")] = False,
) -> None:
    global _DEBUG
    _DEBUG = debug


@app.command()
def render(
    scenario: Annotated[str, typer.Option(help="Scenario preset.")] = "simple_fleet_2q2o",
    policy: Annotated[
        str, typer.Option(help="Scripted policy: random, brake-circle or greedy.")
    ] = "brake-circle",
    out: Annotated[Path, typer.Option(help="Output GIF path.")] = Path("hemac.gif"),
    seed: Annotated[int, typer.Option(help="Episode seed.")] = 0,
    max_frames: Annotated[int, typer.Option(help="Stop after this many cycles.", min=1)] = 600,
    every: Annotated[int, typer.Option(help="Keep one frame in this many.", min=1)] = 2,
    force: Annotated[bool, typer.Option(help="Overwrite an existing output file.")] = False,
) -> None:
    """Render one episode of a scripted policy to a GIF and print its summary."""
    from rpt_cli.render import RenderConfig, render_episode

    summary = render_episode(
        RenderConfig(
            scenario=scenario,
            policy=policy,
            out=out,
            seed=seed,
            max_frames=max_frames,
            every=every,
            force=force,
        )
    )
    typer.echo(summary)


def main() -> None:
    """Console entry point: project errors as one line on stderr, exit code 2."""
    try:
        app(standalone_mode=False)
    except RptError as exc:
        if _DEBUG:
            raise
        typer.echo(f"error: {exc}", err=True)
        sys.exit(2)
    except ValueError as exc:
        # Validation errors from the env and configs (ScenarioError is a ValueError).
        if _DEBUG:
            raise
        typer.echo(f"error: {exc}", err=True)
        sys.exit(2)
    except KeyboardInterrupt:
        typer.echo("interrupted", err=True)
        sys.exit(130)
    except Exception as exc:  # click's usage errors and anything unexpected
        import click

        if isinstance(exc, click.exceptions.Exit):
            sys.exit(exc.exit_code)
        if isinstance(exc, click.ClickException):
            exc.show()
            sys.exit(exc.exit_code)
        if isinstance(exc, click.exceptions.Abort):
            typer.echo("aborted", err=True)
            sys.exit(1)
        if _DEBUG:
            raise
        typer.echo(f"error: {type(exc).__name__}: {exc} (run with --debug for the traceback)", err=True)
        sys.exit(1)


if __name__ == "__main__":
    main()
