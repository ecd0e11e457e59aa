"""``experiments/speaker_messages.py``: the information a speaker's word carries about the goal, against
hand-computed values, and the script on a small speaker-listener run (mpe2, where installed)."""

from __future__ import annotations

import math
from pathlib import Path
from types import ModuleType

import numpy as np
import pandas as pd
import pytest
from conftest import load_script

SCRIPT = Path(__file__).resolve().parent.parent / "experiments" / "speaker_messages.py"


def speaker_messages() -> ModuleType:
    return load_script(SCRIPT, "speaker_messages")


def information(module, p: np.ndarray) -> float:  # type: ignore[no-untyped-def]
    return module.entropy_bits(p.mean(axis=0)) - float(np.mean([module.entropy_bits(row) for row in p]))


def test_information_against_hand_computed_values() -> None:
    m = speaker_messages()
    assert information(m, np.full((3, 3), 1 / 3)) == pytest.approx(0.0, abs=1e-12)  # babble
    assert information(m, np.eye(3)) == pytest.approx(math.log2(3))  # a word per goal
    # Word 1 for goals 0 and 1, word 2 for goal 2: H(2/3, 1/3) = 0.9183 bits.
    p = np.eye(3)[[1, 1, 2]]
    assert information(m, p) == pytest.approx(-(2 / 3) * math.log2(2 / 3) - (1 / 3) * math.log2(1 / 3))


def test_script_on_a_small_speaker_listener_run(tmp_path: Path) -> None:
    pytest.importorskip("mpe2")
    from rpt_cli.config import load_train_config
    from rpt_cli.train import run

    out = tmp_path / "ippo_seed0"
    run(load_train_config(None, {"env": "mpe2.simple_speaker_listener_v4:parallel_env", "timesteps": 600,
                                 "num_envs": 4, "eval_every": 0, "out": out}), progress=False)  # fmt: skip
    csv = tmp_path / "messages.csv"
    assert speaker_messages().main([str(out), "--out", str(csv)]) == 0
    (row,) = pd.read_csv(csv).to_dict("records")
    assert row["method"] == "ippo" and row["speaker"] == "ppo_speaker_0"
    assert 0.0 <= row["information_bits"] <= math.log2(3) + 1e-9
    probs = np.array([[float(x) for x in part.split()] for part in row["p_word_given_goal"].split("|")])
    assert probs.shape == (3, 3) and np.allclose(probs.sum(axis=1), 1.0, atol=2e-3)
    assert pd.isna(row["selfplay_minus_random_speaker"]) and row["episodes"] == 0  # no evaluations yet
