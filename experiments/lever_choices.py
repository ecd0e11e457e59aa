"""Which lever each run's policies pull in the lever game (``envs/conventions.py``): the convention a run settled on.

For each run folder and slot: the target policy's most likely lever and the share of sampled actions that pull
it (500 samples of the constant observation). Teams on different levers score 0 together, so this table
explains the cross-play matrix of ``experiments/conventions.toml``'s study.

Where the runs of one method all settled on different levers, it also prints the largest probability that two
runs agree which those data leave plausible *under a model*: each run draws its lever from equally many equally
likely levers. rpt's own cross-play interval assumes nothing about how runs choose and is wider.

    python experiments/lever_choices.py runs/conventions/*_seed*
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from envs.conventions import LEVER_PAYOFFS
from rpt_cli.evaluate import load_team

SAMPLES = 500


def all_distinct_probability(runs: int, agree: float) -> float:
    """P(``runs`` draws are all different) when each is uniform over ``1 / agree`` levers (``agree``, the
    probability two draws agree, taken as continuous): ``prod_{i < runs} (1 - i * agree)``, 0 once a factor is."""
    return float(np.prod([max(0.0, 1.0 - i * agree) for i in range(1, runs)]))


def agreement_bound(runs: int, confidence: float = 0.95) -> float:
    """The largest probability that two runs agree at which ``runs`` equally-likely-lever draws are all different
    with probability ``1 - confidence`` or more (one-sided): the upper bound the data leave under that model."""
    from scipy.optimize import brentq

    if runs < 2:
        return 1.0
    alpha = 1.0 - confidence
    return float(brentq(lambda a: all_distinct_probability(runs, a) - alpha, 0.0, 1.0 / (runs - 1)))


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
    by_method: dict[str, list[int]] = {}
    for run in args.runs:
        choices = lever_choices(run)
        cells = [f"{slot} lever {lever} (pays {LEVER_PAYOFFS[lever]}, {share:.0%})" for slot, lever, share in choices]
        print(f"{run}: " + "; ".join(cells))
        if len({lever for _, lever, _ in choices}) == 1:  # a team on one lever: its convention
            by_method.setdefault(run.name.rsplit("_seed", 1)[0], []).append(choices[0][1])
    for method, levers in by_method.items():
        if len(levers) >= 2 and len(set(levers)) == len(levers):
            bound = agreement_bound(len(levers))
            print(f"{method}: {len(levers)} runs on {len(levers)} different levers; if each run drew its lever from "
                  f"equally likely ones, P(two runs agree) <= {bound:.3f} (95 %, one-sided), cross-play <= "
                  f"{2.0 * bound:.2f} of 2.0")  # fmt: skip


if __name__ == "__main__":
    main()
