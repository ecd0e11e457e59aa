"""Which lever each run's policies pull in the lever game (``envs/conventions.py``): the convention a run settled on.

For each run folder and slot: the target policy's most likely lever and the share of sampled actions that pull
it (500 samples of the constant observation). Teams on different levers score 0 together, so this table
explains the cross-play matrix of ``experiments/conventions.toml``'s study.

    python experiments/lever_choices.py runs/conventions/*_seed*
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from envs.conventions import LEVER_PAYOFFS
from rpt_cli.evaluate import load_team

SAMPLES = 500


def lever_choices(run: Path) -> list[tuple[str, int, float]]:
    """Per slot of ``run``: (slot, most likely lever, share of ``SAMPLES`` sampled actions on that lever)."""
    team = load_team(run)
    obs = np.ones((SAMPLES, 1), np.float32)  # the game's constant observation
    rows = []
    for k, slot in enumerate(team.slots):
        policy = team.target(k).policy
        mode = int(np.asarray(policy.predict(obs[:1], deterministic=True))[0])
        sampled = np.asarray(policy.predict(obs, deterministic=False))
        rows.append((slot, mode, float(np.mean(sampled == mode))))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="lever-game run folders")
    args = parser.parse_args()
    for run in args.runs:
        cells = [
            f"{slot} lever {lever} (pays {LEVER_PAYOFFS[lever]}, {share:.0%})"
            for slot, lever, share in lever_choices(run)
        ]
        print(f"{run}: " + "; ".join(cells))


if __name__ == "__main__":
    main()
