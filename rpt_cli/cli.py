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
    policy: Annotated[str, typer.Option(help="Scripted policy: random, brake-circle or greedy.")] = "brake-circle",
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


@app.command()
def train(
    method: Annotated[str, typer.Option(help="ippo, shared-ppo, rpt, ddqn, a2c, dqn or scripted:NAME.")] = "ippo",
    config: Annotated[Path | None, typer.Option(help="TOML file overriding experiments/paper.toml.")] = None,
    scenario: Annotated[str | None, typer.Option(help="HeMAC scenario preset.")] = None,
    env: Annotated[str | None, typer.Option(help="Any PettingZoo ParallelEnv factory, 'module:function'.")] = None,
    timesteps: Annotated[
        int | None, typer.Option(help="Env steps per trained policy (RPT: x pool size). Default 3,000,000.")
    ] = None,
    seed: Annotated[int | None, typer.Option(help="Run seed.")] = None,
    num_envs: Annotated[int | None, typer.Option(help="Env copies stepped together.")] = None,
    out: Annotated[Path | None, typer.Option(help="Run folder (default runs/<method>_seed<seed>).")] = None,
    device: Annotated[str | None, typer.Option(help="auto, cpu or cuda.")] = None,
    checkpoint_every: Annotated[int | None, typer.Option(help="Env steps between checkpoints (0: none).")] = None,
    learner_processes: Annotated[
        int | None,
        typer.Option(help="Worker processes for the learners: 0 in this process, 2 uses both cores, -1 auto."),
    ] = None,
    force: Annotated[bool, typer.Option(help="Replace a run already in --out.")] = False,
    resume: Annotated[
        bool, typer.Option(help="Continue the unfinished run in --out from its last checkpoint (its own config).")
    ] = False,
    progress: Annotated[bool, typer.Option(help="Show the progress bar.")] = True,
) -> None:
    """Train a method and write a run folder (config, command, versions, episodes.csv, checkpoints, learners)."""
    from rpt_cli.config import load_run_config, load_train_config
    from rpt_cli.train import run

    if resume:
        if out is None:
            raise RptError("--resume needs --out DIR, the run folder to continue")
        if force:
            raise RptError("--resume continues a run and --force replaces it; pass one of them")
        result = run(load_run_config(out), progress=progress)
        typer.echo(f"resumed and finished: {result.env_steps:,} env steps, {result.episodes:,} episodes -> {out}")
        return
    cfg = load_train_config(
        config,
        {
            "method": method,
            "scenario": scenario,
            "env": env,
            "timesteps": timesteps,
            "seed": seed,
            "num_envs": num_envs,
            "out": out,
            "device": device,
            "checkpoint_every": checkpoint_every,
            "learner_processes": learner_processes,
            "force": force,
        },
    )
    result = run(cfg, progress=progress)
    typer.echo(
        f"trained {cfg.method}: {result.env_steps:,} env steps, {result.episodes:,} episodes in "
        f"{result.seconds:.1f} s -> {result.out}"
    )


def main() -> None:
    """Console entry point: project errors as one line on stderr, exit code 2."""
    try:
        # Typer's standalone mode reports usage errors itself (one message, exit code 2).
        app()
    except (RptError, ValueError) as exc:
        # ValueError: validation errors from the env and configs (ScenarioError is one).
        if _DEBUG:
            raise
        typer.echo(f"error: {exc}", err=True)
        sys.exit(2)
    except KeyboardInterrupt:
        typer.echo("interrupted", err=True)
        sys.exit(130)
    except OSError as exc:
        if _DEBUG:
            raise
        typer.echo(f"error: {exc.strerror or exc}: {exc.filename or ''} (run with --debug for the traceback)", err=True)
        sys.exit(1)


if __name__ == "__main__":
    main()
