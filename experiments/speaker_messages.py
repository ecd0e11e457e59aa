"""Did a convention form? What each speaker-listener run's speaker says about the goal, and whether its listener
hears it.

The speaker of ``simple_speaker_listener_v4`` observes only the goal landmark's colour (one of three), so its policy
is three distributions over the three words. With the goals equally likely, the information a word carries about
the goal is ``I(goal; word) = H(mean_g p(.|g)) - mean_g H(p(.|g))`` bits (0: the word says nothing; log2(3) = 1.585:
each goal has its own word). For the DQN-family partner the greedy word is used (its evaluation acts greedily).
Whether the listener uses the word comes from the run's evaluations: self-play minus ZSC with a random speaker
(``rpt zsc RUN --partner scripted:random --slots speakers``), paired on the same episode seeds.

    python experiments/speaker_messages.py runs/speaker_listener/*_seed* \
        --out experiments/results/speaker_listener/messages.csv
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from rpt_cli.evaluate import load_team
from rpt_cli.runfolder import RunFolder

#: The speaker's three possible observations: the goal landmark's colour.
GOAL_COLOURS = np.array([[0.65, 0.15, 0.15], [0.15, 0.65, 0.15], [0.15, 0.15, 0.65]], dtype=np.float32)


def entropy_bits(p: np.ndarray) -> float:
    p = p[p > 0]
    return float(-(p * np.log2(p)).sum())


def word_distributions(learner: object) -> np.ndarray:
    """p(word | goal) for each goal colour, rows = goals (greedy one-hot rows for DQN-family learners)."""
    algo = learner.algo  # type: ignore[attr-defined]
    if algo in ("dqn", "ddqn"):
        words = learner.predict(GOAL_COLOURS, deterministic=True)  # type: ignore[attr-defined]
        return np.eye(3)[np.asarray(words)]
    scaler = learner.normalizer  # type: ignore[attr-defined]
    obs = scaler.normalize(GOAL_COLOURS) if scaler is not None else GOAL_COLOURS
    policy = learner.model.policy  # type: ignore[attr-defined]
    with torch.no_grad():
        probs = policy.get_distribution(torch.as_tensor(obs)).distribution.probs
    return probs.numpy().astype(np.float64)


def listener_use(run: Path) -> tuple[float | None, int]:
    """Self-play minus ZSC with a random speaker, mean over the common episode seeds (and their number)."""
    folder = RunFolder(run).eval_dir
    sp, zr = folder / "selfplay_stochastic.csv", folder / "zsc_scripted-random_speakers_stochastic.csv"
    if not (sp.is_file() and zr.is_file()):
        return None, 0
    a = pd.read_csv(sp).set_index("episode_seed")["team_return"]
    b = pd.read_csv(zr).set_index("episode_seed")["team_return"]
    common = a.index.intersection(b.index)
    return float((a[common] - b[common]).mean()), len(common)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    rows = []
    for run in args.runs:
        team = load_team(run)
        if "speaker_0" not in team.slots:
            print(f"{run}: no speaker_0 slot; skipped", file=sys.stderr)
            continue
        speaker = team.target(team.slots.index("speaker_0"))
        p = word_distributions(speaker.policy)
        information = entropy_bits(p.mean(axis=0)) - float(np.mean([entropy_bits(row) for row in p]))
        gain, n = listener_use(run)
        rows.append({
            "run": run.name, "method": team.method, "seed": team.run_seed, "speaker": speaker.name,
            "p_word_given_goal": " | ".join(" ".join(f"{x:.3f}" for x in row) for row in p),
            "word_entropy_given_goal_bits": round(float(np.mean([entropy_bits(row) for row in p])), 4),
            "information_bits": round(information, 4),
            "selfplay_minus_random_speaker": None if gain is None else round(gain, 3),
            "episodes": n,
        })  # fmt: skip
    df = pd.DataFrame(rows)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    df.to_csv(args.out, index=False)
    print(df.to_string(index=False))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
